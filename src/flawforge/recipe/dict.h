// A recipe mapping that remembers which keys were read, so that a key nobody
// read is an error with its source location and the nearest valid key (as
// pbrt-v4's ReportUnused). Every Options struct is filled from one of these.
#pragma once

#include <yaml-cpp/yaml.h>

#include <map>
#include <memory>
#include <optional>
#include <set>
#include <string>
#include <vector>

#include "flawforge/recipe/distribution.h"
#include "flawforge/util/error.h"

namespace flawforge::recipe {

class Dict {
 public:
  // Parses YAML text; `file` names it in errors. The top level must be a mapping.
  static Dict Parse(const std::string& text, const std::string& file);
  // Reads and parses a file.
  static Dict Load(const std::string& path);
  // An empty mapping (for defaults when a section is absent).
  static Dict Empty(const std::string& file = "<defaults>", const std::string& path = "");

  // Whether `key` is present (counts as reading it).
  bool Has(const std::string& key) const;
  // Whether `key` is present at all, even with an empty (null) value; counts as reading it.
  bool Contains(const std::string& key) const;
  // Keys present, in file order.
  std::vector<std::string> Keys() const;

  // Typed reads with a default; a present value of the wrong type is an error.
  double GetDouble(const std::string& key, double def) const;
  int64_t GetInt(const std::string& key, int64_t def) const;
  bool GetBool(const std::string& key, bool def) const;
  std::string GetString(const std::string& key, const std::string& def) const;
  std::vector<double> GetDoubles(const std::string& key, const std::vector<double>& def) const;
  std::vector<std::string> GetStrings(const std::string& key,
                                      const std::vector<std::string>& def) const;
  // A string that must be one of `allowed`; otherwise an error listing them.
  std::string GetEnum(const std::string& key, const std::string& def,
                      const std::vector<std::string>& allowed) const;
  // A numeric distribution (see distribution.h).
  Distribution GetDist(const std::string& key, const Distribution& def) const;
  // A label distribution: a plain string or {choice: [...]} of strings from `allowed`.
  Distribution GetLabelDist(const std::string& key, const std::string& def,
                            const std::vector<std::string>& allowed) const;
  // A required string; error if absent.
  std::string RequireString(const std::string& key) const;

  // A nested mapping; an empty one if absent.
  Dict Child(const std::string& key) const;
  // A sequence of mappings; empty if absent.
  std::vector<Dict> ChildList(const std::string& key) const;

  // "file:line:column" of the key (or of this mapping if the key is absent).
  std::string LocationOf(const std::string& key) const;
  std::string location() const;
  // Dotted path of this mapping in the recipe ("surface.defects[0]").
  const std::string& path() const;
  // The recipe file name.
  const std::string& file() const;

  // Throws for the first key (in this mapping or any child read from it) that
  // was never read, naming its location and the nearest key that is read.
  void ReportUnused() const;

  // Runs `check` (an Options::Check()); a flawforge::Error naming a field gets
  // that field's location in this mapping.
  template <typename F>
  void Checked(F&& check) const {
    try {
      check();
    } catch (const Error& e) {
      std::string key = e.field();
      const auto dot = key.rfind('.');
      if (dot != std::string::npos) key = key.substr(dot + 1);
      throw e.WithWhere(LocationOf(key.empty() ? std::string() : key));
    }
  }

  // Throws an Error about `key` with its location.
  [[noreturn]] void Fail(const std::string& key, const std::string& what,
                         const std::string& fix) const;

 private:
  struct State;
  explicit Dict(std::shared_ptr<State> state) : state_(std::move(state)) {}
  YAML::Node Value(const std::string& key) const;  // marks read; null node if absent
  std::string MarkString(const YAML::Mark& mark) const;
  std::shared_ptr<State> state_;
};

}  // namespace flawforge::recipe
