// The importance sampler of measured BRDF tables (measured_brdf.h): per θo
// node a piecewise-constant density over (θi, relative φ) proportional to
// f·cosθi, mixed between the two nodes around a direction's θo.
#include <algorithm>
#include <cmath>
#include <cstddef>
#include <vector>

#include "flawforge/render/math.h"
#include "flawforge/render/measured_brdf.h"
#include "flawforge/render/measured_brdf_internal.h"
#include "flawforge/util/error.h"

namespace flawforge::render {

using measured_internal::kHalfPi;

void MeasuredBrdf::Nodes(float cos_theta_o, int* lo, float* t) const {
  const float theta_o = std::acos(std::clamp(cos_theta_o, 0.0f, 1.0f));
  const float x = theta_o / kHalfPi * static_cast<float>(kSampleThetaO - 1);
  *lo = std::clamp(static_cast<int>(x), 0, kSampleThetaO - 2);
  *t = std::clamp(x - static_cast<float>(*lo), 0.0f, 1.0f);
}

void MeasuredBrdf::BuildSampler() {
  constexpr int kSub = 2;
  constexpr float kDTheta = kHalfPi / kSampleThetaI;
  constexpr float kDPhi = 2.0f * kPi / kSamplePhi;
  const size_t cells = static_cast<size_t>(kSampleThetaO) * kSampleThetaI * kSamplePhi;
  cell_pdf_.assign(cells, 0.0f);
  row_cdf_.assign(static_cast<size_t>(kSampleThetaO) * (kSampleThetaI + 1), 0.0f);
  col_cdf_.assign(static_cast<size_t>(kSampleThetaO) * kSampleThetaI * (kSamplePhi + 1), 0.0f);
  std::vector<double> mass(static_cast<size_t>(kSampleThetaI) * kSamplePhi);
  std::vector<double> solid_angle(static_cast<size_t>(kSampleThetaI));
  for (int it = 0; it < kSampleThetaI; ++it) {
    solid_angle[static_cast<size_t>(it)] =
        (std::cos(it * static_cast<double>(kDTheta)) - std::cos((it + 1) * double{kDTheta})) *
        kDPhi;
  }
  for (int node = 0; node < kSampleThetaO; ++node) {
    // The last node is grazing, where f is 0 by the horizon test; sample just above it.
    const float theta_o =
        std::min(static_cast<float>(node) / (kSampleThetaO - 1) * kHalfPi, kHalfPi - 0.005f);
    const Vec3f wo(std::sin(theta_o), 0.0f, std::cos(theta_o));
    double total = 0.0;
    for (int it = 0; it < kSampleThetaI; ++it) {
      for (int ip = 0; ip < kSamplePhi; ++ip) {
        double sum = 0.0;
        for (int a = 0; a < kSub; ++a) {
          const float theta = (static_cast<float>(it) + (a + 0.5f) / kSub) * kDTheta;
          const float st = std::sin(theta), ct = std::cos(theta);
          for (int b = 0; b < kSub; ++b) {
            const float phi = (static_cast<float>(ip) + (b + 0.5f) / kSub) * kDPhi;
            const Vec3f wi(st * std::cos(phi), st * std::sin(phi), ct);
            sum += static_cast<double>(Average(Lookup(wo, wi))) * ct;
          }
        }
        const double m = sum / (kSub * kSub) * solid_angle[static_cast<size_t>(it)];
        mass[static_cast<size_t>(it) * kSamplePhi + static_cast<size_t>(ip)] = m;
        total += m;
      }
    }
    // A floor of 1% of the mean density, so that every cell where the
    // interpolated f may be > 0 can be sampled; a black node samples uniformly.
    const double floor_density = total > 0.0 ? 0.01 * total / (2.0 * kPi) : 1.0;
    double node_total = 0.0;
    for (int it = 0; it < kSampleThetaI; ++it) {
      for (int ip = 0; ip < kSamplePhi; ++ip) {
        double& m = mass[static_cast<size_t>(it) * kSamplePhi + static_cast<size_t>(ip)];
        m += floor_density * solid_angle[static_cast<size_t>(it)];
        node_total += m;
      }
    }
    float* rows = &row_cdf_[static_cast<size_t>(node) * (kSampleThetaI + 1)];
    double row_acc = 0.0;
    rows[0] = 0.0f;
    for (int it = 0; it < kSampleThetaI; ++it) {
      float* cols = &col_cdf_[(static_cast<size_t>(node) * kSampleThetaI + it) * (kSamplePhi + 1)];
      double row_total = 0.0;
      for (int ip = 0; ip < kSamplePhi; ++ip) {
        row_total += mass[static_cast<size_t>(it) * kSamplePhi + static_cast<size_t>(ip)];
      }
      double col_acc = 0.0;
      cols[0] = 0.0f;
      for (int ip = 0; ip < kSamplePhi; ++ip) {
        const double m = mass[static_cast<size_t>(it) * kSamplePhi + static_cast<size_t>(ip)];
        col_acc += m;
        cols[ip + 1] = static_cast<float>(col_acc / row_total);
        cell_pdf_[static_cast<size_t>(SamplerCell(node, it, ip))] =
            static_cast<float>(m / node_total / solid_angle[static_cast<size_t>(it)]);
      }
      cols[kSamplePhi] = 1.0f;
      row_acc += row_total;
      rows[it + 1] = static_cast<float>(row_acc / node_total);
    }
    rows[kSampleThetaI] = 1.0f;
  }
  has_sampler_ = true;
}

namespace {

// The bucket k of `u` ∈ [0, 1) in a CDF of n buckets (cdf[0] = 0, cdf[n] = 1),
// skipping empty ones, and `u` remapped to [0, 1) within it.
int SampleCdf(const float* cdf, int n, float u, float* u_remapped) {
  const float* it = std::upper_bound(cdf + 1, cdf + n + 1, u);
  const int k = std::clamp(static_cast<int>(it - (cdf + 1)), 0, n - 1);
  const float width = cdf[k + 1] - cdf[k];
  *u_remapped = width > 0.0f ? std::clamp((u - cdf[k]) / width, 0.0f, kOneMinusEpsilon) : 0.5f;
  return k;
}

// wi's azimuth relative to wo's, in [0, 2π).
float RelativePhi(const Vec3f& wo, const Vec3f& wi) {
  const float c = CosPhi(wo), s = SinPhi(wo);
  float phi = std::atan2(-s * wi.x() + c * wi.y(), c * wi.x() + s * wi.y());
  if (phi < 0.0f) phi += 2.0f * kPi;
  return phi;
}

}  // namespace

float MeasuredBrdf::NodePdf(int node, float cos_theta_i, float phi) const {
  constexpr float kDTheta = kHalfPi / kSampleThetaI;
  constexpr float kDPhi = 2.0f * kPi / kSamplePhi;
  const float theta = std::acos(std::clamp(cos_theta_i, 0.0f, 1.0f));
  const int it = std::clamp(static_cast<int>(theta / kDTheta), 0, kSampleThetaI - 1);
  const int ip = std::clamp(static_cast<int>(phi / kDPhi), 0, kSamplePhi - 1);
  return cell_pdf_[static_cast<size_t>(SamplerCell(node, it, ip))];
}

bool MeasuredBrdf::Sample(const Vec3f& wo, const Vec2f& u, float uc, Vec3f* wi) const {
  FF_CHECK_MSG(has_sampler_, "MeasuredBrdf::BuildSampler was not called");
  if (wo.z() <= 0.0f) return false;
  int lo;
  float t;
  Nodes(wo.z(), &lo, &t);
  const int node = uc < 1.0f - t ? lo : lo + 1;
  float ux, uy;
  const int it = SampleCdf(&row_cdf_[static_cast<size_t>(node) * (kSampleThetaI + 1)],
                           kSampleThetaI, u.x(), &ux);
  const int ip =
      SampleCdf(&col_cdf_[(static_cast<size_t>(node) * kSampleThetaI + it) * (kSamplePhi + 1)],
                kSamplePhi, u.y(), &uy);
  constexpr float kDTheta = kHalfPi / kSampleThetaI;
  constexpr float kDPhi = 2.0f * kPi / kSamplePhi;
  // Uniform in solid angle within the cell: uniform in cosθ and in φ.
  const float z_hi = std::cos(static_cast<float>(it) * kDTheta);
  const float z_lo = std::cos(static_cast<float>(it + 1) * kDTheta);
  const float z = Lerp(ux, z_hi, z_lo);
  if (!(z > 0.0f)) return false;
  const float phi = (static_cast<float>(ip) + uy) * kDPhi + SphericalPhi(wo);
  *wi = SphericalDirection(SafeSqrt(1.0f - z * z), z, phi);
  return true;
}

float MeasuredBrdf::SamplePdf(const Vec3f& wo, const Vec3f& wi) const {
  FF_CHECK_MSG(has_sampler_, "MeasuredBrdf::BuildSampler was not called");
  if (wo.z() <= 0.0f || wi.z() <= 0.0f) return 0.0f;
  int lo;
  float t;
  Nodes(wo.z(), &lo, &t);
  const float phi = RelativePhi(wo, wi);
  float pdf = 0.0f;
  if (t < 1.0f) pdf += (1.0f - t) * NodePdf(lo, wi.z(), phi);
  if (t > 0.0f) pdf += t * NodePdf(lo + 1, wi.z(), phi);
  return pdf;
}

}  // namespace flawforge::render
