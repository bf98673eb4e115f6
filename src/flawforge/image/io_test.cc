#include "flawforge/image/io.h"

#include <gtest/gtest.h>

#include <fstream>
#include <opencv2/imgcodecs.hpp>

#include "flawforge/testing/test_util.h"
#include "flawforge/util/error.h"
#include "flawforge/util/rng.h"

namespace flawforge::image {
namespace {

using testing::ScratchDir;

cv::Mat RandomImage(int type, int w, int h) {
  cv::Mat m(h, w, type);
  Rng rng(1, static_cast<uint64_t>(type), Stream::kUser);
  const int n = w * m.channels();
  for (int y = 0; y < h; ++y) {
    for (int i = 0; i < n; ++i) {
      switch (m.depth()) {
        case CV_8U:
          m.ptr<uint8_t>(y)[i] = static_cast<uint8_t>(rng.NextU32());
          break;
        case CV_16U:
          m.ptr<uint16_t>(y)[i] = static_cast<uint16_t>(rng.NextU32());
          break;
        default:
          m.ptr<float>(y)[i] = static_cast<float>(rng.Normal(10, 50));
          break;
      }
    }
  }
  return m;
}

struct Case {
  int type;
  const char* ext;
};

class LosslessRoundTrip : public ::testing::TestWithParam<Case> {};

TEST_P(LosslessRoundTrip, WriteThenReadIsExact) {
  ScratchDir dir;
  const cv::Mat m = RandomImage(GetParam().type, 37, 23);
  const std::string path = (dir / (std::string("img") + GetParam().ext)).string();
  const auto w = Write(path, m);
  EXPECT_EQ(w.sha256.size(), 64u);
  const cv::Mat back = Read(path);
  ASSERT_EQ(back.type(), m.type());
  ASSERT_EQ(back.size(), m.size());
  EXPECT_EQ(cv::norm(back, m, cv::NORM_INF), 0.0);
}

INSTANTIATE_TEST_SUITE_P(Formats, LosslessRoundTrip,
                         ::testing::Values(Case{CV_8UC1, ".png"}, Case{CV_8UC3, ".png"},
                                           Case{CV_16UC1, ".png"}, Case{CV_16UC3, ".png"},
                                           Case{CV_8UC1, ".tif"}, Case{CV_16UC3, ".tif"},
                                           Case{CV_32FC1, ".exr"}, Case{CV_32FC3, ".exr"},
                                           Case{CV_32FC1, ".tif"}));

TEST(ImageIo, JpegReads) {
  ScratchDir dir;
  cv::Mat m(32, 32, CV_8UC3, cv::Scalar(10, 128, 240));
  std::ofstream(dir / "a.jpg", std::ios::binary) << Encode(m, ".jpg");
  const cv::Mat back = Read((dir / "a.jpg").string());
  EXPECT_LT(cv::norm(back, m, cv::NORM_INF), 4.0);
}

TEST(ImageIo, CorruptAndMissingFilesAreNamed) {
  ScratchDir dir;
  std::ofstream(dir / "bad.png") << "\x89PNG garbage";
  try {
    Read((dir / "bad.png").string());
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(e.where().find("bad.png"), std::string::npos);
  }
  EXPECT_THROW(Read((dir / "none.png").string()), Error);
}

// A noisy photo-like image, so that its JPEG has entropy-coded data throughout.
cv::Mat NoisyImage(int type) {
  cv::Mat m(96, 128, type);
  Rng rng(4, 1, Stream::kUser);
  for (int y = 0; y < m.rows; ++y) {
    uint8_t* row = m.ptr<uint8_t>(y);
    for (int x = 0; x < m.cols * m.channels(); ++x) {
      row[x] = static_cast<uint8_t>(80 + x % 50 + rng.UniformInt(60));
    }
  }
  return m;
}

// libjpeg's decode equals OpenCV's (the strict path changes nothing for a
// good file), grey and colour.
TEST(ImageIo, StrictJpegDecodeEqualsOpenCvs) {
  for (const int type : {CV_8UC1, CV_8UC3}) {
    const std::string bytes = Encode(NoisyImage(type), ".jpg");
    const cv::Mat buf(1, static_cast<int>(bytes.size()), CV_8U,
                      const_cast<char*>(bytes.data()));  // NOLINT: read-only view
    const cv::Mat cv_decoded = cv::imdecode(buf, cv::IMREAD_UNCHANGED);
    const cv::Mat ours = Decode(bytes, "x.jpg");
    ASSERT_EQ(ours.type(), cv_decoded.type());
    EXPECT_EQ(cv::norm(ours, cv_decoded, cv::NORM_INF), 0.0) << type;
  }
}

// A JPEG cut short (cv::imdecode fills its missing rows by repeating the last
// one) and a PNG cut short or with a damaged byte are errors naming the file.
TEST(ImageIo, TruncatedAndDamagedFilesAreErrors) {
  ScratchDir dir;
  auto message = [&](const std::string& name, const std::string& bytes) {
    std::ofstream(dir / name, std::ios::binary) << bytes;
    try {
      Read((dir / name).string());
    } catch (const Error& e) {
      EXPECT_NE(e.where().find(name), std::string::npos) << e.where();
      EXPECT_FALSE(e.fix().empty());
      return e.what_text();
    }
    return std::string("no error");
  };
  const std::string jpeg = Encode(NoisyImage(CV_8UC3), ".jpg");
  ASSERT_GT(jpeg.size(), 4000u);
  EXPECT_NE(message("cut.jpg", jpeg.substr(0, 2000)).find("JPEG"), std::string::npos);
  // A header claiming 65000 x 65000 pixels is refused before anything is
  // allocated (libjpeg itself would allocate 12 GB of rows for it).
  std::string huge = jpeg;
  const size_t sof = huge.find("\xFF\xC0");
  ASSERT_NE(sof, std::string::npos);
  for (const size_t at : {sof + 5, sof + 7}) {
    huge[at] = static_cast<char>(0xFD);
    huge[at + 1] = static_cast<char>(0xE8);
  }
  EXPECT_NE(message("huge.jpg", huge).find("65000 x 65000"), std::string::npos)
      << message("huge.jpg", huge);
  const std::string png = Encode(NoisyImage(CV_8UC3), ".png");
  EXPECT_NE(message("cut.png", png.substr(0, png.size() / 2)).find("cut short"), std::string::npos);
  std::string flipped = png;
  flipped[flipped.size() / 2] = static_cast<char>(flipped[flipped.size() / 2] ^ 0x10);
  EXPECT_NE(message("flip.png", flipped).find("CRC"), std::string::npos);
  // Without IEND (the last 12 bytes).
  EXPECT_NE(message("noend.png", png.substr(0, png.size() - 12)).find("IEND"), std::string::npos);
  // TIFF and EXR cut short: their decoders report it.
  cv::Mat noisy_float;
  NoisyImage(CV_8UC3).convertTo(noisy_float, CV_32FC3, 1.0 / 255);
  for (const std::string ext : {".tif", ".exr"}) {
    const std::string full = Encode(ext == ".exr" ? noisy_float : NoisyImage(CV_8UC3), ext);
    EXPECT_NE(message("cut" + ext, full.substr(0, full.size() / 2)), "no error") << ext;
  }
  // The intact files still read.
  EXPECT_EQ(message("good.png", png), "no error");
  EXPECT_EQ(message("good.jpg", jpeg), "no error");
}

class LinearConversion : public ::testing::TestWithParam<int> {};

TEST_P(LinearConversion, SrgbRoundTripIsExact) {
  const int depth = GetParam();
  const cv::Mat fixed = RandomImage(CV_MAKETYPE(depth, 3), 64, 8);
  const int bits = depth == CV_8U ? 8 : 16;
  for (auto cs : {ColorSpace::kSrgb, ColorSpace::kLinear}) {
    const cv::Mat lin = ToLinear(fixed, cs);
    ASSERT_EQ(lin.depth(), CV_32F);
    const cv::Mat back = ToFixed(lin, bits, cs);
    EXPECT_EQ(cv::norm(back, fixed, cv::NORM_INF), 0.0) << "bits " << bits;
  }
}

INSTANTIATE_TEST_SUITE_P(Depths, LinearConversion, ::testing::Values(CV_8U, CV_16U));

// The table-driven 8-bit sRGB encoder agrees with the exact curve.
TEST(ImageIo, FastSrgbEncodeMatchesTheCurve) {
  cv::Mat lin(1, 200001, CV_32FC1);
  for (int i = 0; i < lin.cols; ++i) lin.at<float>(0, i) = static_cast<float>(i) / 200000.0f;
  const cv::Mat fast = ToFixed(lin, 8, ColorSpace::kSrgb);
  int mismatches = 0;
  for (int i = 0; i < lin.cols; ++i) {
    const auto exact = static_cast<int>(std::lround(LinearToSrgb(lin.at<float>(0, i)) * 255.0f));
    const int got = fast.at<uint8_t>(0, i);
    ASSERT_LE(std::abs(got - exact), 1) << i;
    mismatches += got != exact;
  }
  EXPECT_LT(mismatches, 20);  // only float ties at the half-codes may differ
}

TEST(ImageIo, SrgbCurve) {
  EXPECT_NEAR(SrgbToLinear(0.5f), 0.214f, 1e-3);
  EXPECT_NEAR(LinearToSrgb(SrgbToLinear(0.3f)), 0.3f, 1e-6);
  EXPECT_NEAR(LinearToSrgb(2.0f), 1.0f, 1e-6f);
  EXPECT_LE(LinearToSrgb(2.0f), 1.0f);
}

TEST(ImageIo, ReadLinearDropsAlphaAndKeepsGrey) {
  ScratchDir dir;
  cv::Mat rgba(8, 8, CV_8UC4, cv::Scalar(255, 0, 0, 128));
  Write((dir / "a.png").string(), rgba);
  const cv::Mat lin = ReadLinear((dir / "a.png").string(), ColorSpace::kSrgb);
  EXPECT_EQ(lin.channels(), 3);
  EXPECT_FLOAT_EQ(lin.at<cv::Vec3f>(0, 0)[0], 1.0f);
  cv::Mat grey(8, 8, CV_16UC1, cv::Scalar(65535));
  Write((dir / "g.png").string(), grey);
  EXPECT_EQ(ReadLinear((dir / "g.png").string(), ColorSpace::kLinear).channels(), 1);
}

}  // namespace
}  // namespace flawforge::image
