#include "flawforge/image/png.h"

#include <gtest/gtest.h>

#include <opencv2/imgcodecs.hpp>

#include "flawforge/util/rng.h"

namespace flawforge::image {
namespace {

class PngRoundTrip : public ::testing::TestWithParam<int> {};

// Whatever OpenCV (libpng) decodes from our bytes is the image we encoded.
TEST_P(PngRoundTrip, DecodesToTheSamePixels) {
  const int type = GetParam();
  for (const cv::Size size : {cv::Size(1, 1), cv::Size(37, 23), cv::Size(200, 200)}) {
    cv::Mat m(size, type);
    Rng rng(1, static_cast<uint64_t>(type), Stream::kUser);
    const size_t n = m.total() * m.elemSize();
    // Half smooth ramp, half noise: exercises both runs and literals.
    for (size_t i = 0; i < n; ++i)
      m.data[i] = i % 7 < 3 ? static_cast<uint8_t>(i / 7) : static_cast<uint8_t>(rng.NextU32());
    const std::string bytes = EncodePng(m);
    const cv::Mat back = cv::imdecode(
        cv::Mat(1, static_cast<int>(bytes.size()), CV_8U, const_cast<char*>(bytes.data())),
        cv::IMREAD_UNCHANGED);
    ASSERT_EQ(back.type(), m.type()) << size;
    ASSERT_EQ(back.size(), m.size());
    EXPECT_EQ(cv::norm(back, m, cv::NORM_INF), 0.0) << size;
    EXPECT_EQ(EncodePng(m), bytes);  // deterministic
  }
}

INSTANTIATE_TEST_SUITE_P(Types, PngRoundTrip,
                         ::testing::Values(CV_8UC1, CV_8UC3, CV_8UC4, CV_16UC1, CV_16UC3,
                                           CV_16UC4));

}  // namespace
}  // namespace flawforge::image
