// A tiny generator for pipeline tests: a grey image with round "dents" of
// known depth. Registered as "test_discs" by tests that include this header.
// `layers: true` adds two extra layers as route 2's: "height" (float EXR, the
// negated depth) and "capture_00" (an 8-bit sRGB PNG, the image brightened).
#pragma once

#include <chrono>
#include <opencv2/imgproc.hpp>
#include <thread>

#include "flawforge/image/io.h"
#include "flawforge/photo/route.h"

namespace flawforge::testing {

class DiscGenerator : public dataset::Generator {
 public:
  DiscGenerator(const recipe::Dict& d, const dataset::GeneratorContext& ctx,
                std::shared_ptr<const photo::InputSource> input)
      : seed_(ctx.seed), input_(std::move(input)) {
    discs_ = d.GetDist("discs", recipe::Distribution::Choice({0, 1, 2}));
    depth_um_ = d.GetDist("depth_um", recipe::Distribution::Uniform(2, 60));
    radius_px_ = d.GetDist("radius_px", recipe::Distribution::Uniform(5, 30));
    sleep_ms_ = static_cast<int>(d.GetInt("sleep_ms", 0));
    layers_ = d.GetBool("layers", false);
  }

  dataset::Sample Generate(int64_t index) const override {
    if (sleep_ms_ > 0) std::this_thread::sleep_for(std::chrono::milliseconds(sleep_ms_));
    const photo::BaseImage base = input_->Load(index);
    dataset::Sample s;
    s.index = index;
    s.image = base.linear.clone();
    s.source = base.source;
    s.encoding = base.encoding;
    s.bit_depth = base.bit_depth;
    s.pixel_size_um = input_->options().pixel_size_um;
    s.depth_um = cv::Mat::zeros(s.image.size(), CV_32FC1);
    Rng rng(seed_, static_cast<uint64_t>(index), Stream::kDefect);
    const int64_t n = discs_.SampleInt(rng);
    for (int k = 0; k < n; ++k) {
      const double depth = depth_um_.Sample(rng), r = radius_px_.Sample(rng);
      const cv::Point c(static_cast<int>(rng.UniformInt(s.image.cols)),
                        static_cast<int>(rng.UniformInt(s.image.rows)));
      cv::Mat mask = cv::Mat::zeros(s.image.size(), CV_8UC1);
      cv::circle(mask, c, static_cast<int>(r), cv::Scalar(255), cv::FILLED);
      if (cv::countNonZero(mask) == 0) continue;
      cv::Mat depth_k(s.image.size(), CV_32FC1, cv::Scalar(0));
      depth_k.setTo(depth, mask);
      s.depth_um = cv::max(s.depth_um, depth_k);
      s.image.setTo(cv::Scalar::all(0.1), mask);
      s.masks.push_back(mask);
      s.defects.push_back(
          dataset::MakeDefectRecord(k, "disc", mask, depth_k, s.pixel_size_um, {{"radius_px", r}}));
    }
    if (layers_) {
      dataset::Layer height;
      height.name = "height";
      height.image = -s.depth_um;
      height.unit = "um";
      dataset::Layer capture;
      capture.name = "capture_00";
      capture.image = cv::min(s.image * 1.5, 1.0);
      capture.float_exr = false;
      capture.encoding = image::ColorSpace::kSrgb;
      capture.bit_depth = 8;
      s.layers.push_back(std::move(height));
      s.layers.push_back(std::move(capture));
    }
    return s;
  }

 private:
  uint64_t seed_;
  std::shared_ptr<const photo::InputSource> input_;
  recipe::Distribution discs_, depth_um_, radius_px_;
  int sleep_ms_ = 0;
  bool layers_ = false;
};

inline std::unique_ptr<dataset::Generator> MakeDiscGenerator(
    const recipe::Dict& d, const dataset::GeneratorContext& ctx,
    std::shared_ptr<const photo::InputSource> input) {
  return std::make_unique<DiscGenerator>(d, ctx, std::move(input));
}

}  // namespace flawforge::testing
