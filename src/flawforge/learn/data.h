// The judge's data: OK/NG image datasets in the layouts flawforge writes and
// users bring (ImageFolder, MVTec AD, flawforge manifests), decoding to the
// model input, augmentation that respects normal maps, and a parallel
// batch loader. No libtorch here: batches are filled into plain float
// buffers (N x C x H x W).
#pragma once

#include <array>
#include <cstdint>
#include <limits>
#include <memory>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

namespace flawforge {
class Rng;
}

namespace flawforge::learn {

// One labelled image (or a crop of one).
struct Item {
  // Image file.
  std::string path;
  // Region of the image to use; empty means the whole image.
  cv::Rect crop;
  // 1 = NG (defect), 0 = OK.
  int label = 0;
  // Deepest defect in the item, µm, for NG items whose depth is known; NaN otherwise.
  double depth_um = std::numeric_limits<double>::quiet_NaN();
  // "train", "val", "test", or empty when the dataset is not split.
  std::string split;
  // A stable name: the path relative to the dataset root (plus "#pNNN" for a crop).
  std::string name;
};

// A dataset found on disk.
struct Dataset {
  std::string root;
  // "imagefolder" (root/OK, root/NG), "imagefolder_splits" (root/<split>/OK|NG),
  // "mvtec" (train/good, test/good, test/<defect>) or "manifest".
  std::string layout;
  std::vector<Item> items;
  // Whether the images are normal maps, RGB = (n + 1) / 2 (flawforge's optical generator).
  bool normal_map = false;
  // Depth-bin edges for TPR per depth bin, µm, from 0 to +inf (manifests only; empty otherwise).
  std::vector<double> depth_edges_um;
};

// Opens the dataset at `path`: a folder holding manifest.sqlite or
// manifest.jsonl (or the path of one), an ImageFolder (OK/ and NG/, or
// train|val|test/OK|NG, or a flawforge dataset's imagefolder/), or an MVTec AD
// folder (or a flawforge dataset's mvtec/). Throws flawforge::Error on a
// missing folder, a missing class folder, or a dataset without images.
Dataset OpenDataset(const std::string& path);

// Training and validation items.
struct TrainValSplit {
  std::vector<Item> train, val;
  // How the split was made, for the model's provenance.
  std::string how;
};
// The dataset's own train / val splits when both hold OK and NG; otherwise
// a validation set held out deterministically (stratified by class, keyed by
// item name and `seed`, `val_fraction` of each class) from the train split,
// or from every item when the train split lacks a class (MVTec layouts keep
// NG in test/ only). Throws flawforge::Error when OK or NG is missing.
TrainValSplit SplitTrainVal(const Dataset& dataset, uint64_t seed, double val_fraction);

// The items to test on: the "test" split when the dataset has one, else every item.
std::vector<Item> TestItems(const Dataset& dataset);

// Number of OK and NG items.
std::array<int64_t, 2> ClassCounts(const std::vector<Item>& items);

// How an image becomes model input.
struct InputSpec {
  // Square side the image is resized to, pixels.
  int size = 224;
  // 3 (RGB) or 1 (grey); a grey image is replicated to 3 channels, a colour
  // image given to a 1-channel model is an error.
  int channels = 3;
  // Normal maps: normalised to the normal vector itself (mean 0.5, std 0.5)
  // and augmented as vectors.
  bool normal_map = false;
  // Per-channel normalisation in RGB order (ImageNet's by default).
  std::array<float, 3> mean = {0.485f, 0.456f, 0.406f};
  std::array<float, 3> std = {0.229f, 0.224f, 0.225f};
};
// The InputSpec for `size`, `channels` and `normal_map`, with the normalisation that goes with it.
InputSpec MakeInputSpec(int size, int channels, bool normal_map);

// Decodes `item` (8/16-bit or float, 1/3/4 channels), crops, resizes to
// spec.size and returns float HWC in [0, 1] with spec.channels channels, RGB
// order. Throws flawforge::Error on an unreadable image or mismatched channels.
cv::Mat LoadInput(const Item& item, const InputSpec& spec);

// A random flip / 90-degree rotation.
struct Augment {
  bool hflip = false, vflip = false;
  // Quarter turns counter-clockwise on screen (0..3).
  int rot90 = 0;
};
// Draws one augmentation: mode "none", "flip" (h and v flips) or "flip_rot" (flips and quarter
// turns).
Augment DrawAugment(Rng& rng, const std::string& mode);
// Applies `aug` to a float HWC RGB image in [0, 1]. For normal maps the
// vectors (RGB = (x, y, z), x right, y up, encoded (n + 1) / 2) turn with the
// image: a horizontal flip negates x, a vertical flip negates y, a quarter
// turn counter-clockwise maps (x, y) to (-y, x).
cv::Mat ApplyAugment(const cv::Mat& image, const Augment& aug, bool normal_map);

// Writes `image` (float HWC in [0, 1]) normalised as CHW floats to `dst`.
void ToChw(const cv::Mat& image, const InputSpec& spec, float* dst);

// Loads batches in parallel, caching decoded inputs up to a memory budget
// (items are decoded once; augmentation is applied per draw).
class BatchLoader {
 public:
  BatchLoader(std::vector<Item> items, InputSpec spec, int threads, int64_t cache_bytes);
  ~BatchLoader();
  const std::vector<Item>& items() const { return items_; }
  const InputSpec& spec() const { return spec_; }
  // Floats per item: channels * size * size.
  int64_t item_floats() const;
  // Fills `dst` (indices.size() x item_floats()) with items `indices`, each
  // augmented by `augments` (empty: none). Throws flawforge::Error on a bad image.
  void Fill(const std::vector<int64_t>& indices, const std::vector<Augment>& augments, float* dst);

 private:
  struct State;
  std::vector<Item> items_;
  InputSpec spec_;
  std::unique_ptr<State> state_;
};

// 8-bit BGR (or grey) rendering of an item for the report's gallery, at most `max_side` pixels.
cv::Mat GalleryImage(const Item& item, int max_side);

}  // namespace flawforge::learn
