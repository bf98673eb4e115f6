// Shared by the learn tests: a toy OK/NG ImageFolder and tiny training options.
#pragma once

#include <gtest/gtest.h>

#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "flawforge/learn/models.h"
#include "flawforge/learn/train.h"
#include "flawforge/util/file.h"
#include "flawforge/util/rng.h"

namespace flawforge::learn::toy {

// A toy OK/NG ImageFolder: OK = smooth shaded noise, NG = the same with a
// dark blob somewhere. `grey` writes 1-channel images.
inline void WriteToyImageFolder(const fs::path& root, int per_class, uint64_t seed,
                                bool grey = false) {
  const int size = 32;
  for (int label = 0; label < 2; ++label) {
    fs::create_directories(root / (label ? "NG" : "OK"));
    for (int i = 0; i < per_class; ++i) {
      Rng rng(seed, static_cast<uint64_t>(label * 1000 + i), Stream::kUser);
      cv::Mat img(size, size, CV_32FC3);
      const double gx = rng.Uniform(-2, 2), gy = rng.Uniform(-2, 2);
      const cv::Vec3f tint(static_cast<float>(rng.Uniform(0.8, 1.0)),
                           static_cast<float>(rng.Uniform(0.8, 1.0)),
                           static_cast<float>(rng.Uniform(0.8, 1.0)));
      for (int y = 0; y < size; ++y) {
        for (int x = 0; x < size; ++x) {
          const float v =
              static_cast<float>(150 + gx * (x - 16) + gy * (y - 16) + rng.Normal(0, 4));
          img.at<cv::Vec3f>(y, x) = v * tint;
        }
      }
      if (label == 1) {
        const cv::Point c(static_cast<int>(rng.Uniform(10, 22)),
                          static_cast<int>(rng.Uniform(10, 22)));
        cv::circle(img, c, static_cast<int>(rng.Uniform(7, 10)), cv::Scalar::all(40), cv::FILLED);
      }
      cv::Mat out;
      img.convertTo(out, CV_8U);
      if (grey) cv::cvtColor(out, out, cv::COLOR_BGR2GRAY);
      char name[32];
      std::snprintf(name, sizeof(name), "%03d.png", i);
      ASSERT_TRUE(cv::imwrite((root / (label ? "NG" : "OK") / name).string(), out));
    }
  }
}

inline TrainOptions TinyOptions(const fs::path& data, const fs::path& out) {
  TrainOptions o;
  o.dataset = data.string();
  o.output_dir = out.string();
  o.width = 0.25;
  o.input_size = 32;
  o.epochs = 3;
  o.batch_size = 16;
  // One thread: libtorch's OpenMP threads spin-wait, which on a loaded
  // shared machine costs more than they gain for models this small.
  o.threads = 1;
  o.seed = 11;
  o.patience = 0;
  return o;
}

inline ClassifierNet LoadNet(const fs::path& dir) {
  const nlohmann::json meta = nlohmann::json::parse(ReadFile(dir / "model.json"));
  ClassifierNet net(ModelSpecFromJson(meta.at("model"), "model.json"));
  LoadWeights(net, (dir / "weights.pt").string());
  net->eval();
  return net;
}

inline bool SameWeights(const fs::path& a, const fs::path& b) {
  ClassifierNet na = LoadNet(a), nb = LoadNet(b);
  auto pb = nb->named_parameters();
  for (const auto& p : na->named_parameters()) {
    if (!torch::equal(p.value(), pb[p.key()])) return false;
  }
  auto bb = nb->named_buffers();
  for (const auto& x : na->named_buffers()) {
    if (!torch::equal(x.value(), bb[x.key()])) return false;
  }
  return true;
}

}  // namespace flawforge::learn::toy
