#include "flawforge/ps/capture.h"

#include <gtest/gtest.h>

#include <fstream>
#include <opencv2/imgcodecs.hpp>

#include "flawforge/image/io.h"
#include "flawforge/render/bsdf.h"
#include "flawforge/testing/test_util.h"
#include "flawforge/util/error.h"

namespace flawforge::ps {
namespace {

using flawforge::testing::ScratchDir;

void WriteText(const fs::path& path, const std::string& text) { std::ofstream(path) << text; }

// A 4-light DiLiGenT-layout fixture: 8x6 16-bit images of constant value
// 1000 * (i + 1), a mask with the left half set.
void WriteFixture(const fs::path& dir, bool with_filenames = true) {
  WriteText(dir / "light_directions.txt",
            "0 0 1\n0.5 0 0.8660254\n\n# a comment\n0 0.5 0.8660254\n-0.5 0 1.7320508\n");
  WriteText(dir / "light_intensities.txt", "1 1 1\n2 2 2\n1 2 3\n0.5 0.5 0.5\n");
  std::string names;
  for (int i = 0; i < 4; ++i) {
    const std::string name = "img" + std::to_string(i) + ".png";
    cv::Mat img(6, 8, CV_16UC3, cv::Scalar::all(1000.0 * (i + 1)));
    ASSERT_TRUE(cv::imwrite((dir / name).string(), img));
    names += name + "\n";
  }
  if (with_filenames) WriteText(dir / "filenames.txt", names);
  cv::Mat mask = cv::Mat::zeros(6, 8, CV_8UC3);
  mask(cv::Rect(0, 0, 4, 6)).setTo(cv::Scalar::all(255));
  ASSERT_TRUE(cv::imwrite((dir / "mask.png").string(), mask));
}

// The Error a call throws (fails the test if none).
template <typename F>
Error ErrorOf(F&& f) {
  try {
    f();
  } catch (const Error& e) {
    return e;
  }
  ADD_FAILURE() << "no flawforge::Error thrown";
  return Error("none");
}

TEST(Capture, ReadsDiligentLayout) {
  ScratchDir dir;
  WriteFixture(dir.path());
  for (bool with_names : {true, false}) {
    if (!with_names) fs::remove(dir / "filenames.txt");
    const Capture cap = ReadCapture(dir.path().string());
    ASSERT_EQ(cap.images.size(), 4u);
    // 16-bit PNGs stay 16-bit codes, scaled to linear by image_scale.
    EXPECT_EQ(cap.images[0].type(), CV_16UC3);
    EXPECT_DOUBLE_EQ(cap.image_scale, 1.0 / 65535.0);
    EXPECT_NEAR(cap.images[2].at<cv::Vec3w>(3, 3)[0] * cap.image_scale, 3000.0 / 65535.0, 1e-9);
    // The last direction was not unit length; it is normalised.
    EXPECT_NEAR(cap.light_directions[3][0], -0.5 / std::sqrt(0.25 + 3.0), 1e-6);
    EXPECT_NEAR(cv::norm(cap.light_directions[3]), 1.0, 1e-9);
    EXPECT_EQ(cap.light_intensities[2], cv::Vec3d(1, 2, 3));
    EXPECT_EQ(cv::countNonZero(cap.mask), 24);
    EXPECT_EQ(cap.image_paths[1], (dir / "img1.png").string());
  }
}

TEST(Capture, MixedBitDepthsAreReadAsFloat) {
  ScratchDir dir;
  WriteFixture(dir.path());
  // One 8-bit image among 16-bit ones: every image becomes linear float.
  ASSERT_TRUE(
      cv::imwrite((dir / "img1.png").string(), cv::Mat(6, 8, CV_8UC3, cv::Scalar::all(51))));
  const Capture cap = ReadCapture(dir.path().string());
  EXPECT_EQ(cap.images[0].type(), CV_32FC3);
  EXPECT_EQ(cap.image_scale, 1.0);
  EXPECT_NEAR(cap.images[1].at<cv::Vec3f>(2, 2)[0], 51.0 / 255.0, 1e-6);
  EXPECT_NEAR(cap.images[2].at<cv::Vec3f>(3, 3)[0], 3000.0 / 65535.0, 1e-6);
}

TEST(Capture, DiligentErrorsNameFileLineAndFix) {
  ScratchDir dir;
  WriteFixture(dir.path());
  const std::string d = dir.path().string();
  // A malformed line: which file and line.
  WriteText(dir / "light_directions.txt", "0 0 1\n0.5 0 0.87\n0 0.5\n-0.5 0 0.87\n");
  Error e = ErrorOf([&] { ReadCapture(d); });
  EXPECT_NE(e.where().find("light_directions.txt:3"), std::string::npos) << e.Format();
  EXPECT_FALSE(e.fix().empty());
  WriteText(dir / "light_directions.txt", "0 0 1\n0.5 0 0.87 4\n0 0.5 0.87\n-0.5 0 0.87\n");
  e = ErrorOf([&] { ReadCapture(d); });
  EXPECT_NE(e.where().find("light_directions.txt:2"), std::string::npos) << e.Format();
  // Mismatched counts.
  WriteText(dir / "light_directions.txt", "0 0 1\n0.5 0 0.87\n0 0.5 0.87\n");
  e = ErrorOf([&] { ReadCapture(d); });
  EXPECT_NE(e.Format().find("light_intensities.txt has 4 lines"), std::string::npos) << e.Format();
  WriteText(dir / "light_intensities.txt", "1 1 1\n1 1 1\n1 1 1\n");
  e = ErrorOf([&] { ReadCapture(d); });
  EXPECT_NE(e.Format().find("found 4 images but 3 light directions"), std::string::npos)
      << e.Format();
  // A missing image.
  WriteFixture(dir.path());
  WriteText(dir / "filenames.txt", "img0.png\nimg1.png\nnope.png\nimg3.png\n");
  e = ErrorOf([&] { ReadCapture(d); });
  EXPECT_NE(e.where().find("filenames.txt:3"), std::string::npos) << e.Format();
  // A size mismatch.
  WriteFixture(dir.path());
  ASSERT_TRUE(
      cv::imwrite((dir / "img2.png").string(), cv::Mat(5, 8, CV_16UC3, cv::Scalar::all(7))));
  e = ErrorOf([&] { ReadCapture(d); });
  EXPECT_NE(e.Format().find("8x5"), std::string::npos) << e.Format();
  EXPECT_NE(e.where().find("img2.png"), std::string::npos) << e.Format();
  // A wrong-size mask.
  WriteFixture(dir.path());
  ASSERT_TRUE(cv::imwrite((dir / "mask.png").string(), cv::Mat(3, 3, CV_8UC1, cv::Scalar(255))));
  e = ErrorOf([&] { ReadCapture(d); });
  EXPECT_NE(e.where().find("mask.png"), std::string::npos) << e.Format();
  // Bad intensity, not a folder.
  WriteFixture(dir.path());
  WriteText(dir / "light_intensities.txt", "1 1 1\n1 0 1\n1 1 1\n1 1 1\n");
  e = ErrorOf([&] { ReadCapture(d); });
  EXPECT_NE(e.where().find("light_intensities.txt:2"), std::string::npos) << e.Format();
  EXPECT_THROW(ReadCapture((dir / "absent").string()), Error);
  fs::remove(dir / "light_directions.txt");
  EXPECT_THROW(ReadCapture(d), Error);
}

TEST(Capture, ReadsRigFile) {
  ScratchDir dir;
  WriteFixture(dir.path());
  WriteText(dir / "rig.yaml",
            "lights:\n"
            "  - {direction: [0, 0, 2], intensity: [1, 2, 3]}\n"
            "  - {azimuth_deg: 90, elevation_deg: 45, intensity: 0.5}\n"
            "  - {azimuth_deg: 0, elevation_deg: 45}\n"
            "  - {azimuth_deg: 180, elevation_deg: 60}\n"
            "images: [img0.png, img1.png, img2.png, img3.png]\n"
            "mask: mask.png\n");
  fs::remove(dir / "light_directions.txt");
  const Capture cap = ReadCapture(dir.path().string());
  ASSERT_EQ(cap.images.size(), 4u);
  EXPECT_NEAR(cap.light_directions[0][2], 1.0, 1e-12);
  // Azimuth 90: toward +y (up in the image).
  EXPECT_NEAR(cap.light_directions[1][0], 0.0, 1e-12);
  EXPECT_NEAR(cap.light_directions[1][1], std::sqrt(0.5), 1e-12);
  EXPECT_NEAR(cap.light_directions[1][2], std::sqrt(0.5), 1e-12);
  EXPECT_EQ(cap.light_intensities[1], cv::Vec3d(0.5, 0.5, 0.5));
  EXPECT_EQ(cap.light_intensities[0], cv::Vec3d(1, 2, 3));
  EXPECT_EQ(cv::countNonZero(cap.mask), 24);
  // Reading the .yaml itself works too.
  EXPECT_EQ(ReadCapture((dir / "rig.yaml").string()).images.size(), 4u);
  // Telecentric and without a material unless the rig says otherwise.
  EXPECT_TRUE(cap.view_directions.empty());
  EXPECT_EQ(cap.material, nullptr);
}

TEST(Capture, RigMaterialAndPinholeCamera) {
  ScratchDir dir;
  WriteFixture(dir.path());
  fs::remove(dir / "light_directions.txt");  // the folder is then read through rig.yaml
  const std::string lights =
      "lights:\n"
      "  - {direction: [0, 0, 1]}\n"
      "  - {azimuth_deg: 90, elevation_deg: 45}\n"
      "  - {azimuth_deg: 0, elevation_deg: 45}\n"
      "  - {azimuth_deg: 180, elevation_deg: 60}\n"
      "images: [img0.png, img1.png, img2.png, img3.png]\n";
  WriteText(dir / "rig.yaml", lights +
                                  "material: {type: principled, metallic: 1, roughness: 0.35}\n"
                                  "camera: {type: pinhole, fx_px: 10, cx_px: 3.5, cy_px: 2.5}\n");
  const Capture cap = ReadCapture(dir.path().string());
  ASSERT_NE(cap.material, nullptr);
  EXPECT_FLOAT_EQ(cap.material->roughness, 0.35f);
  ASSERT_EQ(cap.view_directions.size(), cv::Size(8, 6));
  // Toward the camera centre: the image's right edge looks back left (-x),
  // its bottom edge up (+y, image rows run down).
  const cv::Vec3f right = cap.view_directions.at<cv::Vec3f>(2, 7);
  const cv::Vec3f bottom = cap.view_directions.at<cv::Vec3f>(5, 3);
  EXPECT_NEAR(right[0] / right[2], -3.5 / 10.0, 1e-6);
  EXPECT_NEAR(bottom[1] / bottom[2], 2.5 / 10.0, 1e-6);
  EXPECT_NEAR(cv::norm(right), 1.0, 1e-6);
  // A bad material key and a pinhole without a focal length are errors at their line.
  WriteText(dir / "rig.yaml", lights + "material: {type: principled, rougness: 0.3}\n");
  Error e = ErrorOf([&] { ReadCapture(dir.path().string()); });
  EXPECT_NE(e.where().find("rig.yaml:7"), std::string::npos) << e.Format();
  WriteText(dir / "rig.yaml", lights + "camera: {type: pinhole}\n");
  e = ErrorOf([&] { ReadCapture(dir.path().string()); });
  EXPECT_NE(e.Format().find("fx_px"), std::string::npos) << e.Format();
}

TEST(Capture, RigErrorsHaveFileAndLine) {
  ScratchDir dir;
  WriteFixture(dir.path());
  const std::string rig = (dir / "rig.yaml").string();
  const std::string lights =
      "lights:\n"
      "  - {direction: [0, 0, 1]}\n"
      "  - {direction: [0.5, 0, 0.87]}\n"
      "  - {direction: [0, 0.5, 0.87]}\n";
  WriteText(rig, lights + "images: [img0.png, img1.png, img2.png]\ncolour: red\n");
  Error e = ErrorOf([&] { ReadRigCapture(rig); });
  EXPECT_NE(e.Format().find("colour"), std::string::npos) << e.Format();
  EXPECT_NE(e.where().find("rig.yaml:6"), std::string::npos) << e.Format();
  WriteText(rig, lights + "images: [img0.png, img1.png]\n");
  e = ErrorOf([&] { ReadRigCapture(rig); });
  EXPECT_NE(e.where().find("rig.yaml:5"), std::string::npos) << e.Format();
  WriteText(rig, lights + "images: [img0.png, img1.png, nope.png]\n");
  e = ErrorOf([&] { ReadRigCapture(rig); });
  EXPECT_NE(e.Format().find("nope.png"), std::string::npos) << e.Format();
  WriteText(rig,
            "lights:\n  - {azimuth_deg: 10}\n  - {direction: [0, 1]}\n  - {direction: [0, 0, 1]}\n"
            "images: [img0.png, img1.png, img2.png]\n");
  e = ErrorOf([&] { ReadRigCapture(rig); });
  EXPECT_NE(e.Format().find("elevation_deg"), std::string::npos) << e.Format();
  EXPECT_NE(e.where().find("rig.yaml:2"), std::string::npos) << e.Format();
  WriteText(rig,
            "lights:\n  - {direction: [0, 0, 1], intensity: [1, 2]}\n  - {direction: [0, 1, 1]}\n"
            "  - {direction: [1, 0, 1]}\nimages: [img0.png, img1.png, img2.png]\n");
  e = ErrorOf([&] { ReadRigCapture(rig); });
  EXPECT_NE(e.Format().find("intensity"), std::string::npos) << e.Format();
}

}  // namespace
}  // namespace flawforge::ps
