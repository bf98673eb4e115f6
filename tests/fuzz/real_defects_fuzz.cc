// The list form of a user's real defects (`fit-defects`, `defect-quality`,
// route 1's exemplars): LIST.txt, one image path per line relative to the
// list, each in a <type>/ folder. The input is the list; the folder holds
// Crack/a.png with Crack/a_mask.png and Pit/b.jpg with Pit/b.png (8 x 6).
#include <cstddef>
#include <cstdint>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "flawforge/dataset/real_defects.h"
#include "tests/fuzz/fuzz_util.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace flawforge;
  const fuzz::fs::path dir = fuzz::FreshDir();
  fuzz::fs::create_directories(dir / "Crack");
  fuzz::fs::create_directories(dir / "Pit");
  const cv::Mat photo(6, 8, CV_8UC1, cv::Scalar(120));
  cv::Mat mask(6, 8, CV_8UC1, cv::Scalar(0));
  mask.at<uint8_t>(2, 3) = 255;
  cv::imwrite((dir / "Crack/a.png").string(), photo);
  cv::imwrite((dir / "Crack/a_mask.png").string(), mask);
  cv::imwrite((dir / "Pit/b.jpg").string(), photo);
  cv::imwrite((dir / "Pit/b.png").string(), mask);
  fuzz::WriteBytes(dir / "list.txt", fuzz::AsText(data, size));
  fuzz::Parse([&] {
    const dataset::RealDefectSet set = dataset::ReadRealDefects((dir / "list.txt").string());
    for (const dataset::RealDefect& d : set.items) {
      const dataset::RealDefectPixels pixels = dataset::LoadRealDefect(d);
    }
  });
  return 0;
}
