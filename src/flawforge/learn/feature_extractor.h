// Image features for FID / KID / precision-recall (and class probabilities for
// the Inception Score) from a TorchScript module given by path, e.g.
// torchvision's Inception-v3 exported as docs/judge.md shows.
//
// What the module must do: forward(x) with x a float tensor [N, 3, S, S]
// (RGB, S = input_size, normalised as `normalize` says) returns either
//   - a tensor [N, D]: the features (the Inception Score is then unavailable), or
//   - a tuple (features [N, D], logits [N, C]): the features, and class
//     probabilities = softmax(logits) for the Inception Score.
// Images are read as stored (8-bit / 255, 16-bit / 65535, float as is, which
// for linear float images is not what ImageNet networks saw in training),
// grey replicated to 3 channels, alpha dropped, resized bilinearly to S x S.
//
// The header is free of libtorch; the implementation (learn/) links it.
#pragma once

#include <Eigen/Dense>
#include <string>
#include <vector>

namespace flawforge::learn {

struct FeatureExtractorOptions {
  // TorchScript file (torch.jit.save / torch.jit.trace output).
  std::string model_path;
  // Square side the images are resized to (299 for Inception-v3).
  int input_size = 299;
  // "imagenet" (x - mean) / std with ImageNet's mean and std, "unit" ([0, 1]
  // as is) or "symmetric" (2 x - 1, i.e. [-1, 1]).
  std::string normalize = "imagenet";
  // Images per forward call.
  int batch_size = 32;
  // libtorch threads; 0 = all cores.
  int threads = 0;
  // Throws flawforge::Error naming the bad field.
  void Check() const;
};

struct ExtractedFeatures {
  // N x D, one row per image, in the order of the paths.
  Eigen::MatrixXd features;
  // N x C softmax probabilities when the module returns logits; else empty.
  Eigen::MatrixXd probabilities;
};

// Runs the module over `image_paths`. Throws flawforge::Error on an unreadable
// model or image, or a module whose output is not as described above.
ExtractedFeatures ExtractTorchScriptFeatures(const FeatureExtractorOptions& options,
                                             const std::vector<std::string>& image_paths);

}  // namespace flawforge::learn
