// The BSDF kinds of bsdf.h, the shared Fresnel terms, and the material parser.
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

// ---------------------------------------------------------------- Material ----

namespace {

using internal::GetFloat;
using internal::GetRgb;
using internal::InUnit;

struct MetalPreset {
  const char* name;
  Rgb eta, k;
};

// Complex IOR at about 650, 550, 450 nm (linear-RGB primaries), from
// published optical constants (Palik, Rakić).
const MetalPreset* FindMetal(const std::string& name) {
  static const MetalPreset kMetals[] = {
      {"gold", Rgb(0.143f, 0.374f, 1.442f), Rgb(3.983f, 2.385f, 1.603f)},
      {"silver", Rgb(0.155f, 0.117f, 0.138f), Rgb(4.828f, 3.122f, 2.147f)},
      {"copper", Rgb(0.200f, 0.924f, 1.102f), Rgb(3.912f, 2.452f, 2.142f)},
      {"aluminium", Rgb(1.657f, 0.880f, 0.521f), Rgb(9.224f, 6.270f, 4.837f)},
  };
  for (const MetalPreset& m : kMetals) {
    if (name == m.name) return &m;
  }
  return nullptr;
}

// A measured material shades only with its table; one built in code without
// MeasuredBrdf::Load would otherwise dereference null at the first Eval.
void CheckMeasuredTable(const Material& m) {
  if (m.type != MaterialType::kMeasured || m.measured != nullptr) return;
  throw Error("a measured material has no BRDF table",
              m.measured_file.empty() ? "material 'table'" : m.measured_file,
              "give 'table: FILE' (.binary or .csv) in the material, or set Material::measured "
              "from MeasuredBrdf::Load in code")
      .WithField("table");
}

}  // namespace

void Material::Check() const {
  const std::string fix01 = "use a value in [0, 1]";
  const bool has_kd = type == MaterialType::kWard || type == MaterialType::kLafortune;
  FF_CHECK_OPTION(InUnit(base_color),
                  type == MaterialType::kLambert ? "albedo" : (has_kd ? "kd" : "base_color"),
                  "use linear RGB values in [0, 1]");
  FF_CHECK_OPTION(metallic >= 0 && metallic <= 1, "metallic", fix01);
  FF_CHECK_OPTION(roughness >= 0 && roughness <= 1, "roughness", fix01);
  FF_CHECK_OPTION(anisotropic >= 0 && anisotropic <= 1, "anisotropic", fix01);
  FF_CHECK_OPTION(anisotropic_rotation >= 0 && anisotropic_rotation <= 1, "anisotropic_rotation",
                  "give the rotation in turns, [0, 1]");
  FF_CHECK_OPTION((conductor_eta > 0.0f).all(), "eta", "use positive values");
  FF_CHECK_OPTION((conductor_k >= 0.0f).all(), "k", "use values ≥ 0");
  FF_CHECK_OPTION(InUnit(conductor_f0), "f0", "use linear RGB values in [0, 1]");
  FF_CHECK_OPTION(ior >= 1 && ior <= 10, "ior", "use an IOR in [1, 10], e.g. 1.5");
  FF_CHECK_OPTION(specular_ior_level >= 0 && specular_ior_level <= 1, "specular_ior_level",
                  "use [0, 1]; 0.5 keeps the IOR's reflectance");
  FF_CHECK_OPTION(InUnit(specular_tint), "specular_tint", "use linear RGB values in [0, 1]");
  FF_CHECK_OPTION(coat_weight >= 0 && coat_weight <= 1, "coat_weight", fix01);
  FF_CHECK_OPTION(coat_roughness >= 0 && coat_roughness <= 1, "coat_roughness", fix01);
  FF_CHECK_OPTION(coat_ior >= 1 && coat_ior <= 10, "coat_ior", "use an IOR in [1, 10], e.g. 1.5");
  FF_CHECK_OPTION(InUnit(coat_tint), "coat_tint", "use linear RGB values in [0, 1]");
  internal::CheckAnalyticMaterial(*this);
  FF_CHECK_OPTION((measured_tint >= 0.0f).all() && (measured_tint <= 2.0f).all(), "tint",
                  "use linear RGB factors in [0, 2]");
  CheckMeasuredTable(*this);
}

std::vector<MaterialParam> Material::Params() {
  std::vector<MaterialParam> p;
  switch (type) {
    case MaterialType::kLambert:
      p.push_back({"albedo", base_color.data(), 3, 0.0f, 1.0f});
      break;
    case MaterialType::kConductor:
      p.push_back({"roughness", &roughness, 1, 0.0f, 1.0f});
      p.push_back({"anisotropic", &anisotropic, 1, 0.0f, 1.0f});
      p.push_back({"anisotropic_rotation", &anisotropic_rotation, 1, 0.0f, 1.0f});
      if (conductor_use_ior) {
        p.push_back({"eta", conductor_eta.data(), 3, 0.01f, 10.0f});
        p.push_back({"k", conductor_k.data(), 3, 0.0f, 20.0f});
      } else {
        p.push_back({"f0", conductor_f0.data(), 3, 0.0f, 1.0f});
        p.push_back({"f82", specular_tint.data(), 3, 0.0f, 1.0f});
      }
      break;
    case MaterialType::kPrincipled:
      p.push_back({"base_color", base_color.data(), 3, 0.0f, 1.0f});
      p.push_back({"metallic", &metallic, 1, 0.0f, 1.0f});
      p.push_back({"roughness", &roughness, 1, 0.0f, 1.0f});
      p.push_back({"ior", &ior, 1, 1.0f, 10.0f});
      p.push_back({"specular_ior_level", &specular_ior_level, 1, 0.0f, 1.0f});
      p.push_back({"specular_tint", specular_tint.data(), 3, 0.0f, 1.0f});
      p.push_back({"anisotropic", &anisotropic, 1, 0.0f, 1.0f});
      p.push_back({"anisotropic_rotation", &anisotropic_rotation, 1, 0.0f, 1.0f});
      p.push_back({"coat_weight", &coat_weight, 1, 0.0f, 1.0f});
      p.push_back({"coat_roughness", &coat_roughness, 1, 0.0f, 1.0f});
      p.push_back({"coat_ior", &coat_ior, 1, 1.0f, 10.0f});
      p.push_back({"coat_tint", coat_tint.data(), 3, 0.0f, 1.0f});
      break;
    case MaterialType::kWard:
    case MaterialType::kLafortune:
      internal::AppendAnalyticParams(this, &p);
      break;
    case MaterialType::kMeasured:
      p.push_back({"tint", measured_tint.data(), 3, 0.0f, 2.0f});
      break;
  }
  return p;
}

Material ParseMaterial(const recipe::Dict& dict) {
  Material m;
  const std::string type =
      dict.GetEnum("type", "principled",
                   {"lambert", "conductor", "principled", "ward", "lafortune", "measured"});
  if (type == "ward") {
    m.type = MaterialType::kWard;
    internal::ParseWardKeys(dict, &m);
  } else if (type == "lafortune") {
    m.type = MaterialType::kLafortune;
    internal::ParseLafortuneKeys(dict, &m);
  } else if (type == "measured") {
    m.type = MaterialType::kMeasured;
    internal::ParseMeasuredKeys(dict, &m);
  } else if (type == "lambert") {
    m.type = MaterialType::kLambert;
    m.base_color = GetRgb(dict, "albedo", m.base_color);
  } else if (type == "conductor") {
    m.type = MaterialType::kConductor;
    m.roughness = GetFloat(dict, "roughness", m.roughness);
    m.anisotropic = GetFloat(dict, "anisotropic", m.anisotropic);
    m.anisotropic_rotation = GetFloat(dict, "anisotropic_rotation", m.anisotropic_rotation);
    const bool has_metal = dict.Has("metal");
    const bool has_ior = dict.Has("eta") || dict.Has("k");
    const bool has_f0 = dict.Has("f0") || dict.Has("f82");
    if (static_cast<int>(has_metal) + static_cast<int>(has_ior) + static_cast<int>(has_f0) > 1) {
      dict.Fail(has_metal ? "metal" : "eta", "give only one of metal, eta/k or f0/f82",
                "remove the others");
    }
    if (has_metal) {
      const std::string name =
          dict.GetEnum("metal", "aluminium", {"gold", "silver", "copper", "aluminium"});
      const MetalPreset* preset = FindMetal(name);
      m.conductor_use_ior = true;
      m.conductor_eta = preset->eta;
      m.conductor_k = preset->k;
    } else if (has_ior) {
      m.conductor_use_ior = true;
      m.conductor_eta = GetRgb(dict, "eta", m.conductor_eta);
      m.conductor_k = GetRgb(dict, "k", m.conductor_k);
    } else {
      m.conductor_f0 = GetRgb(dict, "f0", m.conductor_f0);
      m.specular_tint = GetRgb(dict, "f82", m.specular_tint);
    }
  } else {
    m.type = MaterialType::kPrincipled;
    m.base_color = GetRgb(dict, "base_color", m.base_color);
    m.metallic = GetFloat(dict, "metallic", m.metallic);
    m.roughness = GetFloat(dict, "roughness", m.roughness);
    m.ior = GetFloat(dict, "ior", m.ior);
    m.specular_ior_level = GetFloat(dict, "specular_ior_level", m.specular_ior_level);
    m.specular_tint = GetRgb(dict, "specular_tint", m.specular_tint);
    m.anisotropic = GetFloat(dict, "anisotropic", m.anisotropic);
    m.anisotropic_rotation = GetFloat(dict, "anisotropic_rotation", m.anisotropic_rotation);
    m.coat_weight = GetFloat(dict, "coat_weight", m.coat_weight);
    m.coat_roughness = GetFloat(dict, "coat_roughness", m.coat_roughness);
    m.coat_ior = GetFloat(dict, "coat_ior", m.coat_ior);
    m.coat_tint = GetRgb(dict, "coat_tint", m.coat_tint);
  }
  dict.Checked([&] { m.Check(); });
  return m;
}

Bsdf MakeBsdf(const Material& material, const ShadingOverrides* overrides) {
  Rgb base_color = material.base_color;
  float roughness = material.roughness;
  float metallic = material.metallic;
  if (overrides != nullptr) {
    if (overrides->has_base_color) base_color = overrides->base_color.cwiseMax(0).cwiseMin(1);
    if (overrides->has_roughness) roughness = std::clamp(overrides->roughness, 0.0f, 1.0f);
    if (overrides->has_metallic) metallic = std::clamp(overrides->metallic, 0.0f, 1.0f);
  }
  switch (material.type) {
    case MaterialType::kLambert:
      return Bsdf(LambertBsdf{base_color});
    case MaterialType::kConductor: {
      ConductorBsdf c;
      c.ggx = GgxFromRoughness(roughness, material.anisotropic);
      c.ggx.SetRotation(material.anisotropic_rotation);
      if (material.conductor_use_ior) {
        c.fresnel = ConductorBsdf::FresnelModel::kComplexIor;
        c.eta = material.conductor_eta;
        c.k = material.conductor_k;
      } else {
        c.fresnel = ConductorBsdf::FresnelModel::kF82Tint;
        // An albedo texture on a conductor is its F0 map.
        c.f0 =
            overrides != nullptr && overrides->has_base_color ? base_color : material.conductor_f0;
        c.f82 = material.specular_tint;
      }
      return Bsdf(c);
    }
    case MaterialType::kPrincipled: {
      PrincipledBsdf p;
      p.base_color = base_color;
      p.metallic = metallic;
      p.ggx = GgxFromRoughness(roughness, material.anisotropic);
      p.ggx.SetRotation(material.anisotropic_rotation);
      // Blender 4.x: IOR level 0.5 keeps the IOR; otherwise F0 scales by
      // 2·level and the IOR follows from the new F0.
      float eta = material.ior;
      if (material.specular_ior_level != 0.5f) {
        const float f0 =
            std::min(F0FromIor(material.ior) * 2.0f * material.specular_ior_level, 0.81f);
        eta = IorFromF0(f0);
      }
      p.specular_eta = eta;
      p.specular_tint = material.specular_tint;
      p.coat_weight = material.coat_weight;
      const float coat_alpha = Sqr(material.coat_roughness);
      p.coat_ggx = GgxDistribution(coat_alpha, coat_alpha);
      p.coat_eta = material.coat_ior;
      p.coat_tint = material.coat_tint;
      return Bsdf(p);
    }
    case MaterialType::kWard:
    case MaterialType::kLafortune:
      return internal::MakeAnalyticBsdf(material, base_color);
    case MaterialType::kMeasured: {
      CheckMeasuredTable(material);
      // A base-colour map multiplies the tint.
      Rgb tint = material.measured_tint;
      if (overrides != nullptr && overrides->has_base_color) tint *= base_color;
      return Bsdf(MeasuredBsdf{material.measured.get(), tint});
    }
  }
  return Bsdf();
}

}  // namespace flawforge::render
