// The judge's classifier workflow (paper §5), without libtorch in the
// interface: train an OK/NG classifier, evaluate it on a test set (metrics.json
// + report.html), and the TSTR / TRTS protocols (train on synthetic, test on
// real, or the reverse).
//
// A model folder holds:
//   model.json      architecture, input size, channels, normalisation, class
//                   names, threshold chosen on validation, training history
//   weights.pt      the C++ module (torch::save archive)
//   model.pt        TorchScript (torch.jit.load in Python; methods forward, features)
//   val_scores.json validation scores, so a later --threshold-rule re-selects on them
//   checkpoint.pt / checkpoint.json   the last finished epoch, for --resume
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "flawforge/learn/data.h"
#include "flawforge/learn/model_spec.h"
#include "flawforge/metrics/classification.h"

namespace flawforge::learn {

struct TrainOptions {
  // Dataset folder or manifest (see OpenDataset).
  std::string dataset;
  // Model folder to write.
  std::string output_dir;
  // "mobilenet_v2" or "resnet18".
  std::string arch = "mobilenet_v2";
  // MobileNetV2 width multiplier.
  double width = 1.0;
  // Square input side the images (or tiles) are resized to, pixels.
  int input_size = 224;
  // Tiling at the images' own resolution (--tiles SIZE[:STRIDE]): the model
  // learns from tiles labelled by the defect masks (see LabelledTiles) and an
  // image's validation score is the maximum over its tiles; stored in
  // model.json so that evaluate tiles the same way. Off by default.
  TileOptions tiles;
  // Input channels; 0 = from the first training image (1 for grey, else 3).
  int channels = 0;
  // Passes over the training set (an upper bound with early stopping).
  int epochs = 30;
  // Images per optimiser step.
  int batch_size = 32;
  // Peak learning rate (after warm-up); 0 = the optimiser's default (adamw 1e-3, sgd 0.05).
  double lr = 0.0;
  // "adamw" or "sgd" (momentum 0.9, Nesterov).
  std::string optimizer = "adamw";
  // Decoupled weight decay (adamw) or L2 (sgd).
  double weight_decay = 1e-4;
  // Linear warm-up length in epochs before the cosine decay.
  double warmup_epochs = 1.0;
  // Seed of weights, sampling, augmentation and the held-out validation set.
  uint64_t seed = 0;
  // Threads for libtorch and decoding; 0 = all cores. Results are
  // reproducible for a given thread count only (libtorch's intra-op parallelism).
  int threads = 0;
  // Continue from the model folder's checkpoint.
  bool resume = false;
  // Class imbalance: "sampler" (draw OK and NG equally often), "loss" (class-weighted loss),
  // "none".
  std::string balance = "sampler";
  // "flip_rot" (flips and quarter turns), "flip", or "none".
  std::string augment = "flip_rot";
  // With tiles: each training draw moves its tile by up to this fraction of
  // the tile's side, to a place where it keeps its label (LabelledTiles'
  // max_shift); 0 = tiles stay on their grid.
  double shift = 0.0;
  // Brightness and contrast jitter per training draw (Augment: gain log-uniform in
  // [1 / (1 + jitter), 1 + jitter], offset in +-jitter / 2); 0 = none.
  double jitter = 0.0;
  // Input normalisation: "dataset" (fixed mean and std, ImageNet's) or
  // "image" (each image standardised by its own mean and std, InputSpec::per_image:
  // photos at other exposures look alike to the model). Normal maps are
  // always normalised as vectors.
  std::string normalize = "dataset";
  // Whether images are normal maps: "auto" (from the manifest: generator optical), "yes", "no".
  std::string normal_map = "auto";
  // Fraction of each class held out for validation when the dataset has no val split.
  double val_fraction = 0.2;
  // Which epoch's weights are kept: "val_loss" (the lowest validation loss,
  // with early stopping by `patience`) or "last" (the final epoch's: the
  // learning rate has decayed to zero by then; for a validation set that says
  // little about the test, as a synthetic one in TSTR; patience is then unused).
  std::string select = "val_loss";
  // Stop after this many epochs without a lower validation loss (0 = never).
  int patience = 5;
  // "Precise BN": after each epoch, before validation, the batch-norm running
  // statistics are recomputed as the plain average over this many training
  // batches with the epoch's final weights, in place of the running averages
  // collected while the weights changed (see docs/judge.md, "The first
  // epoch"); 0 = keep the running averages.
  int precise_bn_batches = 8;
  // Operating threshold chosen on the validation set.
  metrics::ThresholdRule threshold_rule;
  // Memory for decoded training images, MiB.
  int64_t cache_mb = 2048;
  // Stop this run after this many epochs (0 = no limit), leaving a checkpoint
  // to --resume from: for time-boxed jobs. The model files are written only
  // once training has finished.
  int max_epochs_this_run = 0;
  // Training draws per epoch; 0 = the size of the training set. Bounds the
  // cost of an epoch where tiling multiplies the items (--tiles).
  int64_t epoch_items = 0;
  // Backbone folder written by `flawforge pretrain` whose feature layers
  // initialise the classifier (empty: random initialisation).
  std::string backbone;
  // Throws flawforge::Error naming the bad field.
  void Check() const;
};

// Named presets: "cpu" (the CPU judge: resnet_small, 96-px tiles moved by up
// to a quarter of their side, each image normalised by its own statistics,
// 15 x 3200 draws, lr 2e-3, the last epoch kept); "fast": input 128 px,
// width 0.5, 15 epochs; "paper": 200 px, width 1 (MobileNetV2 as the paper).
// Returns `base` with the preset's values; throws flawforge::Error on an unknown name.
TrainOptions ApplyPreset(const std::string& preset, TrainOptions base);

// One epoch of the training history.
struct EpochRecord {
  int epoch = 0;
  double lr = 0.0, train_loss = 0.0, val_loss = 0.0, val_auroc = 0.0;
  double seconds = 0.0;
  // Optimiser steps taken in the epoch.
  int64_t steps = 0;
};

struct TrainResult {
  // False when max_epochs_this_run ended the run before training finished.
  bool finished = true;
  std::vector<EpochRecord> history;
  // The epoch whose weights were kept (TrainOptions::select), 1-based.
  int best_epoch = 0;
  double threshold = 0.5;
  // Validation AUROC, per image (the maximum over its tiles when tiling).
  double val_auroc = 0.0;
  // Training items (tiles when tiling) and validation images.
  int64_t train_items = 0, val_items = 0;
  // NG training images left out because, without a mask, their tiles cannot be labelled.
  int64_t unlabelled_ng_images = 0;
  // Warnings for the user (metrics::VisibilityWarning), also in model.json; the
  // caller prints them (the CLI: on stderr).
  std::vector<std::string> warnings;
};

// Trains a classifier on `o.dataset` and writes the model folder.
// Throws flawforge::Error on bad options or data.
TrainResult Train(const TrainOptions& o);

struct EvaluateOptions {
  // Model folder written by Train.
  std::string model_dir;
  // Test dataset (its test split when it has one, else every item).
  std::string dataset;
  // Output folder for metrics.json, report.html and scores.csv.
  std::string output_dir;
  // Threshold: empty = the model's (chosen on validation at training time);
  // "max_f1", "target_tpr:0.9", "target_fpr:0.05" re-select on the model's
  // validation scores (or on `calibrate`'s photos); "fixed:0.5".
  std::string threshold_rule;
  // Good photos (a folder, recursive, or a glob) held out from training and
  // testing, on which the threshold is set: the rule (default
  // target_fpr:0.05) applied to their scores. A threshold chosen on synthetic
  // validation data need not transfer to real photos; the good photos of the
  // part a user has plenty of. Empty = the model's or `threshold_rule`'s.
  std::string calibrate;
  // Normal maps: "auto" (as the model was trained), "yes", "no".
  std::string normal_map = "auto";
  // Tiling: empty = as the model was trained (model.json), "none" = whole
  // images, or "SIZE[:STRIDE]"; an image's score is the maximum over its tiles.
  std::string tiles;
  // Depth-bin edges for TPR per depth bin, µm; empty = the dataset's (manifests) or none.
  std::vector<double> depth_edges_um;
  int threads = 0;
  int batch_size = 64;
  // Gallery patches per outcome (TP / FP / FN / TN) in the report.
  int gallery_per_outcome = 4;
  // Report title and extra provenance lines.
  std::string title;
  std::vector<std::pair<std::string, std::string>> provenance;
  void Check() const;
};

struct EvaluateResult {
  // Per image: with tiles, each image's score is the maximum over its tiles.
  metrics::ClassificationReport report;
  std::vector<metrics::ScoredItem> items;
  // The model's warnings (model.json), repeated in metrics.json and the report.
  std::vector<std::string> warnings;
};

// Scores the test set, writes metrics.json, report.html and scores.csv.
EvaluateResult Evaluate(const EvaluateOptions& o);

// NG scores of `images` under the model in `model_dir`, one per image: with
// `tiles` ("" = the model's, "none", "SIZE[:STRIDE]") the maximum over the
// image's tiles (TileItems), else the image resized to the model's input.
std::vector<double> ScoreImages(const std::string& model_dir, const std::vector<Item>& images,
                                const std::string& tiles, int threads);

// The operating threshold stored with the model in `model_dir` (chosen on
// its validation set at training time). Throws flawforge::Error when the
// folder holds no trained model.
double ModelThreshold(const std::string& model_dir);

// Parses "max_f1", "target_tpr:0.9", "target_fpr:0.05" or "fixed:0.5"; throws flawforge::Error.
metrics::ThresholdRule ParseThresholdRule(const std::string& text);

struct TstrOptions {
  // Synthetic and real datasets.
  std::string synthetic, real;
  std::string output_dir;
  // "tstr": train on synthetic, test on real; "trts": train on real, test on synthetic.
  std::string protocol = "tstr";
  // Training settings (dataset and output_dir are filled in).
  TrainOptions train;
  // Good photos to set the test's threshold on (EvaluateOptions::calibrate;
  // its rule: calibrate_rule, default target_fpr:0.05); empty = the threshold
  // chosen on the training set's validation split.
  std::string calibrate;
  std::string calibrate_rule;
  void Check() const;
};

struct TstrResult {
  TrainResult train;
  EvaluateResult evaluate;
};

// Trains on one dataset (model in output_dir/model, threshold on its
// validation split) and evaluates on the other (output_dir/metrics.json, report.html).
TstrResult RunTstr(const TstrOptions& o);

// Penultimate features of a trained model for images (paths), e.g. for FID
// on a flawforge-trained classifier: one row of feature_dim floats per image.
std::vector<std::vector<float>> ExtractFeatures(const std::string& model_dir,
                                                const std::vector<std::string>& image_paths,
                                                int threads);

}  // namespace flawforge::learn
