// The photo routes (route 1's surface defects and the DRAEM / CutPaste
// baselines): generators that draw their samples on base images, the
// recipe's `input:` section. They register here rather than with
// dataset/generator.h directly, so that the `input:` section is read only by
// generators that use it (in an optical recipe it is an unknown key, as any
// other), and so that tests and `fit-defects` can hand a generator base
// images already loaded:
//
//   FF_REGISTER_PHOTO_GENERATOR("draem", MakeDraemGenerator);
#pragma once

#include <functional>
#include <memory>
#include <string>

#include "flawforge/dataset/generator.h"
#include "flawforge/photo/input.h"
#include "flawforge/recipe/dict.h"
#include "flawforge/util/registry.h"

namespace flawforge::photo {

// Builds a photo generator from its recipe section and its base images.
using PhotoGeneratorFactory = std::function<std::unique_ptr<dataset::Generator>(
    const recipe::Dict& section, const dataset::GeneratorContext& context,
    std::shared_ptr<const InputSource> input)>;

// Registers `factory` under `name` twice: as a dataset generator that reads
// the base images from the recipe's `input:` section (GeneratorContext::recipe)
// and describes them (Generator::Describe), and for MakePhotoGenerator.
// `where` is the registration line (a name registered twice is an error at
// first use, util/registry.h).
bool RegisterPhotoGenerator(const std::string& name, const PhotoGeneratorFactory& factory,
                            const RegistrationSite& where = {});

// The photo generator `name` on the given base images. Throws flawforge::Error
// (with the nearest known name) for an unknown photo generator.
std::unique_ptr<dataset::Generator> MakePhotoGenerator(const std::string& name,
                                                       const recipe::Dict& section,
                                                       const dataset::GeneratorContext& context,
                                                       std::shared_ptr<const InputSource> input);

// The base images a recipe names: its `input:` section (an absent section is
// the built-in surface), relative paths against `base_dir`.
std::shared_ptr<const InputSource> InputFromRecipe(const recipe::Dict& root,
                                                   const std::string& base_dir, uint64_t seed);

// "built-in <finish> surface" or "N image(s)", for `flawforge validate`.
std::string DescribeInput(const InputSource& input);

}  // namespace flawforge::photo

#define FF_REGISTER_PHOTO_GENERATOR_CONCAT2(a, b) a##b
#define FF_REGISTER_PHOTO_GENERATOR_CONCAT(a, b) FF_REGISTER_PHOTO_GENERATOR_CONCAT2(a, b)
#define FF_REGISTER_PHOTO_GENERATOR(name, factory)                       \
  [[maybe_unused]] static const bool FF_REGISTER_PHOTO_GENERATOR_CONCAT( \
      ff_photo_generator_registered_, __LINE__) =                        \
      ::flawforge::photo::RegisterPhotoGenerator(name, factory, FF_REGISTRATION_SITE)
