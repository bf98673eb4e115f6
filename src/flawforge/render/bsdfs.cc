// The BSDF kinds of bsdf.h and the shared Fresnel terms (the Material
// description, its parser and MakeBsdf: material.cc).
#include <algorithm>
#include <array>
#include <cmath>
#include <cstring>
#include <string>
#if defined(__x86_64__)
#include <immintrin.h>
#endif

#include "flawforge/recipe/dict.h"
#include "flawforge/render/analytic_bsdfs.h"
#include "flawforge/render/bsdf.h"
#include "flawforge/render/bsdf_lanes.h"
#include "flawforge/render/measured_brdf.h"
#include "flawforge/util/error.h"

namespace flawforge::render {

// ---------------------------------------------------------------- Fresnel ----

float FresnelDielectric(float cos_i, float eta) {
  cos_i = std::clamp(cos_i, 0.0f, 1.0f);
  const float sin2_t = (1.0f - cos_i * cos_i) / (eta * eta);
  if (sin2_t >= 1.0f) return 1.0f;  // total internal reflection
  const float cos_t = SafeSqrt(1.0f - sin2_t);
  const float r_s = (cos_i - eta * cos_t) / (cos_i + eta * cos_t);
  const float r_p = (eta * cos_i - cos_t) / (eta * cos_i + cos_t);
  return 0.5f * (r_s * r_s + r_p * r_p);
}

Rgb FresnelConductor(float cos_i, const Rgb& eta, const Rgb& k) {
  const float c = std::clamp(cos_i, 0.0f, 1.0f);
  const float c2 = c * c;
  const float s2 = 1.0f - c2;
  Rgb out;
  for (int ch = 0; ch < 3; ++ch) {
    // |n̂² - sin²θ| = a² + b² with a the real part of sqrt(n̂² - sin²θ).
    const float t0 = eta[ch] * eta[ch] - k[ch] * k[ch] - s2;
    const float a2_plus_b2 = std::sqrt(t0 * t0 + 4.0f * eta[ch] * eta[ch] * k[ch] * k[ch]);
    const float a = SafeSqrt(0.5f * (a2_plus_b2 + t0));
    const float t1 = a2_plus_b2 + c2;
    const float t2 = 2.0f * c * a;
    const float r_s = (t1 - t2) / (t1 + t2);
    const float t3 = c2 * a2_plus_b2 + s2 * s2;
    const float t4 = t2 * s2;
    const float r_p = r_s * (t3 - t4) / (t3 + t4);
    out[ch] = 0.5f * (r_s + r_p);
  }
  return out;
}

// The dip b of F82-tint: F = Schlick(f0) − b · μ(1 − μ)^6, clamped to [0, 1].
Rgb F82TintDip(const Rgb& f0, const Rgb& f82) {
  // Schlick at μ̄ = 1/7 (θ ≈ 82°), where the tint is pinned.
  constexpr float kM = 6.0f / 7.0f;
  const float m5_bar = (kM * kM) * (kM * kM) * kM;
  const Rgb schlick_bar = f0 + (Rgb::Constant(1.0f) - f0) * m5_bar;
  // b · μ(1-μ)^6 subtracts (1 - f82) of Schlick at μ̄; 1/(μ̄(1-μ̄)^6) = 7^7/6^6.
  constexpr float kInvBasis = 823543.0f / 46656.0f;
  return schlick_bar * (Rgb::Constant(1.0f) - f82) * kInvBasis;
}

Rgb FresnelF82Tint(float cos_i, const Rgb& f0, const Rgb& f82) {
  const float mu = std::clamp(cos_i, 0.0f, 1.0f);
  const float m = 1.0f - mu;
  const float m5 = (m * m) * (m * m) * m;
  const Rgb schlick = f0 + (Rgb::Constant(1.0f) - f0) * m5;
  const Rgb b = F82TintDip(f0, f82);
  const float m6 = m5 * m;
  return (schlick - b * (mu * m6)).cwiseMax(0.0f).cwiseMin(1.0f);
}

float F0FromIor(float ior) { return Sqr((ior - 1.0f) / (ior + 1.0f)); }

float IorFromF0(float f0) {
  const float s = std::sqrt(std::clamp(f0, 0.0f, 0.9999f));
  return (1.0f + s) / (1.0f - s);
}

GgxDistribution GgxFromRoughness(float roughness, float anisotropic) {
  const float alpha = Sqr(std::clamp(roughness, 0.0f, 1.0f));
  const float aspect = std::sqrt(1.0f - 0.9f * std::clamp(anisotropic, 0.0f, 1.0f));
  return GgxDistribution(alpha / aspect, alpha * aspect);
}

// ------------------------------------------------------ dielectric albedo ----

namespace {

// E(μ, α, t) of a GGX dielectric reflection lobe, t = (η - 1)/(η + 1) = √F0.
// The integrand F·G2/G1 under VNDF sampling is smooth, so a fixed midpoint
// grid in the sample square converges fast and is deterministic.
class DielectricAlbedoTable {
 public:
  static constexpr int kMu = 32, kRough = 16, kT = 16, kGrid = 12;
  static constexpr float kTMax = 0.9f;  // η ≈ 19: beyond any real dielectric

  DielectricAlbedoTable() {
    for (int it = 0; it < kT; ++it) {
      const float t = kTMax * static_cast<float>(it) / (kT - 1);
      const float eta = (1.0f + t) / (1.0f - t);
      for (int ir = 0; ir < kRough; ++ir) {
        const float r = static_cast<float>(ir) / (kRough - 1);
        const GgxDistribution ggx(r * r, r * r);
        for (int im = 0; im < kMu; ++im) {
          // μ = 0 exactly is a limit the integrand cannot be sampled at.
          const float mu = std::max(static_cast<float>(im) / (kMu - 1), 0.005f);
          const Vec3f wo(SafeSqrt(1.0f - mu * mu), 0.0f, mu);
          double sum = 0.0;
          for (int i = 0; i < kGrid * kGrid; ++i) {
            const Vec2f u = StratifiedSample2D(i, kGrid, kGrid, Vec2f(0.5f, 0.5f));
            const Vec3f wm = ggx.SampleVisibleNormal(wo, u);
            const Vec3f wi = Reflect(wo, wm);
            if (wi.z() <= 0.0f) continue;
            sum += FresnelDielectric(wo.dot(wm), eta) * ggx.G(wo, wi) / ggx.G1(wo);
          }
          values_[Index(im, ir, it)] = static_cast<float>(sum / (kGrid * kGrid));
        }
      }
    }
  }

  float Lookup(float mu, float alpha, float eta) const {
    const float t = (eta - 1.0f) / (eta + 1.0f);
    float x[3] = {std::clamp(mu, 0.0f, 1.0f) * (kMu - 1),
                  std::clamp(std::sqrt(std::max(alpha, 0.0f)), 0.0f, 1.0f) * (kRough - 1),
                  std::clamp(t / kTMax, 0.0f, 1.0f) * (kT - 1)};
    const int n[3] = {kMu, kRough, kT};
    int i0[3];
    float w[3];
    for (int d = 0; d < 3; ++d) {
      i0[d] = std::min(static_cast<int>(x[d]), n[d] - 2);
      w[d] = x[d] - static_cast<float>(i0[d]);
    }
    float v = 0.0f;
    for (int c = 0; c < 8; ++c) {
      const int dm = c & 1, dr = (c >> 1) & 1, dt = (c >> 2) & 1;
      const float weight = (dm ? w[0] : 1 - w[0]) * (dr ? w[1] : 1 - w[1]) * (dt ? w[2] : 1 - w[2]);
      v += weight * values_[Index(i0[0] + dm, i0[1] + dr, i0[2] + dt)];
    }
    return v;
  }

 private:
  static int Index(int im, int ir, int it) { return (it * kRough + ir) * kMu + im; }
  std::array<float, static_cast<size_t>(kMu) * kRough * kT> values_{};
};

}  // namespace

float DielectricAlbedo(float cos_o, float alpha, float eta) {
  // A function-local static is built once, thread-safely, on first use.
  static const DielectricAlbedoTable* const table = new DielectricAlbedoTable();
  if (eta <= 1.0f) return 0.0f;
  return table->Lookup(cos_o, alpha, eta);
}

namespace {

// The microfacet term D·G/(4 cosθo cosθi) shared by all GGX lobes, and wm.
float MicrofacetTerm(const GgxDistribution& ggx, const Vec3f& wo, const Vec3f& wi,
                     const Vec3f& wm) {
  return ggx.D(wm) * ggx.G(wo, wi) / (4.0f * wo.z() * wi.z());
}

// The half vector of two upper-hemisphere directions, or false if degenerate.
bool HalfVector(const Vec3f& wo, const Vec3f& wi, Vec3f* wm) {
  const Vec3f h = wo + wi;
  const float len = h.norm();
  if (!(len > 1e-7f)) return false;
  *wm = h / len;
  return true;
}

bool BothAbove(const Vec3f& wo, const Vec3f& wi) { return wo.z() > 0.0f && wi.z() > 0.0f; }

// A GGX reflection sample: wi = reflect(wo, wm), wm ~ D_wo. False below the horizon.
bool SampleGgxReflection(const GgxDistribution& ggx, const Vec3f& wo, const Vec2f& u, Vec3f* wi) {
  const Vec3f wm = ggx.SampleVisibleNormal(wo, u);
  *wi = Reflect(wo, wm);
  if (wi->z() <= 0.0f) return false;
  wi->normalize();
  return true;
}

}  // namespace

// ----------------------------------------------------------------- Lambert ----

Rgb LambertBsdf::Eval(const Vec3f& wo, const Vec3f& wi) const {
  if (!BothAbove(wo, wi)) return Rgb::Zero();
  return albedo * kInvPi;
}

BsdfSample LambertBsdf::Sample(const Vec3f& wo, const Vec2f& u2, float /*uc*/) const {
  BsdfSample s;
  if (wo.z() <= 0.0f) return s;
  s.wi = SampleCosineHemisphere(u2);
  s.pdf = CosineHemispherePdf(s.wi.z());
  if (!(s.pdf > 0.0f)) return BsdfSample{};
  s.f = albedo * kInvPi;
  s.flags = Flags();
  return s;
}

float LambertBsdf::Pdf(const Vec3f& wo, const Vec3f& wi) const {
  if (!BothAbove(wo, wi)) return 0.0f;
  return CosineHemispherePdf(wi.z());
}

// --------------------------------------------------------------- Conductor ----

Rgb ConductorBsdf::Fresnel(float cos_i) const {
  return fresnel == FresnelModel::kComplexIor ? FresnelConductor(cos_i, eta, k)
                                              : FresnelF82Tint(cos_i, f0, f82);
}

Rgb ConductorBsdf::Eval(const Vec3f& wo, const Vec3f& wi) const {
  Vec3f wm;
  if (!BothAbove(wo, wi) || !HalfVector(wo, wi, &wm)) return Rgb::Zero();
  return Fresnel(wo.dot(wm)) * MicrofacetTerm(ggx, wo, wi, wm);
}

BsdfSample ConductorBsdf::Sample(const Vec3f& wo, const Vec2f& u2, float /*uc*/) const {
  BsdfSample s;
  if (wo.z() <= 0.0f || !SampleGgxReflection(ggx, wo, u2, &s.wi)) return s;
  s.pdf = Pdf(wo, s.wi);
  if (!(s.pdf > 0.0f)) return BsdfSample{};
  s.f = Eval(wo, s.wi);
  s.flags = Flags();
  return s;
}

float ConductorBsdf::Pdf(const Vec3f& wo, const Vec3f& wi) const {
  if (!BothAbove(wo, wi)) return 0.0f;
  return ggx.ReflectionPdf(wo, wi);
}

// -------------------------------------------------------------- Principled ----

namespace {
float IsotropicAlpha(const GgxDistribution& g) { return std::sqrt(g.alpha_x * g.alpha_y); }
}  // namespace

namespace {

// The lobe weights of ComputeLobes (not the selection probabilities, which
// Eval does not need), and the two directional albedos they used.
PrincipledBsdf::Lobes LobeWeights(const PrincipledBsdf& b, float cos_o, float* coat_albedo_out,
                                  float* spec_albedo_out) {
  const float metallic = b.metallic, coat_weight = b.coat_weight, coat_eta = b.coat_eta;
  const Rgb& coat_tint = b.coat_tint;
  PrincipledBsdf::Lobes l;
  Rgb base_weight = Rgb::Constant(1.0f);
  float coat_albedo = 0.0f;
  if (coat_weight > 0.0f) {
    coat_albedo = coat_weight * DielectricAlbedo(cos_o, IsotropicAlpha(b.coat_ggx), coat_eta);
    l.coat = Rgb::Constant(coat_weight);
    base_weight *= 1.0f - coat_albedo;
    if ((coat_tint < 1.0f).any()) {
      // Light crosses the tinted coat along the refracted direction; Cycles
      // applies tint^(weight / cosθt) for the view direction only.
      const float cos_t = SafeSqrt(1.0f - (1.0f - cos_o * cos_o) / (coat_eta * coat_eta));
      const float depth = coat_weight / std::max(cos_t, 1e-4f);
      base_weight *= coat_tint.max(1e-6f).pow(depth);
    }
  }
  l.metal = base_weight * metallic;
  const float dielectric = 1.0f - metallic;
  const float spec_albedo =
      dielectric > 0.0f ? DielectricAlbedo(cos_o, IsotropicAlpha(b.ggx), b.specular_eta) : 0.0f;
  l.spec = base_weight * dielectric * b.specular_tint;
  l.diffuse = base_weight * dielectric * (Rgb::Constant(1.0f) - spec_albedo * b.specular_tint) *
              b.base_color;
  *coat_albedo_out = coat_albedo;
  *spec_albedo_out = spec_albedo;
  return l;
}

}  // namespace

PrincipledBsdf::Lobes PrincipledBsdf::ComputeLobes(const Vec3f& wo) const {
  const float cos_o = std::clamp(wo.z(), 0.0f, 1.0f);
  float coat_albedo = 0.0f, spec_albedo = 0.0f;
  Lobes l = LobeWeights(*this, cos_o, &coat_albedo, &spec_albedo);
  // Choose lobes in proportion to their expected contribution for this wo.
  l.p[0] = coat_albedo;
  l.p[1] =
      metallic > 0.0f ? Average(l.metal * FresnelF82Tint(cos_o, base_color, specular_tint)) : 0.0f;
  l.p[2] = spec_albedo * Average(l.spec);
  l.p[3] = Average(l.diffuse);
  float sum = l.p[0] + l.p[1] + l.p[2] + l.p[3];
  if (!(sum > 0.0f)) {
    // A black material: any valid pdf will do.
    l.p[3] = 1.0f;
    sum = 1.0f;
  }
  for (float& p : l.p) p /= sum;
  return l;
}

Rgb PrincipledBsdf::Eval(const Vec3f& wo, const Vec3f& wi) const {
  Vec3f wm;
  if (!BothAbove(wo, wi) || !HalfVector(wo, wi, &wm)) return Rgb::Zero();
  const float cos_h = wo.dot(wm);
  const float mf = MicrofacetTerm(ggx, wo, wi, wm);
  // A bare metal (the usual inspected part): one lobe of weight 1, the same
  // value as the general sum below without its zero terms.
  if (metallic >= 1.0f && coat_weight <= 0.0f) {
    return FresnelF82Tint(cos_h, base_color, specular_tint) * mf;
  }
  float coat_albedo = 0.0f, spec_albedo = 0.0f;
  const Lobes l = LobeWeights(*this, std::clamp(wo.z(), 0.0f, 1.0f), &coat_albedo, &spec_albedo);
  Rgb f = l.diffuse * kInvPi;
  if (coat_weight > 0.0f) {
    f += l.coat * (FresnelDielectric(cos_h, coat_eta) * MicrofacetTerm(coat_ggx, wo, wi, wm));
  }
  if (metallic > 0.0f) f += l.metal * FresnelF82Tint(cos_h, base_color, specular_tint) * mf;
  if (metallic < 1.0f) f += l.spec * (FresnelDielectric(cos_h, specular_eta) * mf);
  return f;
}

float PrincipledBsdf::Pdf(const Vec3f& wo, const Vec3f& wi) const {
  if (!BothAbove(wo, wi)) return 0.0f;
  const Lobes l = ComputeLobes(wo);
  float pdf = l.p[3] * CosineHemispherePdf(wi.z());
  if (l.p[0] > 0.0f) pdf += l.p[0] * coat_ggx.ReflectionPdf(wo, wi);
  if (l.p[1] + l.p[2] > 0.0f) pdf += (l.p[1] + l.p[2]) * ggx.ReflectionPdf(wo, wi);
  return pdf;
}

BsdfSample PrincipledBsdf::Sample(const Vec3f& wo, const Vec2f& u2, float uc) const {
  BsdfSample s;
  if (wo.z() <= 0.0f) return s;
  const Lobes l = ComputeLobes(wo);
  const int lobe = SampleDiscrete(l.p, 4, uc, nullptr);
  bool ok = true;
  if (lobe == 0) {
    ok = SampleGgxReflection(coat_ggx, wo, u2, &s.wi);
  } else if (lobe == 3) {
    s.wi = SampleCosineHemisphere(u2);
  } else {
    ok = SampleGgxReflection(ggx, wo, u2, &s.wi);
  }
  if (!ok) return BsdfSample{};
  s.pdf = Pdf(wo, s.wi);
  if (!(s.pdf > 0.0f)) return BsdfSample{};
  s.f = Eval(wo, s.wi);
  s.flags = kBsdfReflection |
            (lobe == 3 ? kBsdfDiffuse
                       : ((lobe == 0 ? coat_ggx : ggx).EffectivelySmooth() ? kBsdfSpecular
                                                                           : kBsdfGlossy));
  return s;
}

uint32_t PrincipledBsdf::Flags() const {
  uint32_t flags = kBsdfReflection | kBsdfGlossy;
  if (metallic < 1.0f) flags |= kBsdfDiffuse;
  return flags;
}

// -------------------------------------------------------------------- Bsdf ----

Rgb Bsdf::Eval(const Vec3f& wo, const Vec3f& wi) const {
  return std::visit([&](const auto& b) { return b.Eval(wo, wi); }, impl_);
}

namespace {

using lanes::GgxF82Lobe;

#if defined(__x86_64__)
using lanes::Broadcast;
using lanes::F8;
using lanes::GgxF82Lanes;
using lanes::I8;
using lanes::Lambda;

// f[i] for wi[i], i in [0, 8), all with p.wo.
FF_CLONES_AVX2 void EvalGgxF82x8(const GgxF82Lobe& p, const Vec3f* wi, Rgb* f) {
  F8 x, y, z;
  for (int i = 0; i < 8; ++i) {
    x[i] = wi[i].x();
    y[i] = wi[i].y();
    z[i] = wi[i].z();
  }
  F8 rgb[3];
  GgxF82Lanes(p, Broadcast<F8>(p.wo.x()), Broadcast<F8>(p.wo.y()), Broadcast<F8>(p.wo.z()),
              Broadcast<F8>(p.lambda_o), x, y, z, rgb);
  for (int i = 0; i < 8; ++i) f[i] = Rgb(rgb[0][i], rgb[1][i], rgb[2][i]);
}

// f[i] for the pair (wo[i], wi[i]), i in [0, 8) (p.wo unused); lanes with
// wo.z ≤ 0 give 0, as Eval.
FF_CLONES_AVX2 void EvalGgxF82Pairs8(const GgxF82Lobe& p, const Vec3f* wo, const Vec3f* wi,
                                     Rgb* f) {
  F8 ox, oy, oz, x, y, z;
  for (int i = 0; i < 8; ++i) {
    ox[i] = wo[i].x();
    oy[i] = wo[i].y();
    oz[i] = wo[i].z();
    x[i] = wi[i].x();
    y[i] = wi[i].y();
    z[i] = wi[i].z();
  }
  const F8 zero = Broadcast<F8>(0.0f);
  const I8 wo_up = oz > zero;
  // Λ(wo) of the lanes above the horizon (the others' value is discarded).
  const F8 lambda_o = Lambda(p.ggx, ox, oy, wo_up ? oz : Broadcast<F8>(1.0f));
  F8 rgb[3];
  GgxF82Lanes(p, ox, oy, oz, lambda_o, x, y, z, rgb);
  for (int ch = 0; ch < 3; ++ch) rgb[ch] = wo_up ? rgb[ch] : zero;
  for (int i = 0; i < 8; ++i) f[i] = Rgb(rgb[0][i], rgb[1][i], rgb[2][i]);
}
#else
void EvalGgxF82x8(const GgxF82Lobe& p, const Vec3f* wi, Rgb* f) {
  ConductorBsdf c;
  c.ggx = p.ggx;
  c.fresnel = ConductorBsdf::FresnelModel::kF82Tint;
  c.f0 = p.f0;
  c.f82 = p.f82;
  for (int i = 0; i < 8; ++i) f[i] = c.Eval(p.wo, wi[i]);
}
void EvalGgxF82Pairs8(const GgxF82Lobe& p, const Vec3f* wo, const Vec3f* wi, Rgb* f) {
  ConductorBsdf c;
  c.ggx = p.ggx;
  c.fresnel = ConductorBsdf::FresnelModel::kF82Tint;
  c.f0 = p.f0;
  c.f82 = p.f82;
  for (int i = 0; i < 8; ++i) f[i] = wo[i].z() > 0.0f ? c.Eval(wo[i], wi[i]) : Rgb::Zero();
}
#endif

// EvalGgxF82x8 over n wi, 8 at a time (the last group padded).
void EvalGgxF82Many(const GgxF82Lobe& p, const Vec3f* wi, int n, Rgb* f) {
  for (int i0 = 0; i0 < n; i0 += 8) {
    const int m = std::min(8, n - i0);
    if (m == 8) {
      EvalGgxF82x8(p, wi + i0, f + i0);
      continue;
    }
    Vec3f w[8];
    Rgb v[8];
    for (int i = 0; i < 8; ++i) w[i] = i < m ? wi[i0 + i] : Vec3f::UnitZ();
    EvalGgxF82x8(p, w, v);
    for (int i = 0; i < m; ++i) f[i0 + i] = v[i];
  }
}

// PrincipledBsdf::Eval for many wi: the lobe weights and Smith's Λ(wo) once,
// then per wi the same operations in the same order (bit-identical values).
void PrincipledEvalMany(const PrincipledBsdf& b, const Vec3f& wo, const Vec3f* wi, int n, Rgb* f) {
  if (!(wo.z() > 0.0f)) {
    for (int i = 0; i < n; ++i) f[i] = Rgb::Zero();
    return;
  }
  if (b.metallic >= 1.0f && b.coat_weight <= 0.0f) {
    // A bare metal: Eval's single F82-tint lobe.
    EvalGgxF82Many(GgxF82Lobe(wo, b.ggx, b.base_color, b.specular_tint), wi, n, f);
    return;
  }
  float coat_albedo = 0.0f, spec_albedo = 0.0f;
  const PrincipledBsdf::Lobes l =
      LobeWeights(b, std::clamp(wo.z(), 0.0f, 1.0f), &coat_albedo, &spec_albedo);
  const float lambda_o = b.ggx.Lambda(wo);
  const float coat_lambda_o = b.coat_weight > 0.0f ? b.coat_ggx.Lambda(wo) : 0.0f;
  for (int i = 0; i < n; ++i) {
    Vec3f wm;
    if (!(wi[i].z() > 0.0f) || !HalfVector(wo, wi[i], &wm)) {
      f[i] = Rgb::Zero();
      continue;
    }
    const float cos_h = wo.dot(wm);
    // MicrofacetTerm with G = 1 / (1 + Λ(wo) + Λ(wi)).
    const float mf = b.ggx.D(wm) * (1.0f / (1.0f + lambda_o + b.ggx.Lambda(wi[i]))) /
                     (4.0f * wo.z() * wi[i].z());
    Rgb v = l.diffuse * kInvPi;
    if (b.coat_weight > 0.0f) {
      const float coat_mf = b.coat_ggx.D(wm) *
                            (1.0f / (1.0f + coat_lambda_o + b.coat_ggx.Lambda(wi[i]))) /
                            (4.0f * wo.z() * wi[i].z());
      v += l.coat * (FresnelDielectric(cos_h, b.coat_eta) * coat_mf);
    }
    if (b.metallic > 0.0f) v += l.metal * FresnelF82Tint(cos_h, b.base_color, b.specular_tint) * mf;
    if (b.metallic < 1.0f) v += l.spec * (FresnelDielectric(cos_h, b.specular_eta) * mf);
    f[i] = v;
  }
}

}  // namespace

bool Bsdf::F82Lobe(GgxDistribution* ggx, Rgb* f0, Rgb* f82) const {
  const auto set = [&](const GgxDistribution& g, const Rgb& a, const Rgb& b) {
    if (ggx != nullptr) *ggx = g;
    if (f0 != nullptr) *f0 = a;
    if (f82 != nullptr) *f82 = b;
    return true;
  };
  if (const auto* p = std::get_if<PrincipledBsdf>(&impl_);
      p != nullptr && p->metallic >= 1.0f && p->coat_weight <= 0.0f) {
    return set(p->ggx, p->base_color, p->specular_tint);
  }
  if (const auto* c = std::get_if<ConductorBsdf>(&impl_);
      c != nullptr && c->fresnel == ConductorBsdf::FresnelModel::kF82Tint) {
    return set(c->ggx, c->f0, c->f82);
  }
  return false;
}

void Bsdf::EvalPairs(const Vec3f* wo, const Vec3f* wi, int n, Rgb* f) const {
  // The single F82-tint lobe of a bare metal or an f0/f82 conductor, 8 pairs at once.
  GgxDistribution ggx;
  Rgb f0, f82;
  if (!F82Lobe(&ggx, &f0, &f82)) {
    std::visit(
        [&](const auto& b) {
          for (int i = 0; i < n; ++i) f[i] = b.Eval(wo[i], wi[i]);
        },
        impl_);
    return;
  }
  const GgxF82Lobe lobe(Vec3f::UnitZ(), ggx, f0, f82);
  for (int i0 = 0; i0 < n; i0 += 8) {
    const int m = std::min(8, n - i0);
    if (m == 8) {
      EvalGgxF82Pairs8(lobe, wo + i0, wi + i0, f + i0);
      continue;
    }
    Vec3f o[8], w[8];
    Rgb v[8];
    for (int i = 0; i < 8; ++i) {
      o[i] = i < m ? wo[i0 + i] : Vec3f::UnitZ();
      w[i] = i < m ? wi[i0 + i] : Vec3f::UnitZ();
    }
    EvalGgxF82Pairs8(lobe, o, w, v);
    for (int i = 0; i < m; ++i) f[i0 + i] = v[i];
  }
}

void Bsdf::EvalMany(const Vec3f& wo, const Vec3f* wi, int n, Rgb* f) const {
  if (const auto* p = std::get_if<PrincipledBsdf>(&impl_)) {
    PrincipledEvalMany(*p, wo, wi, n, f);
    return;
  }
  if (const auto* c = std::get_if<ConductorBsdf>(&impl_);
      c != nullptr && c->fresnel == ConductorBsdf::FresnelModel::kF82Tint && wo.z() > 0.0f) {
    EvalGgxF82Many(GgxF82Lobe(wo, c->ggx, c->f0, c->f82), wi, n, f);
    return;
  }
  std::visit(
      [&](const auto& b) {
        for (int i = 0; i < n; ++i) f[i] = b.Eval(wo, wi[i]);
      },
      impl_);
}

BsdfSample Bsdf::Sample(const Vec3f& wo, const Vec2f& u2, float uc) const {
  return std::visit([&](const auto& b) { return b.Sample(wo, u2, uc); }, impl_);
}

float Bsdf::Pdf(const Vec3f& wo, const Vec3f& wi) const {
  return std::visit([&](const auto& b) { return b.Pdf(wo, wi); }, impl_);
}

uint32_t Bsdf::Flags() const {
  return std::visit([](const auto& b) { return b.Flags(); }, impl_);
}

bool Bsdf::IsReciprocal() const {
  if (const auto* p = std::get_if<PrincipledBsdf>(&impl_)) {
    // Cycles' layering weights depend on wo alone.
    return p->metallic >= 1.0f && p->coat_weight <= 0.0f;
  }
  return true;
}

}  // namespace flawforge::render
