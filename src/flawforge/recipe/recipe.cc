#include "flawforge/recipe/recipe.h"

#include <filesystem>

#include "flawforge/util/file.h"

namespace flawforge::recipe {

Recipe ParseRecipe(const std::string& text, const std::string& path, const std::string& base_dir) {
  Recipe r;
  r.path = path;
  r.base_dir = base_dir;
  r.text = text;
  r.sha256 = Sha256Hex(text);
  r.root = Dict::Parse(text, path);
  const Dict& root = r.root;
  if (!root.Has("version")) {
    throw Error("the recipe has no 'version' key", root.location(),
                "add 'version: " + std::to_string(kRecipeVersion) + "' as the first line");
  }
  r.version = static_cast<int>(root.GetInt("version", 0));
  if (r.version < 1 || r.version > kRecipeVersion) {
    root.Fail("version",
              "recipe version " + std::to_string(r.version) +
                  " is not supported (this flawforge reads 1.." + std::to_string(kRecipeVersion) +
                  ")",
              "set version: " + std::to_string(kRecipeVersion) +
                  " (or use the flawforge release the recipe was written for)");
  }
  const int64_t seed = root.GetInt("seed", 0);
  if (seed < 0) root.Fail("seed", "must be >= 0", "use a non-negative integer seed");
  r.seed = static_cast<uint64_t>(seed);
  r.count = root.GetInt("count", r.count);
  if (r.count < 1 || r.count > 1'000'000'000) {
    root.Fail("count", "must be between 1 and 1e9", "set count: to the number of samples wanted");
  }
  r.generator = root.GetString("generator", r.generator);
  return r;
}

Recipe LoadRecipe(const std::string& path) {
  std::string base = std::filesystem::path(path).parent_path().string();
  return ParseRecipe(ReadFile(path), path, base);
}

}  // namespace flawforge::recipe
