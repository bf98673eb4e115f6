// Height-field shading of route-1 defects (paper §2).
//
// The combined depth field becomes a height field h = -depth (µm). Its
// normals (camera frame: x right, y up, z toward the camera) are lit by
// directional lights with a diffuse and a Blinn-Phong specular term, plus
// cast shadows found by marching the height field toward each light. The
// photo is multiplied by S(n) / S(flat): its texture is kept, and pixels
// outside the defects (depth 0) are returned bit-identical.
#pragma once

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <vector>

#include "flawforge/recipe/dict.h"
#include "flawforge/routes/surface/defects.h"
#include "flawforge/util/rng.h"

namespace flawforge::surface {

// A directional light.
struct Light {
  // Direction toward the light in the image plane, degrees counter-clockwise
  // from the image x axis (0 = from the right, 90 = from the top).
  double azimuth_deg = 0.0;
  // Angle of the light above the surface, degrees (90 = straight down the view axis).
  double elevation_deg = 20.0;
  // Relative strength.
  double intensity = 1.0;
  void Check() const;
};

struct ShadingOptions {
  // The lights; the default is one raking light from the upper right.
  std::vector<Light> lights = {Light{30.0, 20.0, 1.0}};
  // Light that reaches every point regardless of slope and shadow.
  double ambient = 0.08;
  // Weight of the Lambertian term.
  double diffuse = 0.75;
  // Weight of the Blinn-Phong specular term (view direction +z).
  double specular = 0.25;
  // Blinn-Phong exponent (higher = tighter highlight).
  double shininess = 30.0;
  // Whether defects cast shadows onto themselves.
  bool shadows = true;
  // Height over which a shadow edge fades, µm (0 = hard shadows).
  double shadow_softness_um = 3.0;
  void Check() const;
};

// Reads the shading keys of the `surface:` section (lights, ambient, diffuse,
// specular, shininess, shadows, shadow_softness_um).
ShadingOptions ParseShadingOptions(const recipe::Dict& section);

// JSON of the lights (for the sample's params).
nlohmann::json LightsToJson(const std::vector<Light>& lights);

// Unit normal (camera frame) at pixel (x, y) of a height field in µm with
// pixels `pixel_size_um` apart, from central differences (one-sided at the
// image border). Returns (nx, ny, nz).
cv::Vec3f HeightNormal(const cv::Mat& height_um, int x, int y, double pixel_size_um);

// Fraction of `light` reaching pixel (x, y) of `height_um` (1 = lit, 0 = in
// shadow): marches from the pixel toward the light until the ray is above the
// undamaged surface (h = 0), with bilinear height lookups.
float LightVisibility(const cv::Mat& height_um, int x, int y, double pixel_size_um,
                      const Light& light, double softness_um);

// Shades `image` (CV_32FC1/3, linear) in place where `depth_um` (CV_32FC1, same
// size) is > 0. Pixels with depth 0 are not touched.
void ShadeDefects(cv::Mat& image, const cv::Mat& depth_um, double pixel_size_um,
                  const ShadingOptions& options);

// Blends the corrosion-product colour into `image` (albedo, before shading)
// inside `window`, with weight strength × depth / max depth × texture, where
// `depth_um` (CV_32FC1, window size) is > 0. `rng` keys the texture.
void ApplyTint(cv::Mat& image, const cv::Rect& window, const cv::Mat& depth_um,
               double pixel_size_um, const TintOptions& tint, const Rng& rng);

}  // namespace flawforge::surface
