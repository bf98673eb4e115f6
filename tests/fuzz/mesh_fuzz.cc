// Mesh import (Assimp, then flawforge's repair and validation). The first
// byte picks the extension the file is given (Assimp chooses its reader
// by extension and content); the rest is the file.
#include <array>
#include <cstddef>
#include <cstdint>
#include <string>

#include "flawforge/geometry/mesh_io.h"
#include "tests/fuzz/fuzz_util.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace flawforge;
  if (size == 0) return 0;
  constexpr std::array<const char*, 4> kExt = {".stl", ".obj", ".ply", ".gltf"};
  const fuzz::fs::path path =
      fuzz::FreshDir() / (std::string("part") + kExt[data[0] % kExt.size()]);
  fuzz::WriteBytes(path, fuzz::AsText(data + 1, size - 1));
  fuzz::Parse([&] { const geometry::TriangleMesh mesh = geometry::ReadMesh(path.string()); });
  return 0;
}
