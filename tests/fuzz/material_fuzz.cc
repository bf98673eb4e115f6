// A material file (YAML: a Principled BSDF's parameters, textures, a
// measured BRDF's keys) through its parser and checks.
#include <cstddef>
#include <cstdint>

#include "flawforge/render/material_io.h"
#include "tests/fuzz/fuzz_util.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace flawforge;
  const fuzz::fs::path dir = fuzz::FreshDir();
  fuzz::WriteStockFiles(dir);
  const fuzz::fs::path path = dir / "material.yaml";
  fuzz::WriteBytes(path, fuzz::AsText(data, size));
  fuzz::Parse([&] { const render::MaterialFile m = render::LoadMaterialFile(path.string()); });
  return 0;
}
