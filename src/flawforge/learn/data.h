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
  // A stable name: the path relative to the dataset root (plus "#pNNN" for a
  // patch, "#tNNN" for a tile).
  std::string name;
  // The image a tile was cut from (its item's name), so that tile scores
  // aggregate per image; empty for an item scored on its own.
  std::string group;
  // Whether `crop` may reach past the image (a tile of an image smaller than
  // the tile): the outside is filled by mirroring the image at its border.
  bool pad = false;
  // Defect types of an NG item, sorted: the folder of ImageFolder's
  // NG/<type>/ and MVTec's test/<type>/, a manifest sample's defect types;
  // empty when unknown.
  std::vector<std::string> types;
  // Files whose union (non-zero pixels) is the defect mask of the whole image,
  // for labelling its tiles; empty when no mask is known.
  std::vector<std::string> mask_paths;
  // A training tile's other positions (offsets of its crop, pixels) at which
  // it keeps its label (LabelledTiles with a shift); empty: it stays put.
  std::vector<cv::Point> shifts;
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
//
// ImageFolder: NG images may sit in NG/ or in NG/<type>/ (the defect type, for
// metrics per type); a defect mask beside an image, NAME_mask.png, or NAME.png
// beside NAME.jpg (any other extension), is read as its mask, not as an image.
// MVTec AD: ground_truth/<type>/NAME_mask.png gives the masks.
// `whole_images`: a manifest gives one item per sample (its full image, with
// its defect masks and types) instead of one per patch, for tiling.
Dataset OpenDataset(const std::string& path, bool whole_images = false);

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

// How images are cut into tiles at their own resolution (`--tiles
// SIZE[:STRIDE]`): the judge sees small defects that shrinking a whole image to
// the model's input would erase, and an image's score is the maximum over its
// tiles.
struct TileOptions {
  // Tile side in pixels of the image; 0 = no tiling (whole images are resized).
  int size = 0;
  // Step between tile origins in pixels; 0 = size (tiles touch).
  int stride = 0;
  // Training labels from masks: a tile is NG when it holds at least this many
  // defect pixels, or every defect pixel of its image when the image has
  // fewer; OK when it holds none; left out in between.
  int64_t ng_min_pixels = 20;
  bool enabled() const { return size > 0; }
  // The step in use (stride, or size when stride is 0).
  int step() const { return stride > 0 ? stride : size; }
  // Throws flawforge::Error naming the bad field.
  void Check() const;
};
// Parses "SIZE", "SIZE:STRIDE" or "none"; throws flawforge::Error.
TileOptions ParseTiles(const std::string& text);
// "SIZE:STRIDE", or "none" when tiling is off.
std::string TilesText(const TileOptions& tiles);

// The tiles of a width x height image, row-major. Along each axis tiles start
// every step() pixels; the last one is moved back to end at the border, so
// every pixel is covered. An axis shorter than the tile gets one tile from 0
// that reaches past the border (padded by mirroring when loaded).
std::vector<cv::Rect> TileRects(int width, int height, const TileOptions& tiles);

// Every tile of every item (of its crop, when it has one), labelled as its
// image, named "<image name>#tNNN", grouped by the image's name: for scoring,
// where an image's score is the maximum over its tiles. Reads each image's size.
std::vector<Item> TileItems(const std::vector<Item>& images, const TileOptions& tiles);

// Training tiles with labels of their own: every tile of an OK image is OK;
// an NG image with masks gives NG tiles (TileOptions::ng_min_pixels) and OK
// tiles (no defect pixel); an NG image without masks gives no tile, because
// nothing says which of its tiles show the defect (its count is added to
// `unlabelled_ng`). Throws flawforge::Error on a mask whose size differs from
// its image's. With `max_shift` > 0 each tile also lists the offsets (a grid
// of step max(1, max_shift / 4) within +-max_shift, the tile inside its
// image) at which it keeps its label by the same rule (Item::shifts), so that
// training can move it: a defect is then seen at many places in the tile.
std::vector<Item> LabelledTiles(const std::vector<Item>& images, const TileOptions& tiles,
                                int64_t* unlabelled_ng, int max_shift = 0);

// Per-image scores from tile scores: the maximum over each image's tiles
// (tiles[i].group == images[k].name). FF_CHECKs that every image has a tile.
std::vector<double> MaxOverTiles(const std::vector<Item>& images, const std::vector<Item>& tiles,
                                 const std::vector<double>& tile_scores);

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
  // Per-image normalisation ("--normalize image"): each channel of the whole
  // image (not of the tile) is standardised, v -> (v - m) / (s + kImageStdFloor),
  // before cropping, so that photos taken at another exposure look alike to
  // the model. LoadInput stores it as 0.5 + kImageNormScale * that (mean and
  // std then are 0.5 and kImageNormScale), which keeps +-5 standard
  // deviations inside [0, 1] for the brightness jitter's clamp.
  bool per_image = false;
};
inline constexpr float kImageStdFloor = 0.05f;
inline constexpr float kImageNormScale = 0.1f;
// The InputSpec for `size`, `channels` and `normal_map`, with the normalisation that goes with it;
// `per_image` as InputSpec::per_image (not for normal maps).
InputSpec MakeInputSpec(int size, int channels, bool normal_map, bool per_image = false);

// Per-image normalisation of a float HWC image in [0, 1] units: channel k
// becomes 0.5 + kImageNormScale * (v - mean[k]) / (sd[k] + kImageStdFloor),
// with `mean` and `sd` those of the whole image it was cut from (same units).
cv::Mat NormalisePerImage(const cv::Mat& image, const cv::Scalar& mean, const cv::Scalar& sd);

// Decodes `item` (8/16-bit or float, 1/3/4 channels), crops (padding by
// mirroring where a tile's crop reaches past the image), resizes to
// spec.size and returns float HWC in [0, 1] with spec.channels channels, RGB
// order. Throws flawforge::Error on an unreadable image or mismatched channels.
cv::Mat LoadInput(const Item& item, const InputSpec& spec);

// A random flip / 90-degree rotation, tile shift and brightness / contrast change.
struct Augment {
  bool hflip = false, vflip = false;
  // Quarter turns counter-clockwise on screen (0..3).
  int rot90 = 0;
  // Which of the item's shifts (Item::shifts) to take, as a fraction in
  // [0, 1); negative: none.
  double shift = -1.0;
  // Pixel values v become clamp(gain * (v - 0.5) + 0.5 + offset, 0, 1)
  // (images only, not normal maps).
  double gain = 1.0, offset = 0.0;
  bool photometric() const { return gain != 1.0 || offset != 0.0; }
};
// Draws one augmentation: mode "none", "flip" (h and v flips) or "flip_rot" (flips and quarter
// turns); with `shift` a shift to pick; with `jitter` > 0 a gain log-uniform in
// [1 / (1 + jitter), 1 + jitter] and an offset uniform in +-jitter / 2. Draws the
// same random numbers as before for shift false and jitter 0.
Augment DrawAugment(Rng& rng, const std::string& mode, bool shift = false, double jitter = 0.0);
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
