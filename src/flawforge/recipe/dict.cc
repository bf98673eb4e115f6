#include "flawforge/recipe/dict.h"

#include <cmath>

#include "flawforge/util/file.h"
#include "flawforge/util/registry.h"
#include "flawforge/util/strings.h"

namespace flawforge::recipe {

struct Dict::State {
  YAML::Node node;
  std::string file;
  std::string path;
  std::set<std::string> read;
  std::map<std::string, std::shared_ptr<State>> children;  // key or key[i]
};

namespace {

std::string JoinPath(const std::string& parent, const std::string& key) {
  return parent.empty() ? key : parent + "." + key;
}

std::string MarkText(const std::string& file, const YAML::Mark& mark) {
  if (mark.is_null()) return file;
  return file + ":" + std::to_string(mark.line + 1) + ":" + std::to_string(mark.column + 1);
}

// Checks the whole tree once, so that every reader of a Dict may take a key
// as text: each key of every mapping is a scalar (`{[a, b]: 1}` and `{{a:
// 1}: 2}` are YAML, never a recipe), nesting stays below kMaxDepth, and the
// tree, with aliases expanded, below kMaxNodes (a chain of aliases of
// aliases is exponential).
void CheckTree(const YAML::Node& node, const std::string& file, int depth, int64_t* visited) {
  constexpr int kMaxDepth = 64;
  constexpr int64_t kMaxNodes = 1'000'000;
  if (depth > kMaxDepth) {
    throw Error("the recipe nests deeper than " + std::to_string(kMaxDepth) + " levels",
                MarkText(file, node.Mark()), "flatten the structure; no recipe key nests so deep");
  }
  if (++*visited > kMaxNodes) {
    throw Error("the recipe expands to more than " + std::to_string(kMaxNodes) +
                    " values (aliases of aliases?)",
                file, "write the values out instead of through chains of YAML aliases");
  }
  if (node.IsMap()) {
    for (const auto& kv : node) {
      if (!kv.first.IsScalar()) {
        throw Error("a key is a " + std::string(kv.first.IsMap() ? "mapping" : "list or null") +
                        "; keys are words",
                    MarkText(file, kv.first.Mark()),
                    "write 'key: value' (quote a key that holds ':' or braces)");
      }
      CheckTree(kv.second, file, depth + 1, visited);
    }
  } else if (node.IsSequence()) {
    for (const auto& item : node) CheckTree(item, file, depth + 1, visited);
  }
}

}  // namespace

Dict Dict::Parse(const std::string& text, const std::string& file) {
  YAML::Node root;
  try {
    root = YAML::Load(text);
  } catch (const YAML::Exception& e) {
    throw Error(
        "the recipe is not valid YAML: " + e.msg,
        file + ":" + std::to_string(e.mark.line + 1) + ":" + std::to_string(e.mark.column + 1),
        "fix the YAML syntax at that position (indentation, a missing ':' or quote)");
  }
  if (!root.IsMap()) {
    throw Error("the recipe must be a YAML mapping of keys to values", file,
                "start the file with 'version: 1' and the sections of a recipe");
  }
  int64_t visited = 0;
  CheckTree(root, file, 0, &visited);
  auto state = std::make_shared<State>();
  state->node = root;
  state->file = file;
  return Dict(state);
}

Dict Dict::Load(const std::string& path) { return Parse(ReadFile(path), path); }

Dict Dict::Empty(const std::string& file, const std::string& path) {
  auto state = std::make_shared<State>();
  state->node = YAML::Node(YAML::NodeType::Map);
  state->file = file;
  state->path = path;
  return Dict(state);
}

YAML::Node Dict::Value(const std::string& key) const {
  state_->read.insert(key);
  // const access never inserts into the node.
  const YAML::Node& node = state_->node;
  YAML::Node v = node[key];
  return v;
}

bool Dict::Has(const std::string& key) const {
  const YAML::Node v = Value(key);
  return v.IsDefined() && !v.IsNull();
}

bool Dict::Contains(const std::string& key) const { return Value(key).IsDefined(); }

std::vector<std::string> Dict::Keys() const {
  std::vector<std::string> keys;
  for (const auto& kv : state_->node) keys.push_back(kv.first.as<std::string>());
  return keys;
}

std::string Dict::MarkString(const YAML::Mark& mark) const { return MarkText(state_->file, mark); }

std::string Dict::LocationOf(const std::string& key) const {
  if (!key.empty()) {
    for (const auto& kv : state_->node) {
      if (kv.first.as<std::string>() == key) return MarkString(kv.first.Mark());
    }
  }
  return location();
}

std::string Dict::location() const { return MarkString(state_->node.Mark()); }
const std::string& Dict::path() const { return state_->path; }
const std::string& Dict::file() const { return state_->file; }

void Dict::Fail(const std::string& key, const std::string& what, const std::string& fix) const {
  throw Error("'" + JoinPath(state_->path, key) + "': " + what, LocationOf(key), fix)
      .WithField(key);
}

double Dict::GetDouble(const std::string& key, double def) const {
  const YAML::Node v = Value(key);
  if (!v.IsDefined() || v.IsNull()) return def;
  double x = 0;
  if (!v.IsScalar() || !YAML::convert<double>::decode(v, x) || !std::isfinite(x)) {
    Fail(key, "must be a finite number", "write a number, e.g. " + key + ": 1.5");
  }
  return x;
}

int64_t Dict::GetInt(const std::string& key, int64_t def) const {
  const YAML::Node v = Value(key);
  if (!v.IsDefined() || v.IsNull()) return def;
  long long x = 0;
  if (!v.IsScalar() || !YAML::convert<long long>::decode(v, x)) {
    Fail(key, "must be an integer", "write a whole number, e.g. " + key + ": 3");
  }
  return x;
}

bool Dict::GetBool(const std::string& key, bool def) const {
  const YAML::Node v = Value(key);
  if (!v.IsDefined() || v.IsNull()) return def;
  bool x = false;
  if (!v.IsScalar() || !YAML::convert<bool>::decode(v, x)) {
    Fail(key, "must be true or false", "write " + key + ": true or " + key + ": false");
  }
  return x;
}

std::string Dict::GetString(const std::string& key, const std::string& def) const {
  const YAML::Node v = Value(key);
  if (!v.IsDefined() || v.IsNull()) return def;
  if (!v.IsScalar()) Fail(key, "must be a string", "write " + key + ": text");
  return v.Scalar();
}

std::string Dict::RequireString(const std::string& key) const {
  if (!Has(key)) Fail(key, "is required", "add " + key + ": ... to " + location());
  return GetString(key, "");
}

std::vector<double> Dict::GetDoubles(const std::string& key, const std::vector<double>& def) const {
  const YAML::Node v = Value(key);
  if (!v.IsDefined() || v.IsNull()) return def;
  if (!v.IsSequence()) Fail(key, "must be a list of numbers", "write " + key + ": [1, 2, 3]");
  std::vector<double> out;
  for (const auto& e : v) {
    double x = 0;
    if (!e.IsScalar() || !YAML::convert<double>::decode(e, x) || !std::isfinite(x)) {
      Fail(key, "must be a list of finite numbers", "write " + key + ": [1, 2, 3]");
    }
    out.push_back(x);
  }
  return out;
}

std::vector<std::string> Dict::GetStrings(const std::string& key,
                                          const std::vector<std::string>& def) const {
  const YAML::Node v = Value(key);
  if (!v.IsDefined() || v.IsNull()) return def;
  if (v.IsScalar()) return {v.Scalar()};
  if (!v.IsSequence())
    Fail(key, "must be a string or a list of strings", "write " + key + ": [a, b]");
  std::vector<std::string> out;
  for (const auto& e : v) {
    if (!e.IsScalar()) Fail(key, "must be a list of strings", "write " + key + ": [a, b]");
    out.push_back(e.Scalar());
  }
  return out;
}

std::string Dict::GetEnum(const std::string& key, const std::string& def,
                          const std::vector<std::string>& allowed) const {
  std::string s = GetString(key, def);
  for (const auto& a : allowed) {
    if (a == s) return s;
  }
  const Error unknown = UnknownNameError("value", s, allowed);
  Fail(key, unknown.what_text(), unknown.fix());
}

namespace {

// Parses {values: [...], weights: [...]} or [...] for a choice.
void ParseChoiceLists(const Dict& owner, const std::string& key, const YAML::Node& c,
                      std::vector<YAML::Node>* values, std::vector<double>* weights) {
  // Copy-constructed, not assigned: assigning a YAML::Node writes through to
  // the node it refers to (it would turn `c` into its own values list).
  const YAML::Node list = c.IsMap() ? c["values"] : c;
  if (c.IsMap()) {
    for (const auto& kv : c) {
      const std::string k = kv.first.as<std::string>();
      if (k != "values" && k != "weights") {
        owner.Fail(key, "choice has unknown key '" + k + "'",
                   "use choice: {values: [...], weights: [...]}");
      }
    }
    const YAML::Node w = c["weights"];
    if (w.IsDefined()) {
      if (!w.IsSequence()) owner.Fail(key, "choice weights must be a list", "weights: [1, 2]");
      for (const auto& e : w) {
        double x = 0;
        if (!YAML::convert<double>::decode(e, x)) {
          owner.Fail(key, "choice weights must be numbers", "weights: [1, 2]");
        }
        weights->push_back(x);
      }
    }
  }
  if (!list.IsSequence() || list.size() == 0) {
    owner.Fail(key, "choice needs a non-empty list of values", "write {choice: [a, b, c]}");
  }
  for (const auto& e : list) values->push_back(e);
}

}  // namespace

Distribution Dict::GetDist(const std::string& key, const Distribution& def) const {
  const YAML::Node v = Value(key);
  if (!v.IsDefined() || v.IsNull()) return def;
  const std::string fix =
      "write a number, {uniform: [a, b]}, {normal: {mean: m, std: s}}, "
      "{lognormal: {mu: m, sigma: s}} or {choice: [a, b, ...]}";
  try {
    if (v.IsScalar()) {
      double x = 0;
      if (!YAML::convert<double>::decode(v, x) || !std::isfinite(x)) {
        Fail(key, "must be a number or a distribution", fix);
      }
      return Distribution::Constant(x);
    }
    if (!v.IsMap()) Fail(key, "must be a number or a distribution", fix);
    std::optional<Distribution> dist;
    std::optional<double> lo, hi;
    for (const auto& kv : v) {
      const std::string k = kv.first.as<std::string>();
      const YAML::Node& p = kv.second;
      if (k == "min" || k == "max") {
        double x = 0;
        if (!YAML::convert<double>::decode(p, x)) Fail(key, k + " must be a number", fix);
        (k == "min" ? lo : hi) = x;
        continue;
      }
      if (dist) Fail(key, "has more than one distribution ('" + k + "')", fix);
      if (k == "uniform") {
        if (!p.IsSequence() || p.size() != 2) Fail(key, "uniform needs [low, high]", fix);
        dist = Distribution::Uniform(p[0].as<double>(), p[1].as<double>());
      } else if (k == "normal" || k == "lognormal") {
        const char* a = k == "normal" ? "mean" : "mu";
        const char* b = k == "normal" ? "std" : "sigma";
        if (!p.IsMap() || !p[a] || !p[b] || p.size() != 2) {
          Fail(key, k + " needs {" + a + ", " + b + "}", fix);
        }
        dist = k == "normal" ? Distribution::Normal(p[a].as<double>(), p[b].as<double>())
                             : Distribution::Lognormal(p[a].as<double>(), p[b].as<double>());
      } else if (k == "choice") {
        std::vector<YAML::Node> values;
        std::vector<double> weights;
        ParseChoiceLists(*this, key, p, &values, &weights);
        std::vector<double> nums;
        for (const auto& e : values) {
          double x = 0;
          if (!e.IsScalar() || !YAML::convert<double>::decode(e, x)) {
            Fail(key, "choice values must be numbers here", fix);
          }
          nums.push_back(x);
        }
        dist = Distribution::Choice(nums, weights);
      } else {
        const Error unknown = UnknownNameError(
            "distribution", k, {"uniform", "normal", "lognormal", "choice", "min", "max"}, {}, fix);
        Fail(key, unknown.what_text(), unknown.fix());
      }
    }
    if (!dist) Fail(key, "names no distribution", fix);
    if (lo || hi) {
      dist->Truncate(lo.value_or(-std::numeric_limits<double>::infinity()),
                     hi.value_or(std::numeric_limits<double>::infinity()));
    }
    return *dist;
  } catch (const YAML::Exception&) {
    Fail(key, "distribution parameters must be numbers", fix);
  } catch (const Error& e) {
    if (!e.where().empty()) throw;
    Fail(key, e.what_text(), e.fix().empty() ? fix : e.fix());
  }
}

Distribution Dict::GetLabelDist(const std::string& key, const std::string& def,
                                const std::vector<std::string>& allowed) const {
  const YAML::Node v = Value(key);
  auto check = [&](const std::string& s) {
    for (const auto& a : allowed) {
      if (a == s) return;
    }
    const Error unknown = UnknownNameError("value", s, allowed);
    Fail(key, unknown.what_text(), unknown.fix());
  };
  if (!v.IsDefined() || v.IsNull()) return Distribution::Label(def);
  if (v.IsScalar()) {
    check(v.Scalar());
    return Distribution::Label(v.Scalar());
  }
  if (!v.IsMap() || v.size() != 1 || !v["choice"]) {
    Fail(key, "must be a value or {choice: [...]}", "use one of " + JoinOr(allowed));
  }
  std::vector<YAML::Node> values;
  std::vector<double> weights;
  ParseChoiceLists(*this, key, v["choice"], &values, &weights);
  std::vector<std::string> labels;
  for (const auto& e : values) {
    if (!e.IsScalar()) Fail(key, "choice values must be strings", "use one of " + JoinOr(allowed));
    check(e.Scalar());
    labels.push_back(e.Scalar());
  }
  try {
    return Distribution::LabelChoice(labels, weights);
  } catch (const Error& e) {
    Fail(key, e.what_text(), e.fix());
  }
}

Dict Dict::Child(const std::string& key) const {
  auto it = state_->children.find(key);
  if (it != state_->children.end()) {
    state_->read.insert(key);
    return Dict(it->second);
  }
  const YAML::Node v = Value(key);
  auto child = std::make_shared<State>();
  child->file = state_->file;
  child->path = JoinPath(state_->path, key);
  if (!v.IsDefined() || v.IsNull()) {
    child->node = YAML::Node(YAML::NodeType::Map);
  } else if (!v.IsMap()) {
    Fail(key, "must be a mapping (key: value lines, indented below it)",
         "indent the settings of '" + key + "' under it");
  } else {
    child->node = v;
  }
  state_->children[key] = child;
  return Dict(child);
}

std::vector<Dict> Dict::ChildList(const std::string& key) const {
  const YAML::Node v = Value(key);
  std::vector<Dict> out;
  if (!v.IsDefined() || v.IsNull()) return out;
  if (!v.IsSequence()) Fail(key, "must be a list ('- ' items)", "write each item on a '- ' line");
  for (size_t i = 0; i < v.size(); ++i) {
    const std::string id = key + "[" + std::to_string(i) + "]";
    auto it = state_->children.find(id);
    if (it != state_->children.end()) {
      out.push_back(Dict(it->second));
      continue;
    }
    if (!v[i].IsMap())
      Fail(key, "item " + std::to_string(i) + " must be a mapping", "write '- key: value'");
    auto child = std::make_shared<State>();
    child->file = state_->file;
    child->path = JoinPath(state_->path, id);
    child->node = v[i];
    state_->children[id] = child;
    out.push_back(Dict(child));
  }
  return out;
}

void Dict::ReportUnused() const {
  for (const auto& kv : state_->node) {
    const std::string k = kv.first.as<std::string>();
    if (state_->read.count(k)) continue;
    std::vector<std::string> valid(state_->read.begin(), state_->read.end());
    const std::string near = NearestWord(k, valid);
    std::string fix = near.empty() ? "remove it" : "did you mean '" + near + "'?";
    if (!valid.empty()) fix += " (valid keys here: " + JoinOr(valid) + ")";
    throw Error("unknown or unused key '" + JoinPath(state_->path, k) + "'",
                MarkString(kv.first.Mark()), fix)
        .WithField(k);
  }
  for (const auto& [id, child] : state_->children) Dict(child).ReportUnused();
}

}  // namespace flawforge::recipe
