// Measured (tabulated) isotropic BRDFs: a table over Rusinkiewicz's half /
// difference angles, read from the MERL binary format or resampled from a CSV
// of scattered measurements, with trilinear lookup and an importance sampler
// for the renderer's MeasuredBsdf kind (bsdf.h).
//
// Coordinates (Rusinkiewicz 1998): h = normalize(wi + wo) has polar angle θh
// (its azimuth φh is dropped: the BRDF is isotropic); the difference vector
// d = R_y(−θh) R_z(−φh) wi has polar angle θd and azimuth φd. Reciprocity
// (swapping wi and wo maps φd to φd + π) halves φd's range to [0, π).
//
// Table layout (as MERL's BRDFRead.cpp): cell (ih, id, ip) of θh, θd, φd,
// φd changing fastest: index = (ih · n_theta_d + id) · n_phi_d + ip. Cell
// positions: θh = (ih / n_theta_h)² · π/2 (MERL's sqrt mapping, which puts
// more cells near the specular peak), θd = id / n_theta_d · π/2 and
// φd = ip / n_phi_d · π. The value stored at a cell is the BRDF sampled at that
// position (MERL's own reader looks up the cell at or below a coordinate,
// i.e. floors its continuous index).
//
// Interpolation: trilinear in continuous index space (x_h = n_theta_h ·
// sqrt(θh / (π/2)), x_d = n_theta_d · θd / (π/2), x_p = n_phi_d · φd / π),
// clamped at the last θh / θd cell and periodic in φd (period π, so the lookup
// is exactly reciprocal). Invalid cells (negative in the file, as MERL marks
// unmeasured angles) drop out of the eight weights, which are renormalised;
// where all eight are invalid the BRDF is 0.
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "flawforge/render/brdf_measurement.h"
#include "flawforge/render/math.h"

namespace flawforge::recipe {
class Dict;
}  // namespace flawforge::recipe

namespace flawforge::render {

struct Material;

// Rusinkiewicz half / difference angles of a direction pair, radians.
struct HalfDiffCoords {
  float theta_h = 0.0f;  // ∈ [0, π/2] for directions above the horizon
  float theta_d = 0.0f;  // ∈ [0, π/2]
  float phi_d = 0.0f;    // ∈ [0, 2π); the table uses it modulo π
};

// (θh, θd, φd) of wo, wi (unit vectors in the local frame, z = normal).
HalfDiffCoords ToHalfDiff(const Vec3f& wo, const Vec3f& wi);
// The inverse for φh = 0: the pair (wo, wi) with the given angles (wo, wi may
// lie below the horizon for θh + θd > π/2).
void FromHalfDiff(const HalfDiffCoords& c, Vec3f* wo, Vec3f* wi);

// How a CSV of scattered samples is resampled onto the table.
struct CsvResampleOptions {
  // Table size (θh, θd, φd cells). Coarser than MERL's 90 × 90 × 180 by
  // default, since a goniometer gives far fewer samples than cells.
  int n_theta_h = 45;
  int n_theta_d = 45;
  int n_phi_d = 90;
  // Samples averaged per cell (inverse squared distance weights).
  int k_nearest = 8;
  // Cells whose nearest sample is farther than this (radians, in the
  // embedding of measured_brdf_resample.cc) stay invalid: the BRDF is 0 there.
  float max_distance = 0.35f;
  // Fewer samples than this is an error.
  int min_samples = 20;

  // Throws flawforge::Error naming the first bad field.
  void Check() const;
};

// A tabulated isotropic RGB BRDF (1/sr, without cosθi), immutable once built.
// Lookups are thread-safe and allocate nothing.
class MeasuredBrdf {
 public:
  // The MERL per-channel scale factors (file value × scale = BRDF, 1/sr).
  static constexpr double kScaleR = 1.0 / 1500.0;
  static constexpr double kScaleG = 1.15 / 1500.0;
  static constexpr double kScaleB = 1.66 / 1500.0;

  // A table of the given size with every cell invalid; fill with SetCell,
  // then call BuildSampler before sampling.
  MeasuredBrdf(int n_theta_h, int n_theta_d, int n_phi_d);

  // Reads a MERL binary file: int32 dims (n_theta_h, n_theta_d, n_phi_d; MERL's
  // own are 90 90 180, but any dims in [1, 1024] with ≤ 2^26 cells are
  // accepted so that tests and converters can write small tables), then the
  // red, green and blue blocks of doubles, little-endian. Throws
  // flawforge::Error naming the path for a missing, truncated, over-long or
  // malformed file (NaN, no valid cell). The sampler is built.
  static std::shared_ptr<const MeasuredBrdf> ReadMerl(const std::string& path);
  // Reads a CSV of samples (see ReadBrdfCsv) and resamples it onto a table:
  // each cell averages its k nearest samples, by inverse squared distance, in
  // the Euclidean embedding (θh, θd cos 2φd, θd sin 2φd), which identifies φd
  // with φd + π (reciprocity) and ignores φd where θd = 0. The sampler is built.
  static std::shared_ptr<const MeasuredBrdf> FromCsv(const std::string& path,
                                                     const CsvResampleOptions& options = {});
  // Loads `path` by its extension: `.binary` (MERL) or `.csv` (default options).
  static std::shared_ptr<const MeasuredBrdf> Load(const std::string& path);
  // Resamples measurements (as FromCsv); `where` names their source in errors.
  static std::shared_ptr<MeasuredBrdf> Resample(const std::vector<BrdfMeasurement>& samples,
                                                const CsvResampleOptions& options,
                                                const std::string& where);

  // Writes the MERL binary format (invalid cells as −1 in file units).
  // Throws flawforge::Error if the file cannot be written.
  void WriteMerl(const std::string& path) const;

  int n_theta_h() const { return n_[0]; }
  int n_theta_d() const { return n_[1]; }
  int n_phi_d() const { return n_[2]; }
  int num_cells() const { return n_[0] * n_[1] * n_[2]; }
  // Linear index of cell (ih, id, ip).
  int CellIndex(int ih, int id, int ip) const { return (ih * n_[1] + id) * n_[2] + ip; }
  // The angles at which cell (ih, id, ip) is sampled.
  HalfDiffCoords CellCoords(int ih, int id, int ip) const;
  // Continuous index (x_h, x_d, x_p) of the angles (see the file comment).
  Vec3f ContinuousIndex(const HalfDiffCoords& c) const;
  // The angles at a continuous index (inverse of ContinuousIndex).
  HalfDiffCoords CoordsAt(const Vec3f& index) const;

  // Sets a cell's value (1/sr); any negative channel marks it invalid.
  void SetCell(int ih, int id, int ip, const Rgb& value);
  // A cell's value, negative if invalid.
  Rgb Cell(int ih, int id, int ip) const;
  bool CellValid(int ih, int id, int ip) const { return valid_[CellIndex(ih, id, ip)] != 0; }

  // f(wo, wi) by trilinear interpolation; 0 unless both are above the horizon.
  Rgb Lookup(const Vec3f& wo, const Vec3f& wi) const;
  // The interpolated table at half / difference angles (no horizon test).
  Rgb LookupHalfDiff(const HalfDiffCoords& c) const;

  // Builds the importance sampler (below); called by the readers.
  void BuildSampler();
  // Draws wi from the sampling distribution for `wo` (wo.z > 0): `uc` picks
  // one of the two θo nodes around θo (probability by linear interpolation),
  // `u` a direction from that node's piecewise-constant density. Returns false
  // when no direction results. The density is SamplePdf.
  bool Sample(const Vec3f& wo, const Vec2f& u, float uc, Vec3f* wi) const;
  // The solid-angle density of Sample: the interpolation-weighted mixture of
  // the two nodes' densities (exactly what Sample draws from).
  float SamplePdf(const Vec3f& wo, const Vec3f& wi) const;

  // Sampler resolution: θo nodes over [0, π/2], and per node a grid of
  // θi (uniform in θ over [0, π/2]) × φ (relative azimuth φi − φo, [0, 2π))
  // cells, each with constant density per solid angle proportional to the
  // cell's mean f·cosθi (averaged over 2 × 2 points, Rgb averaged), plus 1%
  // of the node's mean so that no cell where f > 0 has zero density.
  static constexpr int kSampleThetaO = 24;
  static constexpr int kSampleThetaI = 48;
  static constexpr int kSamplePhi = 96;

 private:
  int SamplerCell(int node, int it, int ip) const {
    return (node * kSampleThetaI + it) * kSamplePhi + ip;
  }
  // Density (per solid angle) of node `node` at local direction (θi, relative φ).
  float NodePdf(int node, float cos_theta_i, float phi) const;
  // Nodes around wo's θo and the weight of the upper one.
  void Nodes(float cos_theta_o, int* lo, float* t) const;

  int n_[3];
  std::vector<float> values_;   // 3 per cell, 1/sr; negative if invalid
  std::vector<uint8_t> valid_;  // 1 per cell
  // Sampler: per node, the θi marginal CDF (kSampleThetaI + 1) and per θi row
  // the φ conditional CDF (kSamplePhi + 1), plus the cell densities.
  std::vector<float> row_cdf_;
  std::vector<float> col_cdf_;
  std::vector<float> cell_pdf_;
  bool has_sampler_ = false;
};

// Reads a CSV of measurements: columns theta_i, phi_i, theta_o, phi_o in
// degrees (θ ∈ [0, 90], φ any), then one value (grey) or r, g, b (1/sr,
// without cosθi, ≥ 0); comma-separated, an optional header line, blank lines
// and `#` comments skipped. Throws flawforge::Error with path:line.
std::vector<BrdfMeasurement> ReadBrdfCsv(const std::string& path);

// Writes measurements as such a CSV (with a header; r, g, b columns).
void WriteBrdfCsv(const std::string& path, const std::vector<BrdfMeasurement>& samples);

namespace internal {
// Reads the keys of `type: measured` (table, relative to the recipe's folder,
// and tint) into `m`, loading the table; errors at the key's file:line (an
// old `file:` key is an error saying to use `table:`).
void ParseMeasuredKeys(const recipe::Dict& dict, Material* m);
}  // namespace internal

}  // namespace flawforge::render
