// Route 3 (paper §4): a few-shot generative model of defects, trained from
// scratch on the user's own photos (`flawforge train-generator`), and its
// sampler (the `diffusion` generator, routes/generative).
//
// The model is a mask-conditioned inpainting diffusion model: a small fully
// convolutional UNet that sees a window of a photo in which the pixels under a
// mask are noised (the rest as photographed), the mask itself, the noise
// level and a learned embedding of the defect type, and predicts the clean
// window (x0-prediction, cosine schedule). It is trained in two stages:
//   1. the surface: crops of good photos with random masks (type 0), so that
//      it learns to continue the part's grain, texture and light;
//   2. the defects: crops around each real defect with its mask (types 1..K),
//      the loss weighted toward the mask, flips and brightness / contrast
//      jitter, a share of stage-1 crops kept so that the surface is not
//      forgotten.
// Beside it a small critic learns to tell a real defect of each type under
// its mask from good surface under the same mask; the generator draws several
// candidates and keeps the one the critic finds most defect-like.
//
// A model folder holds:
//   generator.json     format and version, architecture, types, training
//                      options and history, the hash of weights.pt
//   weights.pt         the UNet's exponential moving average of weights
//   critic.pt          the critic
//   masks.json, masks/ the training masks (cut to their bounding boxes, with
//                      the borders of their photos they touched), for the
//                      generator's `masks: training`
//   checkpoint.pt/.json  where training stands, for --resume
//
// No libtorch in this interface.
#pragma once

#include <cstdint>
#include <memory>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

namespace flawforge {
class Rng;
}

namespace flawforge::learn {

// The version of the model folder's layout this build writes and reads.
inline constexpr int kGeneratorFormatVersion = 1;

struct GeneratorTrainOptions {
  // Good photos: a folder (searched recursively) or a quoted glob.
  std::string good;
  // Real defect photos with masks, in a layout dataset/real_defects.h reads
  // (DIR/<type>/NAME.jpg + NAME.png, NAME_mask.png, MVTec AD, or a list).
  std::string defects;
  // Model folder to write.
  std::string output_dir;
  // Side of the square training crops, pixels (at the photos' own resolution;
  // a multiple of 2^(levels - 1)).
  int crop = 64;
  // Channels of the UNet's first level; each level multiplies them by `mults`.
  int base_channels = 32;
  std::vector<int> mults = {1, 2, 4};
  // Crops per optimiser step.
  int batch_size = 16;
  // Optimiser steps of stage 1 (good photos, random masks) and stage 2 (defects).
  int64_t surface_steps = 3000;
  int64_t defect_steps = 5000;
  // Optimiser steps of the critic (after stage 2).
  int64_t critic_steps = 1500;
  // Peak AdamW learning rate (linear warm-up over `warmup_steps`, then
  // constant through stage 1 and cosine to a tenth over stage 2).
  double lr = 5e-4;
  int64_t warmup_steps = 200;
  // Share of a stage-2 batch that are stage-1 crops (the surface, type 0).
  double surface_share = 0.25;
  // Loss weight of the pixels outside the mask (inside: 1).
  double outside_weight = 0.05;
  // Decay of the exponential moving average of the weights that is saved.
  double ema_decay = 0.999;
  // The defect masks grown by this many pixels: the rim where a defect meets
  // the surface is generated too, so no seam of the old surface remains.
  int grow_px = 2;
  // Mirror crops left-right and top-bottom at random.
  bool flip = true;
  // Brightness (added, in [0, 1] code units) and contrast (factor) jitter of a crop.
  double brightness_jitter = 0.04;
  double contrast_jitter = 0.1;
  // Input channels: 0 = from the first good photo (1 for grey, else 3).
  int channels = 0;
  // Seed of weights, crops, masks and noise.
  uint64_t seed = 0;
  // libtorch threads; 0 = all cores. A model repeats for one thread count.
  int threads = 0;
  // "cpu", or "cuda" when libtorch was built with CUDA.
  std::string device = "cpu";
  // Continue from the folder's checkpoint.
  bool resume = false;
  // Steps between checkpoints.
  int64_t checkpoint_every = 250;
  // Stop after this many optimiser steps in this run (0: no limit), with a
  // checkpoint to --resume from: for time-boxed jobs and the tests.
  int64_t max_steps_this_run = 0;
  // The preset the options came from, recorded in generator.json.
  std::string preset;
  // Throws flawforge::Error naming the bad field.
  void Check() const;
};

// "cpu": the options above (about an hour on 2 cores for 50 defects and a
// few hundred good photos); "quality": 96-px crops, 64 base channels, four
// levels, 12k + 24k steps (for a GPU or a night). Throws flawforge::Error
// on an unknown name.
GeneratorTrainOptions ApplyGeneratorPreset(const std::string& preset, GeneratorTrainOptions base);

// One logged stretch of training.
struct GeneratorLogEntry {
  // "surface", "defects" or "critic".
  std::string stage;
  int64_t step = 0;  // steps done over the whole run
  double lr = 0.0;
  // Mean loss over the stretch (weighted MSE of x0; the critic's BCE).
  double loss = 0.0;
  double steps_per_second = 0.0;
};

struct GeneratorTrainResult {
  std::vector<GeneratorLogEntry> history;
  std::vector<std::string> types;
  int64_t good_images = 0, defects = 0;
  // Whether every stage finished (false: stopped by max_steps_this_run).
  bool finished = false;
  double seconds = 0.0;
  // The critic's accuracy on its last stretch of training batches.
  double critic_accuracy = 0.0;
};

// Trains a model and writes its folder. Throws flawforge::Error on bad options
// and inputs (no good photos, defect photos without masks, masks of another
// size, a folder that holds a model already without --resume).
GeneratorTrainResult TrainGenerator(const GeneratorTrainOptions& o);

// One training mask of a model folder.
struct TrainingMask {
  std::string type;
  // The photo it came from (file name).
  std::string source;
  // CV_8UC1 0 / 255, cut to its bounding box.
  cv::Mat mask;
  // The size of the photo it came from.
  cv::Size image_size;
  // Which borders of its photo it touched.
  bool left = false, right = false, top = false, bottom = false;
};

// How the sampler runs.
struct SamplerOptions {
  // Denoising steps (DDIM, from pure noise under the mask).
  int steps = 25;
  // DDIM's eta: 0 = deterministic given the start noise, 1 = DDPM-like.
  double eta = 0.0;
};

// A trained model loaded for sampling. Thread-safe: Inpaint and Score may be
// called from many threads at once; each call runs on its own thread only
// (libtorch's intra-op threads are set to 1), so that a sample is the same
// on any number of threads.
class DiffusionModel {
 public:
  // Loads MODEL_DIR. Throws flawforge::Error naming the file and the fix for a
  // missing or unfinished folder, a folder of another format version, or
  // weights that do not fit generator.json.
  static std::shared_ptr<const DiffusionModel> Load(const std::string& model_dir);
  ~DiffusionModel();
  DiffusionModel(const DiffusionModel&) = delete;
  DiffusionModel& operator=(const DiffusionModel&) = delete;

  const std::string& dir() const;
  // The learned defect types (type index 1..K in Inpaint is types()[0..K-1]).
  const std::vector<std::string>& types() const;
  // 1 (grey) or 3.
  int channels() const;
  // The training crop side: windows smaller than it are grown to it.
  int crop() const;
  // Pixels the masks were grown by in training (the sampler's masks are too).
  int grow_px() const;
  // Window sides are padded to a multiple of this (2^(levels - 1)).
  int size_multiple() const;
  // The first 16 hex digits of weights.pt's SHA-256, for the records.
  const std::string& hash() const;
  // The training masks of masks.json (empty for a model without them).
  const std::vector<TrainingMask>& training_masks() const;
  // Index of `type` in types(), or -1.
  int TypeIndex(const std::string& type) const;

  // Inpaints `window` (CV_32FC1 / CV_32FC3 as channels(), sRGB-coded values in
  // [0, 1]) under `mask` (CV_8UC1, 255 = generate) as defect type
  // types()[type]; `rng` keys the noise. Returns the window with the masked
  // pixels generated and every other pixel `window`'s, bit for bit.
  cv::Mat Inpaint(const cv::Mat& window, const cv::Mat& mask, int type,
                  const SamplerOptions& options, const Rng& rng) const;
  // The critic's probability that `window` holds a real defect of
  // types()[type] under `mask`.
  double Score(const cv::Mat& window, const cv::Mat& mask, int type) const;

  struct Impl;

 private:
  explicit DiffusionModel(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace flawforge::learn
