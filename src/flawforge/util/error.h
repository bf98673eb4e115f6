// The user-facing error type and the CHECK macros for programming errors.
#pragma once

#include <sstream>
#include <stdexcept>
#include <string>

namespace flawforge {

// A user error: bad input, unreadable file, out-of-range value. It says what
// went wrong, where (file:line:column, a path, or a recipe field), and how to
// fix it. `main` prints it and exits with status 2.
class Error : public std::runtime_error {
 public:
  explicit Error(std::string what, std::string where = {}, std::string fix = {});

  // What went wrong, in one sentence.
  const std::string& what_text() const { return what_; }
  // Where: "recipe.yaml:12:5", a path, or empty.
  const std::string& where() const { return where_; }
  // How to fix it, or empty.
  const std::string& fix() const { return fix_; }
  // The recipe field the error concerns (set by Options::Check()), or empty.
  const std::string& field() const { return field_; }

  // Returns a copy with `where` set (kept if already set).
  Error WithWhere(const std::string& where) const;
  // Returns a copy that names the recipe field it concerns.
  Error WithField(const std::string& field) const;
  // Full text: "error: WHAT\n  at: WHERE\n  fix: FIX".
  std::string Format() const;

 private:
  void Rebuild();
  std::string what_, where_, fix_, field_;
};

// Thrown for a programming error (a broken invariant). `main` exits with 1.
class InternalError : public std::logic_error {
 public:
  using std::logic_error::logic_error;
};

namespace internal {
[[noreturn]] void CheckFailed(const char* file, int line, const char* cond, const std::string& msg);
}  // namespace internal

}  // namespace flawforge

#define FF_CHECK(cond)                                                              \
  do {                                                                              \
    if (!(cond)) ::flawforge::internal::CheckFailed(__FILE__, __LINE__, #cond, {}); \
  } while (0)

// `msg` is a chain of stream insertions (FF_CHECK_MSG(n > 0, "n = " << n)), so
// it is not parenthesised.
#define FF_CHECK_MSG(cond, msg)                                                          \
  do {                                                                                   \
    if (!(cond)) {                                                                       \
      std::ostringstream ff_check_os_;                                                   \
      ff_check_os_ << msg; /* NOLINT(bugprone-macro-parentheses): a << chain */          \
      ::flawforge::internal::CheckFailed(__FILE__, __LINE__, #cond, ff_check_os_.str()); \
    }                                                                                    \
  } while (0)

// Check a user-supplied option; throws flawforge::Error naming the field.
#define FF_CHECK_OPTION(cond, field, fix)                                                 \
  do {                                                                                    \
    if (!(cond))                                                                          \
      throw ::flawforge::Error(                                                           \
          std::string("invalid value for '") + (field) + "': requires " #cond, {}, (fix)) \
          .WithField(field);                                                              \
  } while (0)
