// Calibrated photometric stereo: per-pixel surface normals and albedo from one
// image per known directional light (Woodham 1980).
//
// Frames and layouts (as DiLiGenT):
//  - Light directions and normals are unit vectors in the camera frame: x to
//    the right, y UP, z toward the camera. Image rows run down, so row r of an
//    image is at y = -r in this frame.
//  - A normal map is CV_32FC3 with channels (x, y, z) in that order (not BGR);
//    a pixel without a normal (outside the mask, or unsolvable) holds (0, 0, 0).
//  - Captures are linear images (CV_32FC1, or CV_32FC3 in OpenCV's BGR
//    order; or the same as 16-bit codes, CV_16UC1 / CV_16UC3, with a scale to
//    linear), all the same size; light intensities are given as (r, g, b).
#pragma once

#include <memory>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

namespace flawforge::render {
struct Material;
}  // namespace flawforge::render

namespace flawforge::ps {

// One capture set: an image per light, the lights, and where the object is.
struct Capture {
  // One image per light, all of one type: linear float (CV_32FC1 or CV_32FC3,
  // BGR), or 16-bit codes (CV_16UC1 or CV_16UC3: 16-bit PNGs, a 16-bit
  // sensor) that the solvers read as they are, never widened to a float copy.
  std::vector<cv::Mat> images;
  // Linear value of one stored unit: the solvers see image values times this
  // (1 for float images in linear units; 1 / 65535 for 16-bit codes whose full
  // scale is 1). Folded into the per-light normalisation, so it costs nothing.
  double image_scale = 1.0;
  // Unit light directions (toward the light) in the camera frame, one per image.
  std::vector<cv::Vec3d> light_directions;
  // Light intensities (r, g, b), one per image; images are divided by them.
  std::vector<cv::Vec3d> light_intensities;
  // CV_8UC1, nonzero where the object is; empty means every pixel.
  cv::Mat mask;
  // Where each image came from (for messages); may be empty.
  std::vector<std::string> image_paths;
  // Material solver only: unit directions from the surface toward the camera,
  // CV_32FC3 (x, y, z) per pixel; empty means a telecentric camera, (0, 0, 1).
  cv::Mat view_directions;
  // The part's material when the capture names one (rig.yaml `material:`):
  // the material solver's default; null: none.
  std::shared_ptr<const render::Material> material;
};

// Checks that `capture` is consistent (counts, sizes, types, unit lights,
// positive intensities, lights that span 3-D); throws flawforge::Error if not.
void CheckCapture(const Capture& capture);

// How the normals and albedo are solved.
struct SolverOptions {
  // "lambertian" (least squares on every light), "robust" (rank trimming) or
  // "material" (fit of the part's BSDF, material_solver.h).
  std::string solver = "lambertian";
  // Albedo per colour channel (true) or of the luminance only (false).
  bool color_albedo = true;
  // Robust: fraction of each pixel's darkest observations discarded (shadows).
  double dark_fraction = 0.25;
  // Robust: fraction of each pixel's brightest observations discarded (highlights).
  double bright_fraction = 0.15;
  // Robust: fewest observations kept per pixel (at least 3), whatever the fractions say.
  int min_lights = 3;
  // Robust: passes that drop kept observations the current normal puts in
  // attached shadow (n.l <= shadow_cos) and re-solve; 0 = trimming only.
  int refine_iterations = 2;
  // Robust: cosine at or below which an observation counts as in attached shadow.
  double shadow_cos = 0.02;
  // Pixels whose brightest observation is at or below this get no normal
  // (no signal). In linear image units (1 = the format's largest value), so
  // the units of the light intensities do not move it: the normalised
  // observations (image / intensity) are compared with SignalFloor().
  double min_intensity = 1e-6;
  // Worker threads; <= 0 means all cores.
  int threads = 0;
  // Lambertian, grey albedo: write outputs of 16 MiB or more with
  // non-temporal stores (straight to memory, not read for ownership first).
  // On by default: on a quiet machine the 1024² x 8 solve took 5.4 ms with
  // them against 7.7 ms without (docs/photometric-stereo.md, Speed).
  bool stream_outputs = true;
  // Material: the part's BSDF; null: the capture's (Capture::material).
  std::shared_ptr<const render::Material> material;
  // Material: an observation below this fraction of its prediction is a cast shadow.
  double material_shadow_ratio = 0.3;
  // Material: most Levenberg-Marquardt iterations of the per-pixel refinement.
  int material_iterations = 12;
  // Material: start a pixel from its left neighbour's normal and skip the
  // lookup where that fits as well (material_internal.h, kWarmAccept).
  bool material_warm_start = true;

  // Throws flawforge::Error naming the first invalid field.
  void Check() const;
};

// What a solver returns.
struct SolverResult {
  // CV_32FC3 unit normals (x, y, z), zero where there is none.
  cv::Mat normal;
  // Albedo: CV_32FC3 (BGR) for colour captures with color_albedo, else CV_32FC1.
  cv::Mat albedo;
  // CV_32FC1 RMS residual of the Lambertian fit over the observations used,
  // relative to their mean intensity (0 = perfect fit).
  cv::Mat residual;
  // CV_32FC1 in [0, 1]: max(0, 1 - residual), 0 where there is no normal.
  cv::Mat confidence;
  // CV_8UC1: 255 where a normal was solved.
  cv::Mat valid;
};

// Solves the capture with the solver `options.solver` names. Every pixel in
// the mask is solved; pixels outside it are zero. "material" is SolveMaterial
// (material_solver.h).
//
// Both solvers divide each image by its light's intensity and solve the normal
// on the luminance (Rec. 709 weights) of the normalised images. "lambertian"
// applies the precomputed pseudo-inverse of the light matrix to all
// observations. "robust" sorts each pixel's observations by luminance, drops
// the darkest `dark_fraction` (cast and attached shadows) and the brightest
// `bright_fraction` (specular highlights), and solves least squares on the
// rest; it falls back to all lights where the kept lights do not span 3-D.
// It then drops, `refine_iterations` times, the kept observations that the
// current normal predicts to be in attached shadow and re-solves (only ever
// removing, so a cast shadow that trimming dropped is not let back in).
// Albedo is then fitted per channel by least squares given the normal, over
// the same observations.
SolverResult Solve(const Capture& capture, const SolverOptions& options);

// Why a pixel of the mask got no normal, or what to distrust in one it got.
struct SolveReport {
  // Pixels of the capture's mask (every pixel without one).
  int64_t pixels = 0;
  // Pixels with a normal.
  int64_t solved = 0;
  // Unsolved: no signal (the brightest normalised observation at or below
  // SolverOptions::min_intensity: outside the lights' reach, or black).
  int64_t dark = 0;
  // Unsolved with signal: the solver found no normal that explains the
  // observations (lights that do not span 3-D over the kept ones, a zero
  // least-squares vector, or no material candidate with a positive scale).
  int64_t no_fit = 0;
  // Pixels (solved or not) with at least one observation at the largest
  // 16-bit code (65535): a clipped highlight, which biases the normal.
  int64_t clipped = 0;
  // Per mask pixel (CV_8UC1): 0 solved or outside the mask, kUnsolvedDark,
  // kUnsolvedNoFit.
  cv::Mat reason;
};
inline constexpr uint8_t kUnsolvedDark = 1, kUnsolvedNoFit = 2;

// min_intensity in the units of the normalised observations: divided by the
// mean luminance of the capture's light intensities.
double SignalFloor(const Capture& capture, const SolverOptions& options);

// Classifies the unsolved pixels of a solve and counts clipped ones.
SolveReport ReportSolve(const Capture& capture, const SolverResult& result,
                        const SolverOptions& options);

// Luminance weights used for normals, applied to BGR channels.
inline constexpr double kLumaB = 0.0722, kLumaG = 0.7152, kLumaR = 0.2126;

}  // namespace flawforge::ps
