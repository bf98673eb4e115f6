// What fit-textures' files share (internal to fit/): texture_fit_solver.cc
// solves one pixel (the closed-form base colour for a roughness and
// metallic, searched on a grid and refined), texture_fit.cc builds every
// pixel's problem from the geometry pass, the lights and the photos and
// solves them in parallel, texture_fit_texels.cc turns the solved pixels into
// texture maps; texture_fit_run.cc (the command: maps, material file, report)
// uses only texture_fit.h.
#pragma once

#include <cstdint>
#include <vector>

#include "flawforge/fit/texture_fit.h"
#include "flawforge/render/aov.h"
#include "flawforge/render/bsdf.h"
#include "flawforge/render/math.h"

namespace flawforge::fit::texture_fit_internal {

using render::Rgb;
using render::Vec3f;

// One light sample at a pixel: the local direction toward the light and
// Li · cosθ / pdf (zero when shadowed).
struct LightTerm {
  Vec3f wi = Vec3f::UnitZ();
  Rgb weight = Rgb::Zero();
};

// The per-pixel problem: what the photos say and how light arrives.
struct PixelProblem {
  Vec3f wo = Vec3f::UnitZ();
  // Per photo: its light's samples, the photo value divided by the sensor
  // scale (RGB), and which channels are usable (not clipped).
  std::vector<std::vector<LightTerm>> terms;
  std::vector<Rgb> target;
  std::vector<Rgb> use;
  // The prior (the scene's material, or its maps, at this point).
  Rgb prior_color = Rgb::Zero();
  float prior_roughness = 0.5f;
  float prior_metallic = 0.0f;
};

// The solved values at one pixel and the cost.
struct PixelFit {
  Rgb color = Rgb::Zero();
  float roughness = 0.5f;
  float metallic = 0.0f;
  double cost = 0.0;
};

// The best fit of `problem` under `material` (texture_fit_solver.cc): the
// base colour in closed form; roughness (not for lambert) and, with
// options.fit_metallic on a principled material, metallic on a grid, refined
// by golden-section search.
PixelFit SolvePixel(const render::Material& material, const PixelProblem& problem,
                    const TextureFitOptions& options);

// Pixels -> texels (texture_fit_texels.cc): the maps, coverage and
// coverage_fraction of `result` from the pixels with `fitted` set (index
// y * width + x of the AOV images), splatted onto the texels under their UVs
// (times uv_scale, wrapped), holes filled, the material's values elsewhere.
// The size is options' texture size, or from the UV density where 0.
void MapsFromPixels(const std::vector<PixelFit>& fits, const std::vector<uint8_t>& fitted,
                    const render::AovImages& aov, const render::Material& material,
                    const TextureFitOptions& options, float uv_scale, TextureFitResult* result);

}  // namespace flawforge::fit::texture_fit_internal
