#include "flawforge/report/defect_crops.h"

#include <gtest/gtest.h>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "flawforge/util/error.h"

namespace flawforge::report {
namespace {

// Base64 back to bytes (the test's own decoder, to check the encoder's output).
std::string Unbase64(const std::string& text) {
  std::string out;
  int bits = 0, acc = 0;
  for (char c : text) {
    int v = -1;
    if (c >= 'A' && c <= 'Z') v = c - 'A';
    if (c >= 'a' && c <= 'z') v = c - 'a' + 26;
    if (c >= '0' && c <= '9') v = c - '0' + 52;
    if (c == '+') v = 62;
    if (c == '/') v = 63;
    if (v < 0) continue;
    acc = (acc << 6) | v;
    bits += 6;
    if (bits >= 8) {
      bits -= 8;
      out += static_cast<char>((acc >> bits) & 0xff);
    }
  }
  return out;
}

// A 200 x 150 image of type `type` at mid level with a dark disc (the
// defect) of radius 6 at (60, 70); `mask` gets the disc.
cv::Mat DiscImage(int type, cv::Mat* mask) {
  *mask = cv::Mat::zeros(150, 200, CV_8UC1);
  cv::circle(*mask, {60, 70}, 6, cv::Scalar(255), -1);
  const int depth = CV_MAT_DEPTH(type);
  const double full = depth == CV_8U ? 255.0 : depth == CV_16U ? 65535.0 : 1.0;
  cv::Mat image(150, 200, type, cv::Scalar::all(0.5 * full));
  image.setTo(cv::Scalar::all(0.05 * full), *mask);
  return image;
}

class DefectCropByType : public ::testing::TestWithParam<int> {};

TEST_P(DefectCropByType, OutlinesTheDefectAndKeepsItsPixels) {
  cv::Mat mask;
  const cv::Mat image = DiscImage(GetParam(), &mask);
  CropOptions o;
  o.side_px = 96;
  o.outline_bgr = cv::Scalar(0, 0, 255);
  const cv::Mat crop = DefectCrop(image, mask, o);
  ASSERT_EQ(crop.type(), CV_8UC3);
  ASSERT_EQ(crop.size(), cv::Size(96, 96));
  // The disc (13 px) sits in a 48-px window (min_window_px): at the centre, dark.
  const cv::Vec3b centre = crop.at<cv::Vec3b>(48, 48);
  EXPECT_LT(centre[0], 80);
  EXPECT_EQ(centre[0], centre[2]);  // the outline is not drawn over the defect
  // Red outline pixels exist, and the corners are the background, not red.
  int red = 0;
  for (int y = 0; y < crop.rows; ++y) {
    for (int x = 0; x < crop.cols; ++x) {
      const cv::Vec3b p = crop.at<cv::Vec3b>(y, x);
      red += p == cv::Vec3b(0, 0, 255);
    }
  }
  EXPECT_GT(red, 20);
  EXPECT_NE(crop.at<cv::Vec3b>(2, 2), cv::Vec3b(0, 0, 255));
  EXPECT_GT(crop.at<cv::Vec3b>(2, 2)[1], 100);  // mid-level background, display-encoded
}

INSTANTIATE_TEST_SUITE_P(Types, DefectCropByType,
                         ::testing::Values(CV_8UC1, CV_16UC1, CV_32FC1, CV_8UC3, CV_16UC3,
                                           CV_32FC3));

TEST(ToDisplay8, EncodesFloatAsSrgbAndScales16Bit) {
  EXPECT_EQ(ToDisplay8(cv::Mat(1, 1, CV_32FC1, cv::Scalar(0.5))).at<uint8_t>(0, 0), 188);
  EXPECT_EQ(ToDisplay8(cv::Mat(1, 1, CV_16UC1, cv::Scalar(65535))).at<uint8_t>(0, 0), 255);
  EXPECT_EQ(ToDisplay8(cv::Mat(1, 1, CV_8UC1, cv::Scalar(77))).at<uint8_t>(0, 0), 77);
}

TEST(DefectWindow, GrowsByTheMarginAndStaysInsideTheImage) {
  cv::Mat mask = cv::Mat::zeros(100, 300, CV_8UC1);
  CropOptions o;
  o.margin = 0.5;
  o.min_window_px = 10;
  mask(cv::Rect(100, 40, 20, 10)).setTo(255);
  EXPECT_EQ(DefectWindow(mask, o), cv::Rect(90, 25, 40, 40));  // 20 * (1 + 2 * 0.5)
  // Near the left edge the window slides right instead of leaving the image.
  mask.setTo(0);
  mask(cv::Rect(0, 40, 20, 10)).setTo(255);
  EXPECT_EQ(DefectWindow(mask, o), cv::Rect(0, 25, 40, 40));
  // A window taller than the image is centred on it vertically.
  mask.setTo(0);
  mask(cv::Rect(100, 0, 150, 100)).setTo(255);
  const cv::Rect w = DefectWindow(mask, o);
  EXPECT_EQ(w.width, 300);
  EXPECT_EQ(w.y, -100);
  // A tiny defect gets at least min_window_px of context.
  mask.setTo(0);
  mask.at<uint8_t>(50, 150) = 255;
  o.min_window_px = 32;
  EXPECT_EQ(DefectWindow(mask, o).width, 32);
}

TEST(DefectCrop, PadsOutsideTheImageAndLabels) {
  cv::Mat mask = cv::Mat::zeros(40, 40, CV_8UC1);
  mask(cv::Rect(0, 0, 30, 30)).setTo(255);
  const cv::Mat image(40, 40, CV_8UC1, cv::Scalar(250));
  CropOptions o;
  o.side_px = 64;
  o.outline_px = 0;
  const cv::Mat plain = DefectCrop(image, mask, o);
  // 30 * 2.2 = 66 px > 40: padded with mid-grey where the window leaves the image.
  EXPECT_EQ(plain.at<cv::Vec3b>(0, 0), cv::Vec3b(128, 128, 128));
  EXPECT_EQ(plain.at<cv::Vec3b>(32, 32), cv::Vec3b(250, 250, 250));
  const cv::Mat labelled = DefectCrop(image, mask, o, "pit 12 um");
  // The label strip darkens the bottom rows.
  EXPECT_LT(cv::mean(labelled.rowRange(58, 64))[0], cv::mean(plain.rowRange(58, 64))[0] - 50);
  EXPECT_EQ(cv::norm(labelled.rowRange(0, 40), plain.rowRange(0, 40), cv::NORM_INF), 0.0);
}

TEST(DefectCrop, StretchMakesAFaintDefectVisible) {
  cv::Mat mask;
  cv::Mat image = DiscImage(CV_8UC1, &mask);
  image.setTo(128);
  image.setTo(122, mask);
  CropOptions o;
  o.outline_px = 0;
  o.stretch = true;
  const cv::Mat crop = DefectCrop(image, mask, o);
  EXPECT_LT(crop.at<cv::Vec3b>(64, 64)[0], 20);
  EXPECT_GT(crop.at<cv::Vec3b>(2, 2)[0], 235);
}

TEST(DefectCrop, WrongSizedMaskIsAnError) {
  cv::Mat mask;
  const cv::Mat image = DiscImage(CV_8UC1, &mask);
  EXPECT_THROW(DefectCrop(image, mask(cv::Rect(0, 0, 100, 100)).clone(), CropOptions{}), Error);
  CropOptions bad;
  bad.side_px = 4;
  EXPECT_THROW(DefectCrop(image, mask, bad), Error);
}

TEST(OutlinedThumbnail, KeepsAnOutlineOfAOnePixelDefect) {
  cv::Mat image(1000, 800, CV_8UC1, cv::Scalar(90));
  cv::Mat mask = cv::Mat::zeros(image.size(), CV_8UC1);
  mask.at<uint8_t>(503, 397) = 255;
  const cv::Mat thumb = OutlinedThumbnail(image, {mask}, {cv::Scalar(255, 0, 0)}, 100);
  EXPECT_EQ(thumb.size(), cv::Size(80, 100));
  cv::Mat blue;
  cv::inRange(thumb, cv::Scalar(255, 0, 0), cv::Scalar(255, 0, 0), blue);
  EXPECT_GE(cv::countNonZero(blue), 4);
  // Never enlarged.
  EXPECT_EQ(OutlinedThumbnail(image, {}, {}, 5000).size(), image.size());
}

TEST(ContactSheet, LaysTilesOutInAGrid) {
  std::vector<cv::Mat> tiles;
  for (int i = 0; i < 5; ++i) tiles.emplace_back(i == 1 ? 12 : 10, 20, CV_8UC1, cv::Scalar(200));
  const cv::Mat sheet = ContactSheet(tiles, 3, 4, cv::Scalar(0, 0, 0));
  EXPECT_EQ(sheet.size(), cv::Size(3 * 20 + 4 * 4, 2 * 12 + 3 * 4));
  // Cell (row 1, col 1) holds the fifth tile; cell (row 1, col 2) is empty.
  EXPECT_EQ(sheet.at<cv::Vec3b>(4 + 12 + 4 + 6, 4 + 24 + 10), cv::Vec3b(200, 200, 200));
  EXPECT_EQ(sheet.at<cv::Vec3b>(4 + 12 + 4 + 6, 4 + 48 + 10), cv::Vec3b(0, 0, 0));
  EXPECT_TRUE(ContactSheet({}, 3).empty());
}

TEST(ImageDataUri, DecodesBackToTheImage) {
  cv::Mat image(30, 50, CV_8UC3, cv::Scalar(10, 120, 240));
  const std::string jpg = ImageDataUri(image);
  ASSERT_EQ(jpg.rfind("data:image/jpeg;base64,", 0), 0u);
  const std::string bytes = Unbase64(jpg.substr(jpg.find(',') + 1));
  const cv::Mat back =
      cv::imdecode(std::vector<uchar>(bytes.begin(), bytes.end()), cv::IMREAD_UNCHANGED);
  ASSERT_EQ(back.size(), image.size());
  EXPECT_LT(cv::norm(back, image, cv::NORM_INF), 12.0);
  const std::string png = ImageDataUri(cv::Mat(4, 4, CV_32FC1, cv::Scalar(1.0)), ".png");
  ASSERT_EQ(png.rfind("data:image/png;base64,", 0), 0u);
  const std::string pbytes = Unbase64(png.substr(png.find(',') + 1));
  const cv::Mat pback =
      cv::imdecode(std::vector<uchar>(pbytes.begin(), pbytes.end()), cv::IMREAD_UNCHANGED);
  ASSERT_EQ(pback.type(), CV_8UC1);
  EXPECT_EQ(pback.at<uint8_t>(0, 0), 255);
}

}  // namespace
}  // namespace flawforge::report
