#include "flawforge/util/huge_pages.h"

#include <gtest/gtest.h>

#include <cstdint>

namespace flawforge {
namespace {

TEST(HugePages, LargeMatsAreAlignedAndBehaveLikeAnyMat) {
  cv::Mat big = MakeHugePageMat(1024, 1024, CV_32FC3);  // 12 MiB
  ASSERT_EQ(big.size(), cv::Size(1024, 1024));
  ASSERT_EQ(big.type(), CV_32FC3);
  EXPECT_TRUE(big.isContinuous());
  EXPECT_EQ(reinterpret_cast<uintptr_t>(big.data) % (uintptr_t{2} << 20), 0u);
  big.setTo(cv::Scalar(1, 2, 3));
  cv::Mat shared = big;  // a second header on the same buffer
  shared.at<cv::Vec3f>(5, 7) = cv::Vec3f(9, 9, 9);
  EXPECT_EQ(big.at<cv::Vec3f>(5, 7)[0], 9.0f);
  const cv::Mat copy = big.clone();
  big.release();
  EXPECT_EQ(shared.at<cv::Vec3f>(0, 0)[2], 3.0f);  // still alive through `shared`
  EXPECT_EQ(copy.at<cv::Vec3f>(5, 7)[1], 9.0f);
  // Re-creating with another size goes through the same allocator.
  shared.create(2048, 2048, CV_8UC1);
  EXPECT_EQ(reinterpret_cast<uintptr_t>(shared.data) % (uintptr_t{2} << 20), 0u);
  shared.setTo(7);
  EXPECT_EQ(cv::countNonZero(shared == 7), 2048 * 2048);
}

TEST(HugePages, SmallMatsToo) {
  cv::Mat small = MakeHugePageMat(cv::Size(3, 2), CV_16UC1);
  ASSERT_EQ(small.size(), cv::Size(3, 2));
  small.setTo(5);
  EXPECT_EQ(cv::sum(small)[0], 30.0);
}

}  // namespace
}  // namespace flawforge
