#include "flawforge/util/registry.h"

#include "flawforge/util/strings.h"

namespace flawforge {

std::string DidYouMean(std::string_view name, const std::vector<std::string>& known) {
  const std::string near = NearestWord(name, known);
  return near.empty() ? std::string() : " (did you mean '" + near + "'?)";
}

Error UnknownNameError(std::string_view kind, std::string_view name,
                       const std::vector<std::string>& known, std::string where, std::string fix) {
  if (fix.empty()) fix = "use one of " + JoinOr(known);
  return Error(
      "unknown " + std::string(kind) + " '" + std::string(name) + "'" + DidYouMean(name, known),
      std::move(where), std::move(fix));
}

namespace internal {

std::string RegistrantOf(const RegistrationSite& where) {
  // The compiler's path depends on the build folder; name the file as the
  // source tree does.
  constexpr std::string_view kRoot = "src/flawforge/";
  if (where.file == nullptr || where.file[0] == '\0') return "an unnamed place";
  std::string file = where.file;
  const auto root = file.rfind(kRoot);
  if (root != std::string::npos) file = file.substr(root + kRoot.size());
  return file + ":" + std::to_string(where.line);
}

void ThrowDuplicates(const std::string& kind, const std::vector<std::string>& lines) {
  std::string text = kind + " names registered twice (each name may be registered once):";
  for (const auto& line : lines) text += " " + line + ";";
  text.pop_back();
  throw InternalError(text);
}

}  // namespace internal
}  // namespace flawforge
