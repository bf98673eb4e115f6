// Sampling routines of the render core, each with the pdf it draws from.
//
// All take uniform numbers in [0, 1)^n (from the caller's sampler, so that
// stratification and counter-based RNG streams stay the caller's choice) and
// return directions in the local frame of math.h (z up). Pdfs are with respect
// to solid angle. Each routine here has a χ² test in sampling_test.cc.
#pragma once

#include <cmath>
#include <vector>

#include "flawforge/render/math.h"

namespace flawforge {
class Rng;
}  // namespace flawforge

namespace flawforge::render {

// A point on the unit disk, area-uniform, by Shirley & Chiu's concentric map
// (keeps strata compact, unlike the polar map).
inline Vec2f SampleUniformDiskConcentric(const Vec2f& u) {
  const float ox = 2.0f * u.x() - 1.0f;
  const float oy = 2.0f * u.y() - 1.0f;
  if (ox == 0.0f && oy == 0.0f) return Vec2f(0.0f, 0.0f);
  float r, theta;
  if (std::abs(ox) > std::abs(oy)) {
    r = ox;
    theta = (kPi / 4.0f) * (oy / ox);
  } else {
    r = oy;
    theta = kPi / 2.0f - (kPi / 4.0f) * (ox / oy);
  }
  return Vec2f(r * std::cos(theta), r * std::sin(theta));
}

// A direction on the upper hemisphere with pdf cosθ/π (Malley's method).
inline Vec3f SampleCosineHemisphere(const Vec2f& u) {
  const Vec2f d = SampleUniformDiskConcentric(u);
  return Vec3f(d.x(), d.y(), SafeSqrt(1.0f - d.squaredNorm()));
}
// Pdf of SampleCosineHemisphere for a direction with the given cosθ.
inline float CosineHemispherePdf(float cos_theta) { return std::max(cos_theta, 0.0f) * kInvPi; }

// A direction uniform on the unit sphere.
inline Vec3f SampleUniformSphere(const Vec2f& u) {
  const float z = 1.0f - 2.0f * u.x();
  return SphericalDirection(SafeSqrt(1.0f - z * z), z, 2.0f * kPi * u.y());
}
// Pdf of SampleUniformSphere: 1 / 4π.
inline float UniformSpherePdf() { return kInv4Pi; }

// A direction uniform on the upper hemisphere (z ≥ 0).
inline Vec3f SampleUniformHemisphere(const Vec2f& u) {
  const float z = u.x();
  return SphericalDirection(SafeSqrt(1.0f - z * z), z, 2.0f * kPi * u.y());
}
// Pdf of SampleUniformHemisphere: 1 / 2π.
inline float UniformHemispherePdf() { return kInv2Pi; }

// A direction uniform in the cone around +z with cosθ ≥ cos_theta_max
// (the solid angle of a spherical light, a sun disk).
inline Vec3f SampleUniformCone(const Vec2f& u, float cos_theta_max) {
  const float z = (1.0f - u.x()) + u.x() * cos_theta_max;
  return SphericalDirection(SafeSqrt(1.0f - z * z), z, 2.0f * kPi * u.y());
}
// Pdf of SampleUniformCone inside the cone (0 outside is the caller's test).
inline float UniformConePdf(float cos_theta_max) {
  return 1.0f / (2.0f * kPi * (1.0f - cos_theta_max));
}

// The Trowbridge-Reitz (GGX) microfacet distribution with roughness αx along
// the local x axis and αy along y. Isotropic when αx == αy. Masking is Smith's
// with the height-correlated G2 (Heitz 2014), which is what Cycles and pbrt-v4
// use; sampling draws the distribution of normals visible from a direction
// (Heitz 2018), whose pdf cancels most of the f·cos/pdf weight.
struct GgxDistribution {
  // Roughness along x and y; clamped below by the constructor so that the
  // lobe stays representable in float (α = 1e-4 is already mirror-like).
  float alpha_x = 0.25f;
  float alpha_y = 0.25f;

  GgxDistribution() = default;
  // A distribution with the given α (not the artist roughness; see bsdf.h).
  GgxDistribution(float ax, float ay)
      : alpha_x(std::max(ax, kMinAlpha)), alpha_y(std::max(ay, kMinAlpha)) {}

  // The smallest α kept; below it D overflows float near the peak.
  static constexpr float kMinAlpha = 1e-4f;
  // The anisotropy axes are the local x, y axes turned by this angle about z
  // (Blender's "Anisotropic Rotation"); (1, 0) is unrotated.
  float cos_rotation = 1.0f;
  float sin_rotation = 0.0f;

  // Turns the anisotropy axes by `turns` · 2π about the normal.
  void SetRotation(float turns) {
    cos_rotation = std::cos(2.0f * kPi * turns);
    sin_rotation = std::sin(2.0f * kPi * turns);
  }
  // Local frame -> frame aligned with the anisotropy axes, and back.
  Vec3f ToAligned(const Vec3f& w) const {
    return Vec3f(cos_rotation * w.x() + sin_rotation * w.y(),
                 -sin_rotation * w.x() + cos_rotation * w.y(), w.z());
  }
  Vec3f FromAligned(const Vec3f& w) const {
    return Vec3f(cos_rotation * w.x() - sin_rotation * w.y(),
                 sin_rotation * w.x() + cos_rotation * w.y(), w.z());
  }

  // D(wm): the density of microfacet normals per unit projected area.
  float D(const Vec3f& wm_local) const {
    if (wm_local.z() <= 0.0f) return 0.0f;
    const Vec3f wm = ToAligned(wm_local);
    const float e = Sqr(wm.x() / alpha_x) + Sqr(wm.y() / alpha_y) + Sqr(wm.z());
    return 1.0f / (kPi * alpha_x * alpha_y * e * e);
  }
  // Smith's Λ(w) for this distribution.
  float Lambda(const Vec3f& w_local) const {
    const Vec3f w = ToAligned(w_local);
    const float z2 = Cos2Theta(w);
    if (z2 == 0.0f) return 1e30f;  // grazing: fully masked
    const float a2_tan2 = (Sqr(w.x() * alpha_x) + Sqr(w.y() * alpha_y)) / z2;
    return 0.5f * (std::sqrt(1.0f + a2_tan2) - 1.0f);
  }
  // Smith's masking G1(w).
  float G1(const Vec3f& w) const { return 1.0f / (1.0f + Lambda(w)); }
  // Height-correlated masking-shadowing G2(wo, wi).
  float G(const Vec3f& wo, const Vec3f& wi) const {
    return 1.0f / (1.0f + Lambda(wo) + Lambda(wi));
  }
  // Pdf of SampleVisibleNormal: D_w(wm) = G1(w) max(0, w·wm) D(wm) / cosθ_w,
  // a density over microfacet normals wm (w in the upper hemisphere).
  float VisibleNormalPdf(const Vec3f& w, const Vec3f& wm) const {
    const float cos_o = CosTheta(w);
    if (cos_o <= 0.0f) return 0.0f;
    return G1(w) * std::max(0.0f, w.dot(wm)) * D(wm) / cos_o;
  }
  // A microfacet normal drawn from D_w (w with w.z > 0): stretch the view to
  // the α = 1 configuration, sample the projected hemisphere there, unstretch.
  Vec3f SampleVisibleNormal(const Vec3f& w_local, const Vec2f& u) const {
    const Vec3f w = ToAligned(w_local);
    Vec3f wh = Vec3f(alpha_x * w.x(), alpha_y * w.y(), w.z()).normalized();
    if (wh.z() < 0.0f) wh = -wh;
    const float len2 = wh.x() * wh.x() + wh.y() * wh.y();
    const Vec3f t1 =
        len2 > 1e-14f ? Vec3f(-wh.y(), wh.x(), 0.0f) / std::sqrt(len2) : Vec3f(1.0f, 0.0f, 0.0f);
    const Vec3f t2 = wh.cross(t1);
    const float r = std::sqrt(u.x());
    const float phi = 2.0f * kPi * u.y();
    const float p1 = r * std::cos(phi);
    float p2 = r * std::sin(phi);
    // Warp the disk so that the half hidden by the projected hemisphere's
    // horizon is squeezed onto the visible half.
    const float s = 0.5f * (1.0f + wh.z());
    p2 = (1.0f - s) * SafeSqrt(1.0f - p1 * p1) + s * p2;
    const Vec3f nh = p1 * t1 + p2 * t2 + SafeSqrt(1.0f - p1 * p1 - p2 * p2) * wh;
    return FromAligned(
        Vec3f(alpha_x * nh.x(), alpha_y * nh.y(), std::max(1e-6f, nh.z())).normalized());
  }
  // Pdf (solid angle) of wi = Reflect(wo, wm) with wm ~ D_wo: D_wo(wm) / 4|wo·wm|.
  float ReflectionPdf(const Vec3f& wo, const Vec3f& wi) const {
    Vec3f wm = wo + wi;
    const float len = wm.norm();
    if (!(len > 0.0f)) return 0.0f;
    wm /= len;
    if (wm.z() < 0.0f) wm = -wm;
    const float dot = wo.dot(wm);
    if (dot <= 0.0f) return 0.0f;
    return VisibleNormalPdf(wo, wm) / (4.0f * dot);
  }
  // Whether the lobe is so narrow that sampling, not evaluation, must carry it.
  bool EffectivelySmooth() const { return std::max(alpha_x, alpha_y) < 1e-3f; }
};

// The (i % nx, i / nx)-th cell of an nx × ny grid on [0, 1)², jittered by `jitter`
// (each in [0, 1); 0.5 gives the cell centre).
inline Vec2f StratifiedSample2D(int i, int nx, int ny, const Vec2f& jitter) {
  const int ix = i % nx;
  const int iy = i / nx;
  return Vec2f(
      std::min((static_cast<float>(ix) + jitter.x()) / static_cast<float>(nx), kOneMinusEpsilon),
      std::min((static_cast<float>(iy) + jitter.y()) / static_cast<float>(ny), kOneMinusEpsilon));
}

// nx·ny jittered stratified samples on [0, 1)², one per cell, row-major, drawn
// from `rng` (or cell centres when `rng` is null).
std::vector<Vec2f> StratifiedSamples2D(int nx, int ny, Rng* rng);

// Index of the bucket of `u` ∈ [0, 1) among weights proportional to `weights`
// (need not sum to 1; all ≥ 0, sum > 0), and `u` remapped to [0, 1) within
// that bucket so that it can be reused for the next decision.
int SampleDiscrete(const float* weights, int n, float u, float* u_remapped);

}  // namespace flawforge::render
