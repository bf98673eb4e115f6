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

namespace flawforge::surface {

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
  // Optional region-of-interest mask (white = defects may go here), same size as the images.
  std::string roi_mask;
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
  std::string source;
  image::ColorSpace encoding = image::ColorSpace::kSrgb;
  int bit_depth = 8;
};

class InputSource {
 public:
  // Resolves the file list (sorted, so the order is the same on every machine);
  // throws flawforge::Error if a folder/glob matches no image.
  InputSource(InputOptions options, uint64_t seed);

  // The base image of sample `index` (files are used round-robin). Throws
  // flawforge::Error naming the file if it is corrupt or unreadable.
  BaseImage Load(int64_t index) const;
  // The ROI mask (CV_8UC1, 0/255) for an image of `size`, or an empty Mat.
  cv::Mat RoiMask(cv::Size size) const;

  const InputOptions& options() const { return options_; }
  const std::vector<std::string>& files() const { return files_; }
  bool builtin() const { return files_.empty(); }

 private:
  InputOptions options_;
  uint64_t seed_;
  std::vector<std::string> files_;
  cv::Mat roi_;
};

// Lists the images a folder, glob or single path names (sorted). Throws if none.
std::vector<std::string> ResolveImages(const std::string& spec);

}  // namespace flawforge::surface
