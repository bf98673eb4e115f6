// A recipe (YAML text) through the parser and every generator's, the
// dataset options' and each writer's checks: what `flawforge validate` runs.
// Relative paths resolve against a scratch folder holding only the stock
// files of fuzz_util.h (photos/*.png, texture maps, brdf.csv); any other file
// a recipe names is missing (an error). Built-in inputs (procedural
// surfaces, the built-in parts) are built.
#include <cstddef>
#include <cstdint>
#include <utility>

#include "flawforge/pipeline/generate.h"
#include "flawforge/recipe/recipe.h"
#include "tests/fuzz/fuzz_util.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace flawforge;
  const fuzz::fs::path dir = fuzz::FreshDir();
  fuzz::WriteStockFiles(dir);
  const fuzz::fs::path path = dir / "recipe.yaml";
  fuzz::WriteBytes(path, fuzz::AsText(data, size));
  fuzz::Parse([&] {
    recipe::Recipe r = recipe::LoadRecipe(path.string());
    const pipeline::Plan plan = pipeline::BuildPlan(std::move(r));
  });
  return 0;
}
