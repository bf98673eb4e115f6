// The image decoders every route, capture, judge dataset, texture and mask
// goes through: strict JPEG and PNG, then OpenCV for TIFF, EXR and the rest,
// and the conversion to linear float. Then the same bytes as a file through
// the mask reader (any size, 16-bit scaled, first channel).
#include <cstddef>
#include <cstdint>
#include <opencv2/core.hpp>
#include <string>

#include "flawforge/dataset/real_defects.h"
#include "flawforge/image/io.h"
#include "tests/fuzz/fuzz_util.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace flawforge;
  const std::string bytes(fuzz::AsText(data, size));
  fuzz::Parse([&] {
    const cv::Mat raw = image::Decode(bytes, "fuzz input");
    const cv::Mat linear = image::RawToLinear(raw, image::ColorSpace::kSrgb, "fuzz input");
  });
  const fuzz::fs::path path = fuzz::FreshDir() / "mask.png";
  fuzz::WriteBytes(path, bytes);
  fuzz::Parse([&] { const cv::Mat mask = dataset::ReadBinaryMask(path.string()); });
  return 0;
}
