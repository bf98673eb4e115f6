// Base images for the image-processing routes: the user's photos of good parts
// (a folder or glob), or the built-in procedural metal surface.
#pragma once

#include <cstdint>
#include <memory>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "flawforge/image/io.h"
#include "flawforge/recipe/dict.h"
#include "flawforge/util/rng.h"

namespace flawforge::photo {

// The built-in procedural metal surface.
struct ProceduralOptions {
  // Surface finish: "brushed" (directional lay), "cast" (blotchy, porous) or
  // "ground" (cross-hatched grinding marks).
  std::string finish = "brushed";
  // Image size in pixels.
  int width = 512;
  int height = 512;
  // Mean linear reflectance of the metal (0..1).
  double base_level = 0.45;
  // Relative strength of the finish texture (0 = flat grey).
  double texture_strength = 1.0;
  // Lay direction of brushed / ground marks, degrees from the x axis.
  recipe::Distribution lay_angle_deg = 0.0;
  // Colour tint multiplied onto the grey (B, G, R); {1,1,1} for grey steel.
  std::vector<double> tint_bgr = {1.0, 1.0, 1.0};
  // Whether to make a 3-channel image (else 1 channel).
  bool color = false;
  void Check() const;
};

// Makes one procedural surface: linear float in [0, 1], 1 or 3 channels.
// A pure function of (options, rng). Implemented in procedural.cc.
cv::Mat MakeProceduralSurface(const ProceduralOptions& options, Rng& rng);

struct InputOptions {
  // A folder, a glob ("photos/*.png") or a single image; empty means the
  // built-in procedural surface.
  std::string images;
  // How 8/16-bit input pixels are encoded: "srgb" (most cameras' PNG/JPEG) or "linear".
  std::string color_space = "srgb";
  // Physical size of one pixel in µm (sets slopes for shading and mm² areas).
  double pixel_size_um = 40.0;
  // Optional region-of-interest mask (white = defects may go here), same size
  // as the images: one file for every image, or a folder or glob of masks
  // matched to the images by name (NAME, NAME_mask or NAME_roi for NAME.*).
  std::string roi_mask;
  // Where the part is in each photo: "none" (the whole image), "auto" (a part
  // brighter than its background, by Otsu threshold + morphology) or
  // "auto_dark" (a part darker than its background).
  std::string foreground = "none";
  // Output bit depth of the image: 0 = same as the input (8 for the built-in surface), 8 or 16.
  int bit_depth = 0;
  ProceduralOptions builtin;
  void Check() const;
};

// Parses the `input:` section; relative paths resolve against `base_dir`.
InputOptions ParseInputOptions(const recipe::Dict& dict, const std::string& base_dir);

// The base image of one sample.
struct BaseImage {
  cv::Mat linear;  // CV_32FC1 / CV_32FC3 in [0, 1]
  // Its region-of-interest mask (CV_8UC1, 0/255, image size), or empty for none.
  cv::Mat roi;
  // Where the part is (CV_8UC1, 0/255, image size), or empty when the part
  // fills the image (foreground: none, or auto found no background).
  cv::Mat foreground;
  std::string source;
  image::ColorSpace encoding = image::ColorSpace::kSrgb;
  int bit_depth = 8;
};

class InputSource {
 public:
  // Resolves the file list (sorted, so the order is the same on every machine);
  // throws flawforge::Error if a folder/glob matches no image.
  InputSource(InputOptions options, uint64_t seed);

  // The base image of sample `index` (files are used round-robin) with its ROI
  // and foreground. Throws flawforge::Error naming the file if it (or its ROI
  // mask) is corrupt, unreadable or of the wrong size.
  BaseImage Load(int64_t index) const;

  const InputOptions& options() const { return options_; }
  const std::vector<std::string>& files() const { return files_; }
  bool builtin() const { return files_.empty(); }

 private:
  // Adds the shared ROI (checking its size) and the foreground to `b`.
  void AddMasks(BaseImage& b) const;
  // Throws unless `b.roi` has the image's size.
  static void CheckRoiSize(const BaseImage& b, const std::string& roi_path);

  InputOptions options_;
  uint64_t seed_;
  std::vector<std::string> files_;
  // One ROI mask for every image, or (roi_files_) one per entry of files_.
  cv::Mat roi_;
  std::vector<std::string> roi_files_;
};

// Lists the images a folder, glob or single path names (sorted). Throws if none.
std::vector<std::string> ResolveImages(const std::string& spec);

// For each image, its mask among `masks` by file name: NAME_mask, NAME_roi or
// NAME (any image extension) for an image NAME.ext. Throws flawforge::Error
// naming the first image without one and the names that would match.
std::vector<std::string> MatchMasks(const std::vector<std::string>& images,
                                    const std::vector<std::string>& masks,
                                    const std::string& mask_spec);

// The part in a photo (linear CV_32FC1/3): Otsu threshold of the blurred grey
// image, opening and closing, the largest region of the part's class with its
// holes filled. `dark_part` says the part is the darker class. Returns an
// empty Mat when the image holds no clear background (the grey levels are not
// bimodal, or the part would cover almost all of it): the part fills the image.
cv::Mat FindForeground(const cv::Mat& linear, bool dark_part);

}  // namespace flawforge::photo
