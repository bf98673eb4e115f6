// A scene file (`flawforge render`'s YAML: part, defects, material, camera,
// lights, render, sensor) through its parser and checks.
#include <cstddef>
#include <cstdint>

#include "flawforge/render/scene.h"
#include "tests/fuzz/fuzz_util.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace flawforge;
  const fuzz::fs::path dir = fuzz::FreshDir();
  fuzz::WriteStockFiles(dir);
  const fuzz::fs::path path = dir / "scene.yaml";
  fuzz::WriteBytes(path, fuzz::AsText(data, size));
  fuzz::Parse([&] { const render::SceneOptions scene = render::LoadScene(path.string()); });
  return 0;
}
