// Internal to the render module: the material-parsing, checking and parameter
// pieces of the Ward and Lafortune kinds (analytic_bsdfs.cc), which bsdfs.cc's
// ParseMaterial, Material::Check and Material::Params call for those types.
#pragma once

#include <string>
#include <vector>

#include "flawforge/render/bsdf.h"

namespace flawforge::render::internal {

// Material-key helpers of both parsers (bsdfs.cc, analytic_bsdfs.cc): every
// channel of `c` in [0, 1]; an [r, g, b] key (three values, else an error at
// its line) or `def`; a number key or `def`.
bool InUnit(const Rgb& c);
Rgb GetRgb(const recipe::Dict& dict, const std::string& key, const Rgb& def);
float GetFloat(const recipe::Dict& dict, const std::string& key, float def);

// Reads the keys of `type: ward` (kd, ks, alpha_x, alpha_y) into `m`.
void ParseWardKeys(const recipe::Dict& dict, Material* m);
// Reads the keys of `type: lafortune` (kd, lobes: [{cx, cy, cz, n, rho}, ...])
// into `m`, checking each lobe with errors at its line.
void ParseLafortuneKeys(const recipe::Dict& dict, Material* m);
// Throws flawforge::Error for the first out-of-range Ward / Lafortune field of
// `m` (only those of its type).
void CheckAnalyticMaterial(const Material& m);
// Appends the fittable parameters of a Ward or Lafortune material.
void AppendAnalyticParams(Material* m, std::vector<MaterialParam>* params);
// The BSDF of a Ward or Lafortune material, `kd` replacing its diffuse colour.
Bsdf MakeAnalyticBsdf(const Material& m, const Rgb& kd);

}  // namespace flawforge::render::internal
