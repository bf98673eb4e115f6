#include "flawforge/dataset/rle.h"

#include <gtest/gtest.h>

#include "flawforge/util/error.h"
#include "flawforge/util/rng.h"

namespace flawforge::dataset {
namespace {

TEST(Rle, CountsAreColumnMajorStartingWithZeros) {
  cv::Mat m = cv::Mat::zeros(3, 2, CV_8UC1);
  m.at<uint8_t>(1, 0) = 255;  // column 0: 0 1 0 ; column 1: 0 0 1 (row 2)
  m.at<uint8_t>(2, 1) = 255;
  EXPECT_EQ(RleCounts(m), (std::vector<uint32_t>{1, 1, 3, 1}));
  cv::Mat full(2, 2, CV_8UC1, cv::Scalar(255));
  EXPECT_EQ(RleCounts(full), (std::vector<uint32_t>{0, 4}));
}

// A hand-checked encoding: counts [1, 1, 3, 1] -> "11;0" isn't obvious, so check
// the documented example of a single count: 5 -> '5' (5 + 48), 40 -> 'X1'.
TEST(Rle, StringOfSmallCounts) {
  EXPECT_EQ(RleToString({5}), "5");
  EXPECT_EQ(RleToString({40}), std::string(1, static_cast<char>((40 & 0x1f) + 48 + 0x20)) + "1");
}

TEST(Rle, RoundTripRandomMasks) {
  Rng rng(1, 0, Stream::kUser);
  for (int t = 0; t < 50; ++t) {
    const int h = 1 + static_cast<int>(rng.UniformInt(60)),
              w = 1 + static_cast<int>(rng.UniformInt(60));
    cv::Mat m(h, w, CV_8UC1);
    const double p = rng.Uniform();
    for (int y = 0; y < h; ++y) {
      for (int x = 0; x < w; ++x) m.at<uint8_t>(y, x) = rng.Uniform() < p ? 255 : 0;
    }
    const auto counts = RleCounts(m);
    const auto back = RleFromString(RleToString(counts));
    ASSERT_EQ(back, counts);
    ASSERT_EQ(cv::countNonZero(RleDecode(back, h, w) != m), 0);
  }
}

TEST(Rle, MalformedStringThrows) { EXPECT_THROW(RleFromString("\x01"), Error); }

}  // namespace
}  // namespace flawforge::dataset
