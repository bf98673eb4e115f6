#include "flawforge/photo/route.h"

#include <utility>

#include "flawforge/util/error.h"
#include "flawforge/util/registry.h"

namespace flawforge::photo {
namespace {

Registry<PhotoGeneratorFactory>& PhotoGenerators() {
  static Registry<PhotoGeneratorFactory> registry("photo generator");
  return registry;
}

// A photo generator built from a recipe: it keeps its base images, to say
// what they are.
class RecipePhotoGenerator : public dataset::Generator {
 public:
  RecipePhotoGenerator(std::unique_ptr<dataset::Generator> inner,
                       std::shared_ptr<const InputSource> input)
      : inner_(std::move(inner)), input_(std::move(input)) {}
  dataset::Sample Generate(int64_t index) const override { return inner_->Generate(index); }
  std::string Describe() const override { return "input " + DescribeInput(*input_); }

 private:
  std::unique_ptr<dataset::Generator> inner_;
  std::shared_ptr<const InputSource> input_;
};

}  // namespace

bool RegisterPhotoGenerator(const std::string& name, const PhotoGeneratorFactory& factory,
                            const RegistrationSite& where) {
  PhotoGenerators().Add(name, factory, where);
  return dataset::RegisterGenerator(
      name,
      [factory](const recipe::Dict& section, const dataset::GeneratorContext& context) {
        FF_CHECK_MSG(context.recipe != nullptr, "a photo generator needs the recipe's input:");
        auto input = InputFromRecipe(*context.recipe, context.base_dir, context.seed);
        return std::make_unique<RecipePhotoGenerator>(factory(section, context, input), input);
      },
      where);
}

std::unique_ptr<dataset::Generator> MakePhotoGenerator(const std::string& name,
                                                       const recipe::Dict& section,
                                                       const dataset::GeneratorContext& context,
                                                       std::shared_ptr<const InputSource> input) {
  return PhotoGenerators().Get(name)(section, context, std::move(input));
}

std::shared_ptr<const InputSource> InputFromRecipe(const recipe::Dict& root,
                                                   const std::string& base_dir, uint64_t seed) {
  return std::make_shared<const InputSource>(ParseInputOptions(root.Child("input"), base_dir),
                                             seed);
}

std::string DescribeInput(const InputSource& input) {
  return input.builtin() ? "built-in " + input.options().builtin.finish + " surface"
                         : std::to_string(input.files().size()) + " image(s)";
}

}  // namespace flawforge::photo
