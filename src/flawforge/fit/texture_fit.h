// Per-texel fitting of base-colour and roughness maps (optionally metallic)
// from several photos of one specimen, photo k taken under light k of the
// scene's rig, with the scene's material as the prior.
//
// Method. One geometry pass (render/aov.h) gives each pixel's position,
// shading frame and UV; for each light, the light's samples (one for a delta
// light, `area_light_samples` stratified ones for a rect or dome) with their
// shadow rays give the incident radiance once. The pixel's value under light
// k is then Σ_s f(wo, wi_s) · cosθ_s · L_s / pdf_s, times the sensor's
// exposure · gain · vignetting. For a fixed roughness (and metallic) every
// supported model is affine in the base colour per channel, f = A + B · c, so
// c has a closed form (ridge least squares toward the prior, clamped to
// [0, 1]); roughness (and metallic) are searched on a grid, then refined by
// golden-section search. Pixels are solved independently, in parallel; the
// result does not depend on the thread count. Photo pixels at or above 0.999
// (clipped) are left out of their pixel's fit.
//
// Pixels → texels. Each pixel lands on the texel under its UV (after the
// scene's uv_scale, wrapped; (0, 0) is the texture's bottom-left, as
// texture.h): texel (floor(u · W), floor((1 - v) · H)). Texels hit by several
// pixels take their mean; holes up to 2 texels wide between hit texels are
// filled from their neighbours; texels no pixel sees keep the prior value.
// For an orthographic camera looking straight at a plate, image space is
// texture space up to scale (one texel per pixel by default). The limit: a
// texel is only as good as the pixels that see it — curved or steeply
// inclined surfaces, and parts that fill a small share of the UV square,
// give maps that are mostly prior; triplanar mapping is not supported.
#pragma once

#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "flawforge/render/scene.h"

namespace flawforge::fit {

// How fit-textures works.
struct TextureFitOptions {
  // Also fit metallic per texel (principled only; else the material's value).
  bool fit_metallic = false;
  // Weight of the prior per texel: λ in Σ_k (model_k - photo_k)² + λ (x - x_prior)²,
  // for each fitted quantity (colour channels, roughness, metallic).
  double prior_weight = 1e-4;
  // Roughness grid points over [roughness_min, 1] before refinement.
  int roughness_steps = 25;
  // Smallest roughness searched.
  float roughness_min = 0.02f;
  // Metallic grid points over [0, 1] (with fit_metallic).
  int metallic_steps = 11;
  // Golden-section iterations refining roughness (and metallic).
  int refine_iterations = 12;
  // Texture size, texels (0: one texel per pixel from the UV density).
  int texture_width = 0;
  int texture_height = 0;
  // Light samples per pixel for area lights (rect, dome).
  int area_light_samples = 16;
  // Worker threads (0: all cores).
  int threads = 0;
  // Throws flawforge::Error naming the bad field.
  void Check() const;
};

// What the fit produced.
struct TextureFitResult {
  // Texture maps, texel (0, 0) at the image's top-left: CV_32FC3 BGR linear
  // base colour, CV_32FC1 roughness and (with fit_metallic) metallic.
  cv::Mat base_color, roughness, metallic;
  // CV_8UC1: 255 where a pixel landed on the texel, 128 hole-filled, 0 prior.
  cv::Mat coverage;
  // Share of texels that pixels landed on.
  double coverage_fraction = 0.0;
  // Part pixels that were fitted.
  int64_t pixels_fitted = 0;
  // Per photo: RMS of (model - photo) over the part's pixels with the prior
  // material and with the per-pixel fit (the fit's own model).
  std::vector<double> model_rms_before, model_rms_after;
};

// Fits maps to `photos` (linear CV_32FC3 BGR or CV_32FC1, one per light of
// `built` in order, each the camera's size); `built` is BuildScene(scene).
// Throws flawforge::Error for a wrong number or size of photos, a material
// type other than lambert, conductor or principled, a conductor given by
// complex IOR (no colour to fit), or triplanar texture mapping.
TextureFitResult FitTextures(const render::SceneOptions& scene, const render::BuiltScene& built,
                             const std::vector<cv::Mat>& photos, const TextureFitOptions& options);

// The material the maps go with: the scene's material and its other maps
// (normal map kept; metallic map replaced with fit_metallic), with the fitted
// maps at `base_color_path`, `roughness_path` (and `metallic_path` if not
// empty), uv mapping with the scene's uv_scale.
render::TextureOptions FittedTextureOptions(const render::SceneOptions& scene,
                                            const std::string& base_color_path,
                                            const std::string& roughness_path,
                                            const std::string& metallic_path);

// Writes DIR/base_color.png (sRGB, 16-bit), DIR/roughness.png (linear,
// 16-bit), DIR/metallic.png (if fitted) and DIR/material.yaml referencing
// them (relative paths). Returns the material file's path.
std::string WriteTextureFit(const render::SceneOptions& scene, const TextureFitResult& result,
                            const std::string& dir);

// A linear render (CV_32FC3) as the scene's sensor records it on average:
// times exposure · gain · vignetting, clipped at 1 (a copy when the sensor is
// disabled). What a photo is compared with.
cv::Mat SensorScaled(const cv::Mat& linear, const render::SensorOptions& sensor);

// What `flawforge fit-textures` does, end to end.
struct FitTexturesRun {
  // Scene recipe (its camera, lights and material: the prior).
  std::string scene_path;
  // One photo per light, in the order of the scene's lights (fit/photo.h LoadPhoto).
  std::vector<std::string> photo_paths;
  // Output folder (new or empty).
  std::string output_dir;
  // Largest photo-to-render shift to correct, pixels (0: photos are taken as registered).
  double align_max_px = 0.0;
  TextureFitOptions fit;
};

// Loads the scene and photos, aligns each photo to a render of the prior
// (if asked), fits, writes the maps and material.yaml, re-renders the scene
// with the fitted material and writes DIR/fit_report.json (per photo: RMS
// and mean absolute residual of the render against the photo over the part,
// before = the scene's material, after = the fitted maps). Returns the report.
std::string RunFitTextures(const FitTexturesRun& run);

}  // namespace flawforge::fit
