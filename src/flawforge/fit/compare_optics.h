// `flawforge compare-optics`: the paper's Fig. 11 comparison of surface-optics
// models. One specimen (a scene: part, camera, lights) is rendered three ways
//   brdf     the --brdf material alone (its own maps, if any, left out)
//   texture  the texture set on a default material (principled, base colour
//            0.8, metallic 0, roughness 0.5: docs/materials.md)
//   both     the --brdf material with the texture set
// and each render is scored against the real photo(s) by SSIM and L1, with
// the photo handling of fit-material (fit/photo.h): an optional exposure gain
// per render and photo, an optional small 2-D alignment of each photo onto the
// "both" render, and a mask (all pixels or the part's). Writes
// DIR/compare.json, DIR/compare.html (self-contained: inline PNGs, no network)
// and the renders as DIR/{photo,brdf,texture,both}_NN.png (sRGB, 8-bit).
#pragma once

#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "flawforge/render/bsdf.h"
#include "flawforge/render/texture.h"

namespace flawforge::fit {

// What compare-optics is asked to do.
struct CompareOpticsRequest {
  // Scene recipe (its material is not used).
  std::string scene_path;
  // Photos: one per light (photo k under light k), or one lit by every light.
  std::vector<std::string> photo_paths;
  // Material file of the BRDF model (fit-material, fit-brdf or by hand).
  std::string brdf_path;
  // A material file whose textures are used, or a texture folder (texture-material's rules).
  std::string textures_path;
  // Output folder (new or empty).
  std::string output_dir;
  // Fit one exposure gain per render and photo (least squares over the mask).
  bool exposure = false;
  // Shift each photo onto the "both" render (phase correlation) first.
  bool align = false;
  // Largest alignment shift accepted, pixels.
  double max_shift_px = 8.0;
  // Pixels compared: "all" or "part".
  std::string mask = "all";
  // Samples per pixel (0: the scene's render.spp).
  int spp = 0;
  // Worker threads (< 0: the recipe's render.threads).
  int threads = -1;
  // Throws flawforge::Error naming the bad field.
  void Check() const;
};

// One of the three renders and its scores.
struct OpticsVariant {
  // "brdf", "texture" or "both".
  std::string name;
  render::Material material;
  render::TextureOptions textures;
  // Per photo: SSIM, mean |render - photo| and the gain applied (1 without exposure).
  std::vector<double> ssim, l1, gain;
  // Means over the photos.
  double mean_ssim = 0.0, mean_l1 = 0.0;
  // The renders as compared (gain applied, the photo's channels).
  std::vector<cv::Mat> images;
};

// The comparison.
struct CompareOpticsResult {
  // brdf, texture, both (in this order).
  std::vector<OpticsVariant> variants;
  // The photos as compared (aligned if asked).
  std::vector<cv::Mat> photos;
  // Alignment shift per photo, pixels (0 without align).
  std::vector<cv::Point2d> shifts;
  // Name of the variant with the highest mean SSIM.
  std::string best;
};

// Renders and scores the three variants and writes DIR/compare.json,
// DIR/compare.html and the images. Throws flawforge::Error for bad inputs
// (missing files, photo count or size mismatch, a non-empty output folder).
CompareOpticsResult RunCompareOptics(const CompareOpticsRequest& request);

// The HTML page for a result (title and provenance lines included).
std::string CompareOpticsHtml(const CompareOpticsRequest& request,
                              const CompareOpticsResult& result);

}  // namespace flawforge::fit
