#include "flawforge/photo/input.h"

#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <opencv2/imgproc.hpp>

#include "flawforge/testing/test_util.h"
#include "flawforge/util/error.h"

namespace flawforge::photo {
namespace {

// A disc of `inside` on a background of `outside` (linear), with pixel noise.
cv::Mat Disc(cv::Size size, cv::Point2d centre, double radius, float inside, float outside) {
  cv::Mat img(size, CV_32FC1);
  Rng rng(4, 0, Stream::kUser);
  for (int y = 0; y < size.height; ++y)
    for (int x = 0; x < size.width; ++x) {
      const bool in = std::hypot(x + 0.5 - centre.x, y + 0.5 - centre.y) < radius;
      img.at<float>(y, x) = (in ? inside : outside) * static_cast<float>(rng.Uniform(0.9, 1.1));
    }
  return img;
}

double IoU(const cv::Mat& a, const cv::Mat& b) {
  return static_cast<double>(cv::countNonZero(a & b)) / cv::countNonZero(a | b);
}

TEST(FindForegroundTest, FindsABrightDiscAtAnyPosition) {
  for (const cv::Point2d centre :
       {cv::Point2d(80, 70), cv::Point2d(150, 100), cv::Point2d(60, 60)}) {
    const cv::Size size(220, 170);
    const cv::Mat img = Disc(size, centre, 50, 0.6f, 0.12f);
    const cv::Mat fg = FindForeground(img, false);
    ASSERT_FALSE(fg.empty());
    ASSERT_EQ(fg.type(), CV_8UC1);
    cv::Mat truth = cv::Mat::zeros(size, CV_8UC1);
    cv::circle(truth, cv::Point(cvRound(centre.x - 0.5), cvRound(centre.y - 0.5)), 50, 255,
               cv::FILLED);
    EXPECT_GT(IoU(fg, truth), 0.97);
  }
  // A dark part on a bright background needs auto_dark.
  const cv::Mat dark = Disc({200, 160}, {100, 80}, 45, 0.1f, 0.7f);
  cv::Mat truth = cv::Mat::zeros(dark.size(), CV_8UC1);
  cv::circle(truth, {100, 80}, 45, 255, cv::FILLED);
  EXPECT_GT(IoU(FindForeground(dark, true), truth), 0.97);
  // 3-channel images work the same.
  cv::Mat color;
  cv::cvtColor(Disc({200, 160}, {100, 80}, 45, 0.6f, 0.12f), color, cv::COLOR_GRAY2BGR);
  EXPECT_GT(IoU(FindForeground(color, false), truth), 0.97);
}

TEST(FindForegroundTest, APartThatFillsTheImageGivesNoMask) {
  // A shaded, textured surface (one broad mode): no background to find.
  cv::Mat img(160, 200, CV_32FC1);
  Rng rng(2, 0, Stream::kUser);
  for (int y = 0; y < img.rows; ++y)
    for (int x = 0; x < img.cols; ++x) {
      img.at<float>(y, x) = static_cast<float>(0.3 + 0.002 * x + rng.Uniform(-0.05, 0.05));
    }
  EXPECT_TRUE(FindForeground(img, false).empty());
  EXPECT_TRUE(FindForeground(cv::Mat(50, 50, CV_32FC1, cv::Scalar(0.4)), false).empty());
  // A disc with a dark hole: the hole is part of the part.
  cv::Mat holed = Disc({200, 160}, {100, 80}, 50, 0.6f, 0.12f);
  cv::circle(holed, {100, 80}, 8, 0.1, cv::FILLED);
  const cv::Mat fg = FindForeground(holed, false);
  ASSERT_FALSE(fg.empty());
  EXPECT_EQ(fg.at<uint8_t>(80, 100), 255);
}

TEST(InputSourceTest, RoiMasksFromAFolderMatchTheImagesByName) {
  testing::ScratchDir dir;
  std::filesystem::create_directories(dir / "photos");
  std::filesystem::create_directories(dir / "masks");
  const cv::Mat photo(40, 60, CV_8UC1, cv::Scalar(120));
  for (const char* name : {"a", "b", "c"}) {
    image::Write((dir / "photos" / (std::string(name) + ".png")).string(), photo);
  }
  auto mask_with = [](cv::Rect r) {
    cv::Mat m = cv::Mat::zeros(40, 60, CV_8UC1);
    m(r).setTo(255);
    return m;
  };
  image::Write((dir / "masks" / "a_mask.png").string(), mask_with({0, 0, 10, 40}));
  image::Write((dir / "masks" / "b.png").string(), mask_with({50, 0, 10, 40}));
  image::Write((dir / "masks" / "c_roi.png").string(), mask_with({0, 0, 60, 5}));
  InputOptions o;
  o.images = (dir / "photos").string();
  for (const std::string& spec : {(dir / "masks").string(), (dir / "masks" / "*.png").string()}) {
    o.roi_mask = spec;
    const InputSource source(o, 1);
    EXPECT_EQ(source.Load(0).roi.at<uint8_t>(20, 5), 255);
    EXPECT_EQ(source.Load(0).roi.at<uint8_t>(20, 55), 0);
    EXPECT_EQ(source.Load(1).roi.at<uint8_t>(20, 55), 255);
    EXPECT_EQ(source.Load(2).roi.at<uint8_t>(2, 30), 255);
    EXPECT_EQ(cv::countNonZero(source.Load(2).roi), 60 * 5);
    EXPECT_EQ(source.Load(3).roi.at<uint8_t>(20, 5), 255);  // round-robin: image a again
  }
  // An image with no mask is an error naming it and the file that would fix it.
  image::Write((dir / "photos" / "d.png").string(), photo);
  o.roi_mask = (dir / "masks").string();
  const std::string err = testing::ErrorOf([&] { InputSource(o, 1); });
  EXPECT_NE(err.find("d.png"), std::string::npos) << err;
  EXPECT_NE(err.find("d_mask.png"), std::string::npos) << err;
  // A mask of the wrong size names the mask.
  std::filesystem::remove(dir / "photos" / "d.png");
  image::Write((dir / "masks" / "b.png").string(), cv::Mat(20, 20, CV_8UC1, cv::Scalar(255)));
  const InputSource source(o, 1);
  const std::string size_err = testing::ErrorOf([&] { source.Load(1); });
  EXPECT_NE(size_err.find("b.png"), std::string::npos) << size_err;
  EXPECT_NE(size_err.find("same size"), std::string::npos) << size_err;
}

// A photo cut short (a copy that stopped at 2,000 bytes) stops the run with
// its name: libjpeg would fill its missing rows by repeating the last one.
TEST(InputSourceTest, ATruncatedPhotoIsAnErrorNamingIt) {
  testing::ScratchDir dir;
  std::filesystem::create_directories(dir / "photos");
  cv::Mat photo(120, 160, CV_8UC3);
  cv::randu(photo, cv::Scalar::all(40), cv::Scalar::all(220));
  const std::string bytes = image::Encode(photo, ".jpg");
  ASSERT_GT(bytes.size(), 4000u);
  std::ofstream(dir / "photos" / "a.jpg", std::ios::binary) << bytes;
  std::ofstream(dir / "photos" / "b.jpg", std::ios::binary) << bytes.substr(0, 2000);
  InputOptions o;
  o.images = (dir / "photos").string();
  const InputSource source(o, 1);
  EXPECT_EQ(source.Load(0).linear.rows, 120);
  const std::string err = testing::ErrorOf([&] { source.Load(1); });
  EXPECT_NE(err.find("b.jpg"), std::string::npos) << err;
  EXPECT_NE(err.find("cut short"), std::string::npos) << err;
  // A 1-pixel photo is an error too.
  image::Write((dir / "photos" / "c.png").string(), cv::Mat(1, 1, CV_8UC3, cv::Scalar::all(90)));
  const InputSource three(o, 1);
  const std::string tiny = testing::ErrorOf([&] { three.Load(2); });
  EXPECT_NE(tiny.find("c.png"), std::string::npos) << tiny;
  EXPECT_NE(tiny.find("1x1"), std::string::npos) << tiny;
}

TEST(InputSourceTest, ForegroundAutoComesWithEachImage) {
  testing::ScratchDir dir;
  cv::Mat img;
  Disc({120, 100}, {60, 50}, 30, 0.6f, 0.1f).convertTo(img, CV_8U, 255.0);
  image::Write((dir / "part.png").string(), img);
  InputOptions o;
  o.images = (dir / "part.png").string();
  o.color_space = "linear";
  EXPECT_TRUE(InputSource(o, 1).Load(0).foreground.empty());  // foreground: none
  o.foreground = "auto";
  const cv::Mat fg = InputSource(o, 1).Load(0).foreground;
  ASSERT_EQ(fg.size(), cv::Size(120, 100));
  EXPECT_EQ(fg.at<uint8_t>(50, 60), 255);
  EXPECT_EQ(fg.at<uint8_t>(5, 5), 0);
  o.foreground = "autoo";
  EXPECT_THROW(o.Check(), Error);
}

}  // namespace
}  // namespace flawforge::photo
