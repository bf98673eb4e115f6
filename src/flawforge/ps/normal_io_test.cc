#include "flawforge/ps/normal_io.h"

#include <gtest/gtest.h>
#include <matio.h>

#include <cstring>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "flawforge/image/io.h"
#include "flawforge/ps/ps_testing.h"
#include "flawforge/testing/test_util.h"
#include "flawforge/util/error.h"

namespace flawforge::ps {
namespace {

using flawforge::testing::ScratchDir;

// Writes an H x W x 3 double array named `name` to a compressed MAT v5 file.
void WriteMat(const std::string& path, const std::string& name, const cv::Mat& normal,
              bool three_d = true, mat_ft format = MAT_FT_MAT5,
              matio_compression compression = MAT_COMPRESSION_ZLIB) {
  mat_t* mat = Mat_CreateVer(path.c_str(), nullptr, format);
  ASSERT_NE(mat, nullptr);
  const int h = normal.rows, w = normal.cols;
  std::vector<double> data(static_cast<size_t>(h) * w * 3);
  for (int r = 0; r < h; ++r) {
    for (int c = 0; c < w; ++c) {
      for (int k = 0; k < 3; ++k) {
        data[r + static_cast<size_t>(c) * h + static_cast<size_t>(k) * h * w] =
            normal.at<cv::Vec3f>(r, c)[k];
      }
    }
  }
  size_t dims[3] = {static_cast<size_t>(h), static_cast<size_t>(w), 3};
  if (!three_d) dims[1] = static_cast<size_t>(w) * 3;
  matvar_t* var = Mat_VarCreate(name.c_str(), MAT_C_DOUBLE, MAT_T_DOUBLE, three_d ? 3 : 2, dims,
                                data.data(), 0);
  ASSERT_NE(var, nullptr);
  ASSERT_EQ(Mat_VarWrite(mat, var, compression), 0);
  Mat_VarFree(var);
  Mat_Close(mat);
}

cv::Mat Sphere(cv::Mat* mask) { return testing::SphereNormals(40, 18.0, mask); }

TEST(NormalIo, PngIsSixteenBitRgbOfXyz) {
  ScratchDir dir;
  cv::Mat mask;
  const cv::Mat n = Sphere(&mask);
  const std::string path = (dir / "normal.png").string();
  WriteNormalPng(path, n);
  const cv::Mat raw = cv::imread(path, cv::IMREAD_UNCHANGED);
  ASSERT_EQ(raw.type(), CV_16UC3);
  // OpenCV's channel 2 is the file's R, which must hold x.
  const cv::Vec3f v = n.at<cv::Vec3f>(10, 30);
  EXPECT_NEAR(raw.at<cv::Vec3w>(10, 30)[2] / 65535.0, (v[0] + 1) / 2, 1e-4);
  EXPECT_NEAR(raw.at<cv::Vec3w>(10, 30)[1] / 65535.0, (v[1] + 1) / 2, 1e-4);
  EXPECT_NEAR(raw.at<cv::Vec3w>(10, 30)[0] / 65535.0, (v[2] + 1) / 2, 1e-4);
  const cv::Mat back = ReadNormals(path);
  const AngularErrorStats e = AngularError(back, n, mask);
  EXPECT_LT(e.mean_deg, 0.01);
  EXPECT_EQ(e.pixels, cv::countNonZero(mask));
  // Missing normals stay missing.
  EXPECT_EQ(back.at<cv::Vec3f>(0, 0), cv::Vec3f(0, 0, 0));
}

TEST(NormalIo, ExrAndPfmRoundTrip) {
  ScratchDir dir;
  cv::Mat mask;
  const cv::Mat n = Sphere(&mask);
  WriteNormalExr((dir / "n.exr").string(), n);
  EXPECT_LT(AngularError(ReadNormals((dir / "n.exr").string()), n, mask).mean_deg, 1e-3);
  // A PFM written by another tool, RGB = xyz (OpenCV writes BGR as RGB).
  cv::Mat bgr;
  cv::cvtColor(n, bgr, cv::COLOR_RGB2BGR);
  ASSERT_TRUE(cv::imwrite((dir / "n.pfm").string(), bgr));
  const cv::Mat pfm = ReadNormals((dir / "n.pfm").string());
  EXPECT_LT(AngularError(pfm, n, mask).mean_deg, 1e-3);
}

TEST(NormalIo, MatV5CompressedRoundTrip) {
  ScratchDir dir;
  cv::Mat mask;
  const cv::Mat n = Sphere(&mask);
  WriteMat((dir / "Normal_gt.mat").string(), "Normal_gt", n);
  const cv::Mat back = ReadNormals((dir / "Normal_gt.mat").string());
  ASSERT_EQ(back.size(), n.size());
  EXPECT_LT(cv::norm(back, n, cv::NORM_INF), 1e-6);
  // Another name: the only H x W x 3 array is taken.
  WriteMat((dir / "other.mat").string(), "normals", n);
  EXPECT_LT(cv::norm(ReadNormals((dir / "other.mat").string()), n, cv::NORM_INF), 1e-6);
  // A 2-D array is refused with the path in the message.
  WriteMat((dir / "flat.mat").string(), "Normal_gt", n, /*three_d=*/false);
  try {
    ReadNormals((dir / "flat.mat").string());
    FAIL() << "2-D array accepted";
  } catch (const Error& e) {
    EXPECT_NE(e.where().find("flat.mat"), std::string::npos);
  }
  // Cut short, and with its compressed data damaged: errors naming the file
  // (matio's own reports; the fuzz target tests/fuzz/normals_fuzz.cc tries more).
  const std::string mat = ReadFile(dir / "Normal_gt.mat");
  WriteFileAtomic(dir / "cut.mat", mat.substr(0, mat.size() / 2));
  std::string flipped = mat;
  for (size_t i = 200; i < flipped.size(); i += 97)
    flipped[i] = static_cast<char>(flipped[i] ^ 0x5a);
  WriteFileAtomic(dir / "flipped.mat", flipped);
  for (const char* name : {"cut.mat", "flipped.mat"}) {
    try {
      const cv::Mat m = ReadNormals((dir / name).string());
      ADD_FAILURE() << name << " read as " << m.rows << " x " << m.cols;
    } catch (const Error& e) {
      EXPECT_NE(e.where().find(name), std::string::npos) << e.Format();
    }
  }
  WriteFileAtomic(dir / "junk.mat", "not a mat file");
  EXPECT_THROW(ReadNormals((dir / "junk.mat").string()), Error);
  EXPECT_THROW(ReadNormals((dir / "missing.mat").string()), Error);
  EXPECT_THROW(ReadNormals((dir / "n.bmp").string()), Error);
}

TEST(NormalIo, MatUncompressedAndV73RoundTrip) {
  ScratchDir dir;
  cv::Mat mask;
  const cv::Mat n = Sphere(&mask);
  WriteMat((dir / "plain.mat").string(), "Normal_gt", n, true, MAT_FT_MAT5, MAT_COMPRESSION_NONE);
  EXPECT_LT(cv::norm(ReadNormals((dir / "plain.mat").string()), n, cv::NORM_INF), 1e-6);
  WriteMat((dir / "v73.mat").string(), "Normal_gt", n, true, MAT_FT_MAT73);
  EXPECT_LT(cv::norm(ReadNormals((dir / "v73.mat").string()), n, cv::NORM_INF), 1e-6);
}

// A size the file cannot back is refused before matio allocates it (matio
// would malloc what the file claims: tests/fuzz found 2.8 GB from 200 bytes).
TEST(NormalIo, MatSizesTheFileCannotHoldAreRefused) {
  ScratchDir dir;
  cv::Mat mask;
  const cv::Mat n = Sphere(&mask);
  WriteMat((dir / "plain.mat").string(), "Normal_gt", n, true, MAT_FT_MAT5, MAT_COMPRESSION_NONE);
  const std::string mat = ReadFile(dir / "plain.mat");
  // Layout: header (128), miMATRIX tag (8), flags (16), dimensions tag at
  // 152 with H, W, 3 at 160, then the name's tag at 176 (9 bytes: not small).
  ASSERT_EQ(mat[152], 5);  // miINT32
  ASSERT_EQ(mat[176], 1);  // miINT8
  const auto put = [](std::string s, size_t at, uint32_t v) {
    std::memcpy(&s[at], &v, 4);
    return s;
  };
  const std::pair<const char*, std::string> cases[] = {
      {"dims.mat", put(mat, 160, 0x7fffffffu)},      // 2^31 rows
      {"name.mat", put(mat, 180, 0xa0000000u)},      // a 2.7 GB name
      {"outer.mat", put(mat, 132, 0xf0000000u)},     // a 4 GB variable
      {"cut.mat", mat.substr(0, mat.size() - 100)},  // its last bytes lost
  };
  for (const auto& [name, bytes] : cases) {
    WriteFileAtomic(dir / name, bytes);
    try {
      const cv::Mat m = ReadNormals((dir / name).string());
      ADD_FAILURE() << name << " read as " << m.rows << " x " << m.cols;
    } catch (const Error& e) {
      EXPECT_NE(e.what_text().find("damaged or cut short"), std::string::npos) << e.Format();
      EXPECT_NE(e.where().find(name), std::string::npos) << e.Format();
    }
  }
  // A MAT v4 file (no endian mark) cannot hold H x W x 3 and is refused as such.
  std::string v4 = mat;
  v4[126] = 'x';
  WriteFileAtomic(dir / "v4.mat", v4);
  try {
    ReadNormals((dir / "v4.mat").string());
    ADD_FAILURE() << "v4.mat read";
  } catch (const Error& e) {
    EXPECT_NE(e.what_text().find("v4"), std::string::npos) << e.Format();
  }
}

TEST(NormalIo, AngularErrorOfAKnownRotation) {
  cv::Mat mask;
  const cv::Mat n = Sphere(&mask);
  // Tilt every normal by 10 degrees about an axis perpendicular to it.
  const double a = 10.0 * CV_PI / 180.0;
  cv::Mat rotated = n.clone();
  for (int r = 0; r < n.rows; ++r) {
    for (int c = 0; c < n.cols; ++c) {
      const cv::Vec3d v(n.at<cv::Vec3f>(r, c));
      if (cv::norm(v) < 0.5) continue;
      cv::Vec3d axis = v.cross(cv::Vec3d(0.3, 0.5, 0.8));
      axis /= cv::norm(axis);
      rotated.at<cv::Vec3f>(r, c) = cv::Vec3f(std::cos(a) * v + std::sin(a) * axis.cross(v));
    }
  }
  const AngularErrorStats e = AngularError(rotated, n, mask);
  EXPECT_NEAR(e.mean_deg, 10.0, 1e-3);
  EXPECT_NEAR(e.median_deg, 10.0, 1e-3);
  EXPECT_THROW(AngularError(rotated, n, cv::Mat::zeros(n.size(), CV_8UC1)), Error);
  EXPECT_THROW(AngularError(rotated(cv::Rect(0, 0, 10, 10)).clone(), n, {}), Error);
}

}  // namespace
}  // namespace flawforge::ps
