// Photometric-stereo captures (`flawforge ps`): a rig file, or a DiLiGenT
// folder's text files. The first byte picks which (even: rig.yaml, odd:
// DiLiGenT); the rest is the rig file, or the DiLiGenT files
// light_directions.txt, light_intensities.txt and filenames.txt separated
// by lines "--" (an empty part: the file is absent). The folder also holds
// four 6 x 4 16-bit images (img0..3.png; 001..004.png) and mask.png.
#include <cstddef>
#include <cstdint>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <string>
#include <string_view>
#include <vector>

#include "flawforge/ps/capture.h"
#include "tests/fuzz/fuzz_util.h"

namespace {

void WriteImages(const flawforge::fuzz::fs::path& dir, bool diligent) {
  for (int i = 0; i < 4; ++i) {
    const cv::Mat image(4, 6, CV_16UC1, cv::Scalar(1000 + 9000 * i));
    const std::string name = diligent ? "00" + std::to_string(i + 1) : "img" + std::to_string(i);
    cv::imwrite((dir / (name + ".png")).string(), image);
  }
  cv::Mat mask(4, 6, CV_8UC1, cv::Scalar(255));
  mask.at<uint8_t>(0, 0) = 0;
  cv::imwrite((dir / "mask.png").string(), mask);
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace flawforge;
  if (size == 0) return 0;
  const bool diligent = (data[0] & 1) != 0;
  const std::string_view text = fuzz::AsText(data + 1, size - 1);
  const fuzz::fs::path dir = fuzz::FreshDir();
  WriteImages(dir, diligent);
  if (diligent) {
    const std::vector<std::string_view> parts = fuzz::SplitParts(text, 3);
    const char* names[] = {"light_directions.txt", "light_intensities.txt", "filenames.txt"};
    for (size_t i = 0; i < 3; ++i) {
      if (!parts[i].empty()) fuzz::WriteBytes(dir / names[i], parts[i]);
    }
  } else {
    fuzz::WriteBytes(dir / "rig.yaml", text);
  }
  fuzz::Parse([&] { const ps::Capture capture = ps::ReadCapture(dir.string()); });
  return 0;
}
