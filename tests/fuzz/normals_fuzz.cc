// Ground-truth normal maps for `flawforge ps --truth`: MATLAB .mat files
// (matio, v5 / v7.3, DiLiGenT's Normal_gt), PNG and EXR. The first byte
// picks the extension; the rest is the file.
#include <array>
#include <cstddef>
#include <cstdint>
#include <opencv2/core.hpp>
#include <string>

#include "flawforge/ps/normal_io.h"
#include "tests/fuzz/fuzz_util.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace flawforge;
  if (size == 0) return 0;
  constexpr std::array<const char*, 3> kExt = {".mat", ".png", ".exr"};
  const fuzz::fs::path path =
      fuzz::FreshDir() / (std::string("normals") + kExt[data[0] % kExt.size()]);
  fuzz::WriteBytes(path, fuzz::AsText(data + 1, size - 1));
  fuzz::Parse([&] { const cv::Mat n = ps::ReadNormals(path.string()); });
  return 0;
}
