#include "flawforge/dataset/generator.h"

#include <map>
#include <mutex>

#include "flawforge/util/strings.h"

namespace flawforge::dataset {
namespace {

std::map<std::string, GeneratorFactory>& Registry() {
  static std::map<std::string, GeneratorFactory> registry;
  return registry;
}

}  // namespace

bool RegisterGenerator(const std::string& name, GeneratorFactory factory) {
  Registry()[name] = std::move(factory);
  return true;
}

std::vector<std::string> GeneratorNames() {
  std::vector<std::string> names;
  for (const auto& [name, f] : Registry()) names.push_back(name);
  return names;
}

std::unique_ptr<Generator> MakeGenerator(const std::string& name, const recipe::Dict& section,
                                         const GeneratorContext& context) {
  const auto it = Registry().find(name);
  if (it == Registry().end()) {
    const std::string near = NearestWord(name, GeneratorNames());
    throw Error("unknown generator '" + name + "'" +
                    (near.empty() ? "" : " (did you mean '" + near + "'?)"),
                {}, "use one of " + JoinOr(GeneratorNames()));
  }
  return it->second(section, context);
}

}  // namespace flawforge::dataset
