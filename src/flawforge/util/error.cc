#include "flawforge/util/error.h"

namespace flawforge {

Error::Error(std::string what, std::string where, std::string fix)
    : std::runtime_error(what),
      what_(std::move(what)),
      where_(std::move(where)),
      fix_(std::move(fix)) {
  Rebuild();
}

Error Error::WithWhere(const std::string& where) const {
  Error e = *this;
  if (e.where_.empty()) e.where_ = where;
  e.Rebuild();
  return e;
}

Error Error::WithField(const std::string& field) const {
  Error e = *this;
  e.field_ = field;
  return e;
}

std::string Error::Format() const {
  std::string s = "error: " + what_;
  if (!where_.empty()) s += "\n  at: " + where_;
  if (!fix_.empty()) s += "\n  fix: " + fix_;
  return s;
}

void Error::Rebuild() { static_cast<std::runtime_error&>(*this) = std::runtime_error(Format()); }

namespace internal {
void CheckFailed(const char* file, int line, const char* cond, const std::string& msg) {
  std::ostringstream os;
  os << "internal check failed at " << file << ":" << line << ": " << cond;
  if (!msg.empty()) os << " (" << msg << ")";
  throw InternalError(os.str());
}
}  // namespace internal

}  // namespace flawforge
