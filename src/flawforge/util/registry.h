// The name -> factory tables that plugins fill from static initialisers
// (generators, writers, 2-D and 3-D defect models), and the one wording of
// "unknown X 'name' (did you mean 'closest'?)" that every lookup by name uses.
//
// A module keeps its table in a function-local static (so that it exists
// before the first static initialiser of another file registers into it):
//
//   Registry<WriterFactory>& Writers() {
//     static Registry<WriterFactory> registry("writer");
//     return registry;
//   }
//
// Duplicate names. Registration runs in static initialisers, where an error
// has nowhere to go: an exception there calls std::terminate before main, so
// neither main's error printer nor a test can see it, and which of the two
// files registers first is unspecified. So Add() never fails: it records the
// duplicate with both registrants (file:line), and the table refuses every
// use afterwards (Find, Get, Contains, Names) by throwing InternalError that
// names the name and both places. The first recipe that consults the table
// (or `flawforge validate`, or any test of the module) therefore fails with
// the full story, and no run can silently use whichever factory won the race.
#pragma once

#include <map>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "flawforge/util/error.h"

namespace flawforge {

// Where a plugin was registered: FF_REGISTRATION_SITE at the registration
// line. (Not std::source_location: Debian 12's clang-tidy 14 cannot parse
// libstdc++ 12's, so `scripts/lint --tidy` would fail on every includer.)
struct RegistrationSite {
  const char* file = "";
  int line = 0;
};

// " (did you mean 'closest'?)" when one of `known` is near `name` by edit
// distance (NearestWord), else "".
std::string DidYouMean(std::string_view name, const std::vector<std::string>& known);

// The user error for a name that is not among `known`: what = "unknown KIND
// 'NAME' (did you mean 'CLOSEST'?)", fix = "use one of A, B or C" (or
// `fix` when given), at `where`. Callers inside a recipe::Dict pass
// what_text() and fix() on to Dict::Fail, which adds file:line.
Error UnknownNameError(std::string_view kind, std::string_view name,
                       const std::vector<std::string>& known, std::string where = {},
                       std::string fix = {});

namespace internal {
// "dataset/coco_writer.cc:88": a registration site, relative to
// src/flawforge/ when it lies there.
std::string RegistrantOf(const RegistrationSite& where);
// Throws the InternalError for the duplicates recorded in a table of `kind`.
[[noreturn]] void ThrowDuplicates(const std::string& kind, const std::vector<std::string>& lines);
}  // namespace internal

// A table of named factories (e.g. std::function types), sorted by name.
// Add() is meant for static initialisers (one thread); everything else is
// const and may be called from any thread once main runs.
template <typename Factory>
class Registry {
 public:
  // `kind` names an entry in messages: "writer", "defect type", ...
  explicit Registry(std::string kind) : kind_(std::move(kind)) {}
  Registry(const Registry&) = delete;
  Registry& operator=(const Registry&) = delete;

  // Registers `factory` as `name` (`where`: the registration line). A name
  // registered twice keeps the first factory and poisons the table (see the
  // file comment). Returns true, for `static const bool x = Add(...)`.
  bool Add(const std::string& name, Factory factory, const RegistrationSite& where = {}) {
    const std::string registrant = internal::RegistrantOf(where);
    const auto [it, inserted] = entries_.try_emplace(name, Entry{std::move(factory), registrant});
    if (!inserted) {
      duplicates_.push_back("'" + name + "' at " + it->second.registrant + " and at " + registrant);
    }
    return true;
  }

  // The factory registered as `name`, or nullptr.
  const Factory* Find(const std::string& name) const {
    CheckUnique();
    const auto it = entries_.find(name);
    return it == entries_.end() ? nullptr : &it->second.factory;
  }
  bool Contains(const std::string& name) const { return Find(name) != nullptr; }

  // The factory registered as `name`; throws UnknownName(name) if none is.
  const Factory& Get(const std::string& name) const {
    const Factory* factory = Find(name);
    if (factory == nullptr) throw UnknownName(name);
    return *factory;
  }

  // The error for an unregistered `name`, naming the closest registered one.
  Error UnknownName(std::string_view name, std::string where = {}) const {
    return UnknownNameError(kind_, name, Names(), std::move(where));
  }

  // Registered names, sorted.
  std::vector<std::string> Names() const {
    CheckUnique();
    std::vector<std::string> names;
    names.reserve(entries_.size());
    for (const auto& [name, entry] : entries_) names.push_back(name);
    return names;
  }

  // What an entry is called in messages.
  const std::string& kind() const { return kind_; }

 private:
  struct Entry {
    Factory factory;
    std::string registrant;
  };

  void CheckUnique() const {
    if (!duplicates_.empty()) internal::ThrowDuplicates(kind_, duplicates_);
  }

  std::string kind_;
  std::map<std::string, Entry> entries_;
  // "'name' at FILE:LINE and at FILE:LINE", one per duplicate registration.
  std::vector<std::string> duplicates_;
};

}  // namespace flawforge

// The site of the line it is written on, for Registry::Add and the Register* functions.
#define FF_REGISTRATION_SITE \
  ::flawforge::RegistrationSite { __FILE__, __LINE__ }
