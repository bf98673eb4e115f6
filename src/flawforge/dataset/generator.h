// The generator interface every route implements, and its registry.
//
// A generator turns a sample index into a Sample as a pure function of
// (recipe, index): that one rule gives reproducibility, resume, any thread
// count and sharding. A new generator is one file plus one registration line:
//
//   FF_REGISTER_GENERATOR("surface", MakeSurfaceGenerator);
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "flawforge/dataset/sample.h"
#include "flawforge/recipe/dict.h"
#include "flawforge/util/error.h"
#include "flawforge/util/registry.h"

namespace flawforge::dataset {

class Generator {
 public:
  virtual ~Generator() = default;
  // Makes sample `index`. Thread-safe (const) and deterministic. Throws
  // flawforge::Error for bad input (e.g. a corrupt base image).
  virtual Sample Generate(int64_t index) const = 0;
  // What the generator works from, for `flawforge validate` (e.g. "input 40
  // image(s)"); empty when there is nothing to say.
  virtual std::string Describe() const { return {}; }
};

// What a generator factory gets besides its own recipe section.
struct GeneratorContext {
  // The recipe seed.
  uint64_t seed = 0;
  // Folder of the recipe file (relative paths resolve against it).
  std::string base_dir;
  // The whole recipe, for sections several routes share (the photo routes'
  // `input:`, see photo/route.h): a generator reads only what it uses, so a
  // section no generator reads stays an unknown key. Null when a generator is
  // built outside a recipe.
  const recipe::Dict* recipe = nullptr;
};

// Builds a generator from its recipe section (`surface:`, `draem:`, ...).
// Reads every key it uses from `section`; unread keys become errors later.
using GeneratorFactory =
    std::function<std::unique_ptr<Generator>(const recipe::Dict& section, const GeneratorContext&)>;

// Registers a generator (from a static initialiser, via FF_REGISTER_GENERATOR;
// `where` is that line). A name registered twice is an error at first use
// (util/registry.h).
bool RegisterGenerator(const std::string& name, GeneratorFactory factory,
                       const RegistrationSite& where = {});
// Throws flawforge::Error (with the nearest known name) for an unknown generator.
std::unique_ptr<Generator> MakeGenerator(const std::string& name, const recipe::Dict& section,
                                         const GeneratorContext& context);
// Registered generator names, sorted.
std::vector<std::string> GeneratorNames();
// The error for an unregistered generator `name` (what: "unknown generator
// 'NAME' (did you mean ...?)", fix: the registered names).
Error UnknownGeneratorError(const std::string& name);

}  // namespace flawforge::dataset

#define FF_REGISTER_GENERATOR_CONCAT2(a, b) a##b
#define FF_REGISTER_GENERATOR_CONCAT(a, b) FF_REGISTER_GENERATOR_CONCAT2(a, b)
#define FF_REGISTER_GENERATOR(name, factory)                                                \
  [[maybe_unused]] static const bool FF_REGISTER_GENERATOR_CONCAT(ff_generator_registered_, \
                                                                  __LINE__) =               \
      ::flawforge::dataset::RegisterGenerator(name, factory, FF_REGISTRATION_SITE)
