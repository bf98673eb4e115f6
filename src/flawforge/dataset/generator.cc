#include "flawforge/dataset/generator.h"

#include "flawforge/util/registry.h"

namespace flawforge::dataset {
namespace {

Registry<GeneratorFactory>& Generators() {
  static Registry<GeneratorFactory> registry("generator");
  return registry;
}

}  // namespace

bool RegisterGenerator(const std::string& name, GeneratorFactory factory,
                       const RegistrationSite& where) {
  return Generators().Add(name, std::move(factory), where);
}

std::vector<std::string> GeneratorNames() { return Generators().Names(); }

Error UnknownGeneratorError(const std::string& name) { return Generators().UnknownName(name); }

std::unique_ptr<Generator> MakeGenerator(const std::string& name, const recipe::Dict& section,
                                         const GeneratorContext& context) {
  return Generators().Get(name)(section, context);
}

}  // namespace flawforge::dataset
