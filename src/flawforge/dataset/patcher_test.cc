#include "flawforge/dataset/patcher.h"

#include <gtest/gtest.h>

#include <cmath>

namespace flawforge::dataset {
namespace {

Sample MakeSample(int w, int h) {
  Sample s;
  s.image = cv::Mat::zeros(h, w, CV_32FC1);
  s.depth_um = cv::Mat::zeros(h, w, CV_32FC1);
  s.pixel_size_um = 10;
  return s;
}

void AddDefect(Sample* s, cv::Rect r, float depth, const std::string& type) {
  cv::Mat mask = cv::Mat::zeros(s->image.size(), CV_8UC1);
  mask(r).setTo(255);
  cv::Mat d = cv::Mat::zeros(s->image.size(), CV_32FC1);
  d(r).setTo(depth);
  s->depth_um = cv::max(s->depth_um, d);
  s->masks.push_back(mask);
  s->defects.push_back(MakeDefectRecord(static_cast<int>(s->defects.size()), type, mask, d, 10));
}

TEST(Patcher, Origins) {
  EXPECT_EQ(PatchOrigins(512, 200, 200, false), (std::vector<int>{0, 200}));
  EXPECT_EQ(PatchOrigins(512, 200, 200, true), (std::vector<int>{0, 200, 312}));
  EXPECT_EQ(PatchOrigins(400, 200, 200, true), (std::vector<int>{0, 200}));
  EXPECT_TRUE(PatchOrigins(100, 200, 200, true).empty());
}

TEST(Patcher, DepthBins) {
  const std::vector<double> edges = {10, 25, 50};
  EXPECT_EQ(DepthBin(5, edges), 0);
  EXPECT_EQ(DepthBin(10, edges), 1);
  EXPECT_EQ(DepthBin(30, edges), 2);
  EXPECT_EQ(DepthBin(80, edges), 3);
}

TEST(Patcher, LabelsOkNgAndSkipsInBetween) {
  Sample s = MakeSample(400, 400);
  AddDefect(&s, cv::Rect(10, 10, 10, 10), 40.f, "pit");      // patch 0: 100 px at 40 µm -> NG
  AddDefect(&s, cv::Rect(210, 10, 2, 2), 40.f, "pit");       // patch 1: 4 px -> skipped
  AddDefect(&s, cv::Rect(10, 210, 10, 10), 2.f, "scratch");  // patch 2: shallow -> skipped
  PatchOptions o;
  o.size = 200;
  o.ng_min_pixels = 20;
  o.ng_min_depth_um = 5;
  o.depth_bins_um = {10, 25, 50};
  const auto patches = CutPatches(s, o, 1);
  ASSERT_EQ(patches.size(), 2u);
  EXPECT_EQ(patches[0].index, 0);
  EXPECT_EQ(patches[0].label, "NG");
  EXPECT_EQ(patches[0].ng_px, 100);
  EXPECT_FLOAT_EQ(patches[0].max_depth_um, 40.f);
  EXPECT_EQ(patches[0].depth_bin, 2);
  EXPECT_EQ(patches[0].types, (std::vector<std::string>{"pit"}));
  EXPECT_EQ(patches[1].index, 3);
  EXPECT_EQ(patches[1].label, "OK");
  EXPECT_EQ(patches[1].Category(), "good");
}

TEST(Patcher, MixedTypesAreCombined) {
  Sample s = MakeSample(200, 200);
  AddDefect(&s, cv::Rect(10, 10, 10, 10), 40.f, "pit");
  AddDefect(&s, cv::Rect(50, 50, 10, 10), 40.f, "scratch");
  PatchOptions o;
  const auto patches = CutPatches(s, o, 1);
  ASSERT_EQ(patches.size(), 1u);
  EXPECT_EQ(patches[0].Category(), "combined");
}

TEST(Patcher, KeepOkSubsamplesDeterministically) {
  Sample s = MakeSample(2000, 2000);
  s.index = 3;
  PatchOptions o;
  o.size = 100;
  o.stride = 100;
  o.keep_ok = 0.25;
  const auto a = CutPatches(s, o, 7), b = CutPatches(s, o, 7);
  ASSERT_EQ(a.size(), b.size());
  EXPECT_NEAR(static_cast<double>(a.size()), 100.0, 30.0);  // of 400
  for (size_t i = 0; i < a.size(); ++i) EXPECT_EQ(a[i].index, b[i].index);
}

TEST(Patcher, NoDepthUsesMaskOnly) {
  Sample s = MakeSample(200, 200);
  cv::Mat mask = cv::Mat::zeros(200, 200, CV_8UC1);
  mask(cv::Rect(0, 0, 5, 5)).setTo(255);
  s.depth_um = cv::Mat();
  s.masks.push_back(mask);
  s.defects.push_back(MakeDefectRecord(0, "draem", mask, cv::Mat(), 10));
  PatchOptions o;
  const auto patches = CutPatches(s, o, 1);
  ASSERT_EQ(patches.size(), 1u);
  EXPECT_EQ(patches[0].label, "NG");
  EXPECT_EQ(patches[0].depth_bin, -1);
  EXPECT_TRUE(std::isnan(patches[0].max_depth_um));
}

TEST(Patcher, InstancesWithoutDepthAreNgInASampleWithDepth) {
  // A stain has no depth (NaN in its record) although the sample's depth layer exists.
  Sample s = MakeSample(200, 200);
  cv::Mat mask = cv::Mat::zeros(s.image.size(), CV_8UC1);
  mask(cv::Rect(10, 10, 10, 10)).setTo(255);
  s.masks.push_back(mask);
  s.defects.push_back(MakeDefectRecord(0, "stain", mask, cv::Mat(), 10));
  ASSERT_TRUE(std::isnan(s.defects[0].max_depth_um));
  PatchOptions o;
  o.size = 100;
  o.ng_min_pixels = 20;
  const auto patches = CutPatches(s, o, 1);
  ASSERT_EQ(patches.size(), 4u);
  EXPECT_EQ(patches[0].label, "NG");
  EXPECT_EQ(patches[0].ng_px, 100);
  EXPECT_EQ(patches[0].types, (std::vector<std::string>{"stain"}));
  EXPECT_EQ(patches[1].label, "OK");
}

}  // namespace
}  // namespace flawforge::dataset
