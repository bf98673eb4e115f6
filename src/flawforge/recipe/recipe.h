// A recipe file: its text, identity and top-level keys.
//
//   version: 1            # recipe format version (required)
//   seed: 7               # every sample is a pure function of (recipe, seed, index)
//   count: 300            # number of samples
//   input: {...}          # base images (see photo/input.h)
//   generator: surface    # surface | draem | cutpaste (registered generators)
//   surface: {...}        # the generator's own section, named after it
//   patches: {...}  split: {...}  writers: {...}   # dataset output (dataset/options.h)
#pragma once

#include <cstdint>
#include <string>

#include "flawforge/recipe/dict.h"

namespace flawforge::recipe {

// The newest recipe format this build reads.
inline constexpr int kRecipeVersion = 1;

struct Recipe {
  // Path as given, its folder (relative paths in the recipe resolve against it),
  // the exact text and its SHA-256.
  std::string path;
  std::string base_dir;
  std::string text;
  std::string sha256;
  int version = kRecipeVersion;
  uint64_t seed = 0;
  int64_t count = 100;
  std::string generator = "surface";
  // The parsed top level; sections are read from it.
  Dict root = Dict::Empty();
};

// Loads and parses a recipe file and reads its top-level scalars. Throws
// flawforge::Error (file:line:column) on bad YAML, a missing or newer version,
// or bad values.
Recipe LoadRecipe(const std::string& path);
// The same from text (`path` names it in errors; relative paths resolve against `base_dir`).
Recipe ParseRecipe(const std::string& text, const std::string& path, const std::string& base_dir);

}  // namespace flawforge::recipe
