// Self-supervised pretraining of the judge's backbone on good photos alone
// (`flawforge pretrain GOOD_DIR -o BACKBONE`), and loading such a backbone into
// a classifier (`flawforge train --backbone BACKBONE`).
//
// The pretext task is corruption prediction: each good image is cropped and
// jittered, and half of the time 1-3 random local corruptions are painted into
// it (dark or bright blotches, thin scratches, noise patches, patches cut from
// elsewhere in the same image and pasted). The network predicts, from the
// classifier's own last feature map, which cells of it hold changed pixels
// (a 1x1 convolution per location) and whether the image holds any (a linear
// head on the pooled features, shaped as the classifier's). See docs/judge.md
// for why this objective.
//
// A backbone folder holds:
//   backbone.json  architecture, width, input size, channels, normalisation,
//                  objective, training history
//   weights.pt     the feature layers' parameters and batch-norm buffers
//                  (torch::save archive, keys as the classifier's "block*")
//
// No libtorch in this interface.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "flawforge/learn/model_spec.h"

namespace flawforge::learn {

struct ClassifierNetImpl;
struct InputSpec;  // learn/data.h

struct PretrainOptions {
  // Folder (searched recursively) or quoted glob of good images.
  std::string images;
  // Backbone folder to write.
  std::string output_dir;
  // "mobilenet_v2", "resnet_small" or "resnet18".
  std::string arch = "mobilenet_v2";
  // Width multiplier (mobilenet_v2, resnet_small).
  double width = 1.0;
  // Input normalisation, as TrainOptions::normalize: "dataset" or "image"
  // (each view standardised by its whole image's mean and std).
  std::string normalize = "dataset";
  // Square input side, pixels: the classifier's --input-size.
  int input_size = 224;
  // Input channels; 0 = from the first image (1 for grey, else 3).
  int channels = 0;
  // Views per optimiser step.
  int batch_size = 32;
  // Passes over the images (one random view of each per pass).
  int epochs = 60;
  // Peak AdamW learning rate after a one-epoch linear warm-up, then cosine to 0.
  double lr = 1e-3;
  // AdamW decoupled weight decay.
  double weight_decay = 1e-4;
  // 0: a random crop (each side 50-100 % of the image's) resized to input_size,
  // as the whole-image judge squashes an image; > 0: a random SIZE x SIZE crop at
  // the image's own resolution, resized to input_size only if they differ (a
  // tiling judge's view; images smaller than SIZE are first enlarged to it).
  int tile_size = 0;
  // Share of views left clean (the rest get 1-3 corruptions).
  double clean_fraction = 0.5;
  // A pixel counts as corrupted when it changed by more than this (in [0, 1] units).
  double changed_threshold = 0.04;
  // Seed of weights, image order, crops, jitter and corruptions.
  uint64_t seed = 0;
  // Threads for libtorch and view making; 0 = all cores. Results repeat for
  // one thread count (libtorch's reductions), as for train.
  int threads = 0;
  // Memory for decoded images, MiB (beyond it, images are decoded again per view).
  int64_t cache_mb = 2048;
  // Throws flawforge::Error naming the bad field.
  void Check() const;
};

// "fast": input 128 px, width 0.5 (the judge's fast preset), 40 epochs;
// "cpu": the judge's cpu preset (resnet_small, 96-px tiles, each image
// normalised by its own statistics), 40 epochs.
// Throws flawforge::Error on an unknown name.
PretrainOptions ApplyPretrainPreset(const std::string& preset, PretrainOptions base);

// One epoch of pretraining: mean losses over its steps.
struct PretrainEpoch {
  int epoch = 0;
  double lr = 0.0;
  // Total = cell_loss + image_loss (binary cross-entropies).
  double loss = 0.0, cell_loss = 0.0, image_loss = 0.0;
  // Share of the image head's answers that were right (threshold 0.5).
  double image_accuracy = 0.0;
  double seconds = 0.0;
};

struct PretrainResult {
  std::vector<PretrainEpoch> history;
  int64_t images = 0;
  // Feature-map cells per side the cell head saw.
  int grid = 0;
  double seconds = 0.0;
  double views_per_second = 0.0;
};

// Pretrains a backbone on `o.images` and writes the backbone folder.
// Throws flawforge::Error on bad options or images.
PretrainResult Pretrain(const PretrainOptions& o);

// What a backbone folder says it is.
struct BackboneInfo {
  ModelSpec spec;
  int input_size = 0;
  bool normal_map = false;
  // Normalised per image (InputSpec::per_image).
  bool per_image = false;
};
// Reads BACKBONE/backbone.json; throws flawforge::Error on a missing or bad folder.
BackboneInfo ReadBackboneInfo(const std::string& backbone_dir);

// Copies the backbone's feature-layer parameters and batch-norm statistics
// into `net` (its classifier head is left as it is). Throws flawforge::Error,
// naming backbone.json and the flags that fit, when the backbone's arch,
// width, channels, input size or normalisation differ from `net`'s and
// `input`'s, or when weights.pt does not fit.
void InitFromBackbone(const std::string& backbone_dir, const InputSpec& input,
                      ClassifierNetImpl& net);

}  // namespace flawforge::learn
