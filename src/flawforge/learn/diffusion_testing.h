// Test data for route 3 (learn/diffusion.h): a synthetic part surface
// (stripes and grain) and "real" defects on it (dark discs, with masks), and
// the options of a model small enough to train in seconds.
#pragma once

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "flawforge/learn/diffusion.h"
#include "flawforge/util/rng.h"

namespace flawforge::learn::testing {

namespace fs = std::filesystem;

// The surface: horizontal stripes (period 8 px) around grey 150 with grain.
inline cv::Mat TinySurface(int w, int h, uint64_t key) {
  Rng rng(11, key, Stream::kUser);
  cv::Mat img(h, w, CV_8UC1);
  for (int y = 0; y < h; ++y) {
    for (int x = 0; x < w; ++x) {
      const double v = 150 + 25 * std::sin(2 * M_PI * y / 8.0) + rng.Normal(0, 3);
      img.at<uint8_t>(y, x) = cv::saturate_cast<uint8_t>(v);
    }
  }
  return img;
}

// The defect's level inside its disc, 8-bit.
inline constexpr int kDiscLevel = 30;

// DIR/good/*.png (8 photos, 48 x 40) and DIR/defects/Disc/*.png + *_mask.png
// (6 photos with a dark disc of radius 5-7 px).
inline void WriteTinyData(const fs::path& dir) {
  fs::create_directories(dir / "good");
  fs::create_directories(dir / "defects" / "Disc");
  char name[64];
  for (int i = 0; i < 8; ++i) {
    std::snprintf(name, sizeof(name), "good_%02d.png", i);
    ASSERT_TRUE(cv::imwrite((dir / "good" / name).string(), TinySurface(48, 40, 100 + i)));
  }
  for (int i = 0; i < 6; ++i) {
    cv::Mat img = TinySurface(48, 40, 200 + i);
    cv::Mat mask = cv::Mat::zeros(img.size(), CV_8UC1);
    const cv::Point c(14 + 4 * i, 12 + 3 * (i % 3));
    const int r = 5 + i % 3;
    cv::circle(img, c, r, cv::Scalar(kDiscLevel), cv::FILLED);
    cv::circle(mask, c, r, cv::Scalar(255), cv::FILLED);
    std::snprintf(name, sizeof(name), "d_%02d.png", i);
    ASSERT_TRUE(cv::imwrite((dir / "defects" / "Disc" / name).string(), img));
    std::snprintf(name, sizeof(name), "d_%02d_mask.png", i);
    ASSERT_TRUE(cv::imwrite((dir / "defects" / "Disc" / name).string(), mask));
  }
}

// A model of 8 channels, two levels, 32-px crops: a few seconds on one thread.
inline GeneratorTrainOptions TinyOptions(const fs::path& data, const fs::path& out) {
  GeneratorTrainOptions o;
  o.good = (data / "good").string();
  o.defects = (data / "defects").string();
  o.output_dir = out.string();
  o.crop = 32;
  o.base_channels = 8;
  o.mults = {1, 2};
  o.batch_size = 8;
  o.surface_steps = 60;
  o.defect_steps = 240;
  o.critic_steps = 60;
  o.lr = 2e-3;
  o.warmup_steps = 20;
  o.ema_decay = 0.95;
  o.grow_px = 1;
  o.threads = 1;
  o.seed = 7;
  o.checkpoint_every = 1000;
  return o;
}

}  // namespace flawforge::learn::testing
