#include "flawforge/learn/feature_extractor.h"

#include <torch/script.h>
#include <torch/torch.h>

#include <algorithm>
#include <opencv2/imgproc.hpp>

#include "flawforge/image/io.h"
#include "flawforge/util/error.h"

namespace flawforge::learn {
namespace {

// The image as float RGB [0, 1], S x S, HWC.
cv::Mat LoadRgb(const std::string& path, int size) {
  cv::Mat raw = image::Read(path);
  cv::Mat f;
  const double scale = raw.depth() == CV_8U    ? 1.0 / 255.0
                       : raw.depth() == CV_16U ? 1.0 / 65535.0
                                               : 1.0;
  raw.convertTo(f, CV_32F, scale);
  cv::Mat rgb;
  switch (f.channels()) {
    case 1:
      cv::cvtColor(f, rgb, cv::COLOR_GRAY2RGB);
      break;
    case 3:
      cv::cvtColor(f, rgb, cv::COLOR_BGR2RGB);
      break;
    case 4:
      cv::cvtColor(f, rgb, cv::COLOR_BGRA2RGB);
      break;
    default:
      throw Error("cannot take features of a " + std::to_string(f.channels()) + "-channel image",
                  path, "give grey, RGB or RGBA images");
  }
  cv::Mat out;
  cv::resize(rgb, out, cv::Size(size, size), 0, 0, cv::INTER_LINEAR);
  return out;
}

Eigen::MatrixXd ToEigen(const torch::Tensor& t) {
  const torch::Tensor d = t.to(torch::kFloat64).contiguous();
  Eigen::MatrixXd m(d.size(0), d.size(1));
  const double* p = d.data_ptr<double>();
  for (int64_t i = 0; i < d.size(0); ++i) {
    for (int64_t j = 0; j < d.size(1); ++j) m(i, j) = p[i * d.size(1) + j];
  }
  return m;
}

}  // namespace

void FeatureExtractorOptions::Check() const {
  if (model_path.empty()) {
    throw Error("no feature extractor given", {}, "pass --features model.pt (TorchScript)")
        .WithField("features");
  }
  FF_CHECK_OPTION(input_size >= 8 && input_size <= 4096, "input_size",
                  "give the network's input side, e.g. 299 for Inception-v3");
  FF_CHECK_OPTION(batch_size >= 1, "batch_size", "use at least 1 image per batch");
  FF_CHECK_OPTION(threads >= 0, "threads", "use 0 (all cores) or a positive count");
  if (normalize != "imagenet" && normalize != "unit" && normalize != "symmetric") {
    throw Error("unknown normalisation '" + normalize + "'", {},
                "use one of: imagenet, unit, symmetric")
        .WithField("normalize");
  }
}

ExtractedFeatures ExtractTorchScriptFeatures(const FeatureExtractorOptions& o,
                                             const std::vector<std::string>& image_paths) {
  o.Check();
  if (image_paths.empty()) throw Error("no images to take features of");
  if (o.threads > 0) torch::set_num_threads(o.threads);
  torch::jit::Module module;
  try {
    module = torch::jit::load(o.model_path);
  } catch (const c10::Error& e) {
    throw Error("cannot load the TorchScript feature extractor: " + e.msg(), o.model_path,
                "give a file written by torch.jit.save (see docs/judge.md)");
  }
  module.eval();
  torch::NoGradGuard no_grad;
  const int s = o.input_size;
  const float mean[3] = {0.485f, 0.456f, 0.406f}, stdev[3] = {0.229f, 0.224f, 0.225f};
  std::vector<torch::Tensor> features, logits;
  for (size_t b0 = 0; b0 < image_paths.size(); b0 += static_cast<size_t>(o.batch_size)) {
    const size_t b1 = std::min(image_paths.size(), b0 + static_cast<size_t>(o.batch_size));
    torch::Tensor batch = torch::empty({static_cast<int64_t>(b1 - b0), 3, s, s}, torch::kFloat32);
    float* dst = batch.data_ptr<float>();
    for (size_t i = b0; i < b1; ++i) {
      const cv::Mat rgb = LoadRgb(image_paths[i], s);
      float* img = dst + (i - b0) * 3 * static_cast<size_t>(s) * static_cast<size_t>(s);
      for (int y = 0; y < s; ++y) {
        const float* row = rgb.ptr<float>(y);
        for (int x = 0; x < s; ++x) {
          for (int c = 0; c < 3; ++c) {
            float v = row[3 * x + c];
            if (o.normalize == "imagenet") {
              v = (v - mean[c]) / stdev[c];
            } else if (o.normalize == "symmetric") {
              v = 2.0f * v - 1.0f;
            }
            img[(static_cast<size_t>(c) * s + y) * s + x] = v;
          }
        }
      }
    }
    torch::jit::IValue out;
    try {
      out = module.forward({batch});
    } catch (const std::exception& e) {
      throw Error(std::string("the feature extractor failed on a batch: ") + e.what(), o.model_path,
                  "check --input-size and that forward takes [N, 3, S, S]");
    }
    torch::Tensor f, l;
    if (out.isTensor()) {
      f = out.toTensor();
    } else if (out.isTuple() && out.toTupleRef().elements().size() == 2 &&
               out.toTupleRef().elements()[0].isTensor() &&
               out.toTupleRef().elements()[1].isTensor()) {
      f = out.toTupleRef().elements()[0].toTensor();
      l = out.toTupleRef().elements()[1].toTensor();
    } else {
      throw Error("the feature extractor returns neither a tensor nor (features, logits)",
                  o.model_path, "see docs/judge.md for the expected output");
    }
    if (f.dim() == 4 && f.size(2) == 1 && f.size(3) == 1) f = f.flatten(1);  // [N, D, 1, 1]
    if (f.dim() != 2 || f.size(0) != static_cast<int64_t>(b1 - b0)) {
      throw Error("the feature extractor's features are not [N, D]", o.model_path,
                  "return one feature vector per image");
    }
    features.push_back(f.to(torch::kFloat64));
    if (l.defined()) {
      if (l.dim() != 2 || l.size(0) != f.size(0)) {
        throw Error("the feature extractor's logits are not [N, C]", o.model_path,
                    "return (features, logits) with one row per image");
      }
      logits.push_back(torch::softmax(l.to(torch::kFloat64), 1));
    }
  }
  ExtractedFeatures r;
  r.features = ToEigen(torch::cat(features, 0));
  if (!logits.empty()) r.probabilities = ToEigen(torch::cat(logits, 0));
  return r;
}

}  // namespace flawforge::learn
