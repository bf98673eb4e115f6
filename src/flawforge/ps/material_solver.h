// Photometric stereo that knows the material (`solver: material`): per-pixel
// normals of a glossy or metallic part from the renderer's own BSDF model,
// where the Lambertian solvers are biased by the specular lobe.
//
// Model. Under directional light i (unit direction l_i toward the light,
// camera frame) a pixel whose surface has normal n and is seen along the unit
// view direction v (toward the camera) has, after dividing the image by the
// light's intensity,
//   I_i = s · f(wo, wi) · max(0, n · l_i),
// with f the material's BSDF (render/bsdf.h; wo = v and wi = l_i in the
// shading frame of n) and s an unknown per-pixel scale (exposure, albedo or
// reflectance variation). Cast shadows and interreflections are not modelled.
//
// Solve, per pixel, on the square roots of the luminances (sqrt(I) =
// sqrt(s) sqrt(P) keeps the scale a factor, gives the dim lights around a
// highlight their weight, and stabilises shot noise's variance):
//  1. Lookup against a virtual reference sphere: tables of the predicted
//     intensity vectors of a dense set of candidate normals over the visible
//     hemisphere, built once per solve by evaluating the BSDF under the same
//     lights and view (a 4° grid and a 1° grid in azimuthal-equidistant
//     coordinates about the view axis, out to 88° from it). The pixel's
//     vector is matched by normalised correlation (the closed-form scale
//     least squares) over the coarse grid; the 7 × 7 fine cells around each
//     of its 4 best local maxima are then searched (a specular lobe makes the
//     coarse scores steep near the true normal, so the single best coarse
//     cell can lie in a wrong, flatter basin).
//  2. Levenberg-Marquardt refinement of the two normal angles and the scale
//     against the exact BSDF (forward-difference derivatives), from the lookup.
//  3. Cast shadows: an observation below `material_shadow_ratio` of its
//     prediction (where the prediction is at least 5% of the pixel's
//     brightest) is dropped and the pixel is matched and refined again on the
//     rest (twice at most, kept only if the fit improves). If the fit is still
//     poor (relative RMS misfit above 5%), the hypothesis that the darkest 1,
//     2 or 3 observations are shadows is tried, since a fit can tilt away
//     from a shadowed light to explain it as an attached shadow; it is taken
//     when it halves the misfit and predicts those observations brighter than
//     they are. At least 3 observations are always kept.
//  4. Albedo: the scale s per colour channel (1 where the image is exactly as
//     bright as the material predicts), fitted by least squares given the
//     normal. Residual: RMS misfit of the fitted model over the observations
//     kept, relative to their mean; confidence = max(0, 1 - residual).
//
// Camera. A telecentric camera (Capture::view_directions empty) sees every
// pixel along +z, and the lookup tables are exact for every pixel. With
// per-pixel view directions (a pinhole camera) the tables are built for the
// mean view direction over the mask, so the lookup is approximate away from
// the image centre; the refinement uses each pixel's own view direction and
// removes that approximation where it converges.
//
// Shading frame. The tangent is the camera's x axis projected onto the
// tangent plane; the renderer uses the mesh's UV direction (or world x), so
// for anisotropic materials the solver's lobe orientation is an approximation.
// Texture maps are not modelled: a material with textures is an error.
#pragma once

#include <string>
#include <vector>

#include "flawforge/ps/solver.h"
#include "flawforge/render/bsdf.h"
#include "flawforge/render/material_io.h"

namespace flawforge::recipe {
class Dict;
}  // namespace flawforge::recipe

namespace flawforge::ps {

// Solves `capture` with the material of options.material (else
// capture.material): see the file comment. Throws flawforge::Error if neither
// gives a material or the capture is inconsistent (CheckCapture, view
// directions of the wrong size or type).
SolverResult SolveMaterial(const Capture& capture, const SolverOptions& options);

// The part's material fitted to the capture itself (self-calibration, for
// `--solver material` without a material): Principled base colour (grey),
// metallic, roughness and specular level minimising the material solver's
// misfit over pixels spread across the part's normals, refitted with the
// normals of the fitted material until it stops improving
// (material_calibrate.cc). Throws flawforge::Error when too few pixels have
// signal.
struct MaterialCalibration {
  render::Material material;
  // Mean robust misfit, log(1 + (e / 0.02)^2) of each calibration pixel's
  // relative misfit e, at the fitted material.
  double misfit = 0.0;
  int pixels = 0, rounds = 0, evaluations = 0;
  // One line per round.
  std::vector<std::string> log;
};
MaterialCalibration CalibrateMaterial(const Capture& capture, const SolverOptions& options);

// The material of a capture rig's or a recipe's `material:` section, read as
// a scene's is (render::ParseMaterialSection: the keys inline, or
// `{file: fitted.yaml}`), unused keys reported; texture maps are an error,
// since the solver models constant materials only.
render::Material ParsePsMaterial(const recipe::Dict& section);

// The material for `flawforge ps --material FILE`: a material file as the
// fitting commands write it (`version: 1` and `material:`, read by
// render::LoadMaterialFile), or a scene recipe or rig.yaml with a
// `material:` section (its other keys are ignored). A file without
// `material:` (e.g. a bare `{type: principled, ...}` mapping) is an error that
// names the format. Throws flawforge::Error (file:line) for a missing file or
// bad keys.
render::Material LoadPsMaterial(const std::string& path);

}  // namespace flawforge::ps
