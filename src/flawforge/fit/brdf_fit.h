// Fitting analytic BSDF models to BRDF measurements (`flawforge fit-brdf`),
// and converting between models by fitting one to samples of another.
//
// The fit is a bounded least-squares problem over the model's parameters
// (render::Material::Params(), a subset per model), solved by a deterministic
// multi-start local search: BOBYQA (NLopt) from a model-specific start and
// from `num_starts` points drawn from util/rng.h, each for a few hundred
// evaluations, then a longer BOBYQA polish of the best three. Parameters are
// searched in a unit cube (exponents and Ward widths on a log scale); a Ward
// or Lafortune candidate whose diffuse + specular exceeds 1 in a channel is
// scaled down to 1, so every result renders and passes Material::Check().
//
// Metrics (per measurement k with cosθi = wi.z, per channel c; f the model,
// m the measurement, both without the cosine; mean over k and c):
//   log:    (log(1 + f·cosθi) − log(1 + m·cosθi))²   compresses specular peaks
//                                                     (as Löw et al. 2012)
//   cosine: ((f − m)·cosθi)²                         the reflected radiance's L2
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <string>
#include <vector>

#include "flawforge/render/brdf_measurement.h"
#include "flawforge/render/bsdf.h"

namespace flawforge::fit {

// The analytic models fit-brdf fits.
enum class BrdfModel {
  kPrincipled,  // base_color, metallic, roughness, specular_ior_level (ior 1.5)
  kGgx,         // conductor with Schlick Fresnel: f0, roughness (+ anisotropy)
  kLafortune,   // kd and 1..3 lobes (cx, cy, cz, n, rho)
  kWard,        // kd, ks, alpha_x, alpha_y
};

// The least-squares metric (see the file comment).
enum class BrdfMetric { kLog, kCosine };

// "principled", "ggx", "lafortune", "ward" → BrdfModel; flawforge::Error listing them otherwise.
BrdfModel ParseBrdfModel(const std::string& name);
// The command-line name of `model`.
const char* BrdfModelName(BrdfModel model);
// "log", "cosine" → BrdfMetric; flawforge::Error otherwise.
BrdfMetric ParseBrdfMetric(const std::string& name);
// The command-line name of `metric`.
const char* BrdfMetricName(BrdfMetric metric);

// How to fit.
struct BrdfFitOptions {
  // Target model.
  BrdfModel model = BrdfModel::kPrincipled;
  // Least-squares metric.
  BrdfMetric metric = BrdfMetric::kLog;
  // ggx, principled: also fit anisotropic and anisotropic_rotation.
  bool anisotropic = false;
  // lafortune: number of cosine lobes, 1..3.
  int lafortune_lobes = 1;
  // Measurements used at most (an evenly spread subset); 0 = all.
  int max_samples = 4000;
  // Random starts of the multi-start search (besides the model's own start).
  int num_starts = 12;
  // Objective evaluations per start.
  int start_evaluations = 250;
  // Objective evaluations of each final polish.
  int polish_evaluations = 2500;
  // Seed of the random starts.
  uint64_t seed = 1;

  // Throws flawforge::Error naming the first bad field.
  void Check() const;
};

// What a fit found.
struct BrdfFitResult {
  // The fitted material (type conductor for ggx), valid for Material::Check().
  render::Material material;
  // The metric's value at the optimum (mean over measurements and channels).
  double error = 0.0;
  // Per channel: sqrt(Σ cosθi (f − m)² / Σ cosθi m²), the cosine-weighted RMS
  // error relative to the measurements' RMS.
  Eigen::Array3d rms_relative_error = Eigen::Array3d::Zero();
  // Objective evaluations in all.
  int evaluations = 0;
  // Wall-clock seconds of the fit.
  double seconds = 0.0;
  // Measurements used.
  int num_samples = 0;
};

// The valid measurements of `in` (finite values ≥ 0, both directions above
// the horizon, unit length after normalising), at most `max_samples` of them
// evenly spread over the input order (0 = all).
std::vector<render::BrdfMeasurement> SelectMeasurements(
    const std::vector<render::BrdfMeasurement>& in, int max_samples);

// Fits `options.model` to `measurements`. Deterministic for given inputs.
// Throws flawforge::Error if no measurement is valid or the options are bad.
BrdfFitResult FitBrdf(const std::vector<render::BrdfMeasurement>& measurements,
                      const BrdfFitOptions& options);

// The metric's value (mean over measurements and channels) for `bsdf`.
double BrdfFitError(const render::Bsdf& bsdf,
                    const std::vector<render::BrdfMeasurement>& measurements, BrdfMetric metric);
// Per channel sqrt(Σ cosθi (f − m)² / Σ cosθi m²) for `bsdf`.
Eigen::Array3d BrdfRmsRelativeError(const render::Bsdf& bsdf,
                                    const std::vector<render::BrdfMeasurement>& measurements);

// About `num_samples` values of `material`'s BSDF on a deterministic,
// stratified set of (wo, wi): wo on a grid over the hemisphere (θo ≤ 87°), and
// for each wo half of the wi cosine-distributed, half drawn by the BSDF's own
// sampler (so narrow lobes are covered). For converting between models.
std::vector<render::BrdfMeasurement> SampleMaterialBrdf(const render::Material& material,
                                                        int num_samples);

// Reads fit-brdf's input: a material file (`.yaml`, `.yml`), sampled with
// SampleMaterialBrdf at `max_samples` (default 4000 when 0), or measurements
// (MERL `.binary`, `.csv`) by render::ReadBrdfMeasurements. Throws
// flawforge::Error naming the path for a missing or unreadable file.
std::vector<render::BrdfMeasurement> LoadBrdfMeasurements(const std::string& path, int max_samples);

// What `flawforge fit-brdf` was asked to do.
struct FitBrdfCommandOptions {
  // Measurements (MERL .binary, .csv) or a material file (.yaml) to convert.
  std::string input;
  // Material file to write.
  std::string output;
  // JSON report to write (empty: none).
  std::string report;
  // The fit.
  BrdfFitOptions fit;

  // Throws flawforge::Error naming the first bad field.
  void Check() const;
};

// Runs fit-brdf: loads the input, fits, writes the material file (with the
// error in its leading comment) and the report. Returns the fit.
BrdfFitResult RunFitBrdf(const FitBrdfCommandOptions& options);

}  // namespace flawforge::fit
