#include "flawforge/dataset/real_defects.h"

#include <gtest/gtest.h>

#include <fstream>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "flawforge/testing/test_util.h"
#include "flawforge/util/error.h"

namespace flawforge::dataset {
namespace {

using testing::ScratchDir;
namespace fs = std::filesystem;

// Writes a grey photo with a dark spot and its mask.
void WritePair(const fs::path& image, const fs::path& mask, cv::Size size = {40, 30},
               cv::Size mask_size = {}) {
  fs::create_directories(image.parent_path());
  fs::create_directories(mask.parent_path());
  cv::Mat img(size, CV_8UC1, cv::Scalar(120));
  cv::circle(img, {20, 15}, 4, cv::Scalar(30), -1);
  cv::imwrite(image.string(), img);
  cv::Mat m = cv::Mat::zeros(mask_size.area() > 0 ? mask_size : size, CV_8UC1);
  cv::circle(m, {20, 15}, 4, cv::Scalar(255), -1);
  cv::imwrite(mask.string(), m);
}

std::string ErrorOf(const std::string& path) {
  try {
    ReadRealDefects(path);
  } catch (const Error& e) {
    return e.Format();
  }
  return "no error";
}

TEST(RealDefectsTest, ReadsTypeFoldersWithBothMaskNamings) {
  ScratchDir dir;
  WritePair(dir / "Blowhole/a.jpg", dir / "Blowhole/a.png");
  WritePair(dir / "Blowhole/b.jpg", dir / "Blowhole/b.png");
  WritePair(dir / "Crack/c.png", dir / "Crack/c_mask.png");
  const RealDefectSet set = ReadRealDefects(dir.path().string());
  EXPECT_EQ(set.layout, "folders");
  ASSERT_EQ(set.types, (std::vector<std::string>{"Blowhole", "Crack"}));
  ASSERT_EQ(set.items.size(), 3u);
  EXPECT_EQ(set.OfType("Blowhole").size(), 2u);
  EXPECT_EQ(fs::path(set.items[2].mask_path).filename(), "c_mask.png");
  EXPECT_EQ(set.items[0].width, 40);
  EXPECT_EQ(set.items[0].height, 30);
  EXPECT_GT(set.items[0].defect_px, 40);
  const RealDefectPixels px = LoadRealDefect(set.items[0]);
  EXPECT_EQ(px.linear.type(), CV_32FC1);
  EXPECT_EQ(px.mask.at<uint8_t>(15, 20), 255);
  EXPECT_EQ(px.mask.at<uint8_t>(0, 0), 0);
}

TEST(RealDefectsTest, ReadsMvtecAndLists) {
  ScratchDir dir;
  WritePair(dir / "cat/test/scratch/000.png", dir / "cat/ground_truth/scratch/000_mask.png");
  WritePair(dir / "cat/test/good/001.png", dir / "cat/ground_truth/none/001_mask.png");
  const RealDefectSet mvtec = ReadRealDefects((dir / "cat").string());
  EXPECT_EQ(mvtec.layout, "mvtec");
  EXPECT_EQ(mvtec.types, std::vector<std::string>{"scratch"});  // test/good is not a defect

  WritePair(dir / "data/defects/Fray/x.jpg", dir / "data/defects/Fray/x.png");
  WritePair(dir / "data/defects/Fray/y.jpg", dir / "data/defects/Fray/y.png");
  std::ofstream(dir / "data/few.txt") << "defects/Fray/y.jpg\n\n# comment\n";
  const RealDefectSet list = ReadRealDefects((dir / "data/few.txt").string());
  EXPECT_EQ(list.layout, "list");
  ASSERT_EQ(list.items.size(), 1u);
  EXPECT_EQ(list.items[0].type, "Fray");
  EXPECT_EQ(fs::path(list.items[0].image_path).filename(), "y.jpg");
}

TEST(RealDefectsTest, EmptyMasksAreSetAside) {
  ScratchDir dir;
  WritePair(dir / "Uneven/a.jpg", dir / "Uneven/a.png");
  fs::create_directories(dir / "Uneven");
  cv::imwrite((dir / "Uneven/b.jpg").string(), cv::Mat(30, 40, CV_8UC1, cv::Scalar(100)));
  cv::imwrite((dir / "Uneven/b.png").string(), cv::Mat::zeros(30, 40, CV_8UC1));
  const RealDefectSet set = ReadRealDefects(dir.path().string());
  EXPECT_EQ(set.items.size(), 1u);
  ASSERT_EQ(set.empty_masks.size(), 1u);
  EXPECT_NE(set.empty_masks[0].find("b.jpg"), std::string::npos);
}

TEST(RealDefectsTest, BadFoldersAreErrorsWithFileAndFix) {
  ScratchDir dir;
  // A missing folder, an empty folder.
  EXPECT_NE(ErrorOf((dir / "nope").string()).find("does not exist"), std::string::npos);
  fs::create_directories(dir / "empty");
  EXPECT_NE(ErrorOf((dir / "empty").string()).find("no type folders"), std::string::npos);
  // A type folder with no masks at all.
  fs::create_directories(dir / "nomasks/Crack");
  cv::imwrite((dir / "nomasks/Crack/a.jpg").string(), cv::Mat(30, 40, CV_8UC1, cv::Scalar(90)));
  const std::string no_masks = ErrorOf((dir / "nomasks").string());
  EXPECT_NE(no_masks.find("no photo of this type folder has a mask"), std::string::npos)
      << no_masks;
  EXPECT_NE(no_masks.find("Crack"), std::string::npos);
  EXPECT_NE(no_masks.find("fix:"), std::string::npos);
  // One photo of several without a mask names that photo.
  WritePair(dir / "onemissing/Crack/a.jpg", dir / "onemissing/Crack/a.png");
  cv::imwrite((dir / "onemissing/Crack/b.jpg").string(), cv::Mat(30, 40, CV_8UC1));
  const std::string one = ErrorOf((dir / "onemissing").string());
  EXPECT_NE(one.find("b.jpg"), std::string::npos) << one;
  // A mask of another size.
  WritePair(dir / "size/Break/a.jpg", dir / "size/Break/a.png", {40, 30}, {20, 30});
  const std::string size = ErrorOf((dir / "size").string());
  EXPECT_NE(size.find("20x30"), std::string::npos) << size;
  EXPECT_NE(size.find("a.png"), std::string::npos) << size;
  // A list naming a file that is not there.
  std::ofstream(dir / "list.txt") << "Crack/missing.jpg\n";
  EXPECT_NE(ErrorOf((dir / "list.txt").string()).find("list.txt:1"), std::string::npos);
}

}  // namespace
}  // namespace flawforge::dataset
