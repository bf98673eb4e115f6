// STEP and IGES import (Open CASCADE's readers, then sewing, tessellation
// and flawforge's validation). The first byte picks the extension the file
// is given (even: .step, odd: .igs); the rest is the file.
#include <cstddef>
#include <cstdint>
#include <string>

#include "flawforge/geometry/cad_io.h"
#include "tests/fuzz/fuzz_util.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace flawforge;
  if (size == 0) return 0;
  const fuzz::fs::path path =
      fuzz::FreshDir() / (std::string("part") + ((data[0] & 1) == 0 ? ".step" : ".igs"));
  fuzz::WriteBytes(path, fuzz::AsText(data + 1, size - 1));
  fuzz::Parse([&] { const geometry::TriangleMesh mesh = geometry::ReadCad(path.string()); });
  return 0;
}
