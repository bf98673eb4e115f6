// The F82-tint GGX lobe lane-wise, for the SIMD paths of Bsdf::EvalMany /
// EvalPairs (bsdfs.cc) and the integrator's blocks: 8 lanes of GCC vectors,
// each lane the operations of ConductorBsdf::Eval in the same order, so the
// same bits as the scalar code (IEEE lanes, fp-contract off; bsdf_test checks
// it). Everything here is always inlined into a caller built for AVX2 and for
// baseline x86-64 (target_clones). Internal to render/.
#pragma once

#include "flawforge/render/bsdf.h"
#include "flawforge/render/sampling.h"

#if defined(__x86_64__)
#include <immintrin.h>

#include <cstdint>
#include <cstring>
#endif

// The 8-lane vectors never cross a non-inlined call by value (GCC reports
// this ABI note at the end of each file that uses them, so it is off there).
#pragma GCC diagnostic ignored "-Wpsabi"

namespace flawforge::render {

// The dip b of F82-tint: F = Schlick(f0) − b · μ(1 − μ)^6 (bsdfs.cc).
Rgb F82TintDip(const Rgb& f0, const Rgb& f82);

namespace lanes {

// A GGX reflection lobe with F82-tint Fresnel, f = F82(wo·wm) · D·G/(4 cosθo
// cosθi): the bare-metal Principled and the f0/f82 conductor.
struct GgxF82Lobe {
  Vec3f wo = Vec3f::UnitZ();  // wo.z > 0
  GgxDistribution ggx;
  float lambda_o = 0.0f;  // Λ(wo)
  Rgb f0 = Rgb::Zero();
  Rgb f82 = Rgb::Ones();
  Rgb dip = Rgb::Zero();  // F82TintDip(f0, f82)

  GgxF82Lobe(const Vec3f& wo_in, const GgxDistribution& g, const Rgb& f0_in, const Rgb& f82_in)
      : wo(wo_in),
        ggx(g),
        lambda_o(g.Lambda(wo_in)),
        f0(f0_in),
        f82(f82_in),
        dip(F82TintDip(f0_in, f82_in)) {}
};

#if defined(__x86_64__)
typedef float F8 __attribute__((vector_size(32)));
typedef int I8 __attribute__((vector_size(32)));

inline __attribute__((always_inline)) F8 Broadcast8(float v) { return F8{} + v; }
// 8 floats / ints from p (any alignment), and back.
inline __attribute__((always_inline)) F8 Load8(const float* p) {
  F8 v;
  std::memcpy(&v, p, sizeof v);
  return v;
}
inline __attribute__((always_inline)) I8 Load8(const int32_t* p) {
  I8 v;
  std::memcpy(&v, p, sizeof v);
  return v;
}
inline __attribute__((always_inline)) void Store8(float* p, F8 v) { std::memcpy(p, &v, sizeof v); }
inline __attribute__((always_inline)) void Store8(int32_t* p, I8 v) {
  std::memcpy(p, &v, sizeof v);
}

// Lane-wise sqrt (GCC does not vectorise std::sqrt at -O2): two SSE halves,
// which the AVX2 build fuses.
inline __attribute__((always_inline)) F8 Sqrt8(F8 v) {
  __m128 half[2];
  std::memcpy(half, &v, sizeof v);
  half[0] = _mm_sqrt_ps(half[0]);
  half[1] = _mm_sqrt_ps(half[1]);
  std::memcpy(&v, half, sizeof v);
  return v;
}

// Smith's Λ(w) of GgxDistribution::Lambda, lane-wise (the same operations).
inline __attribute__((always_inline)) F8 Lambda8(const GgxDistribution& g, F8 x, F8 y, F8 z) {
  const float cr = g.cos_rotation, sr = g.sin_rotation;
  const F8 bx = cr * x + sr * y, by = -sr * x + cr * y;
  const F8 z2 = z * z;
  const F8 sx = bx * g.alpha_x, sy = by * g.alpha_y;
  const F8 a2_tan2 = (sx * sx + sy * sy) / z2;
  return z2 == Broadcast8(0.0f) ? Broadcast8(1e30f) : 0.5f * (Sqrt8(1.0f + a2_tan2) - 1.0f);
}

// rgb = FresnelF82Tint(cos_h) · mf per channel where ok, else 0.
inline __attribute__((always_inline)) void F82TintTimes(const GgxF82Lobe& p, F8 cos_h, F8 mf, I8 ok,
                                                        F8 rgb[3]) {
  const F8 zero = Broadcast8(0.0f), one = Broadcast8(1.0f);
  const F8 mu = cos_h < zero ? zero : (one < cos_h ? one : cos_h);
  const F8 m = one - mu;
  const F8 m5 = ((m * m) * (m * m)) * m;
  const F8 t = mu * (m5 * m);
  for (int ch = 0; ch < 3; ++ch) {
    F8 v = (p.f0[ch] + (1.0f - p.f0[ch]) * m5) - p.dip[ch] * t;
    v = v < zero ? zero : v;
    v = one < v ? one : v;
    rgb[ch] = ok ? v * mf : zero;
  }
}

// The lobe's value for 8 (wo, wi) pairs, lane-wise; lanes with wi.z ≤ 0 or a
// degenerate half vector give 0 (the caller handles wo.z ≤ 0).
inline __attribute__((always_inline)) void GgxF82Lanes(const GgxF82Lobe& p, F8 wox, F8 woy, F8 woz,
                                                       F8 lambda_o, F8 x, F8 y, F8 z, F8 rgb[3]) {
  const F8 zero = Broadcast8(0.0f), one = Broadcast8(1.0f);
  const GgxDistribution& g = p.ggx;
  const float cr = g.cos_rotation, sr = g.sin_rotation;
  // HalfVector: wm = (wo + wi) / |wo + wi|.
  const F8 hx = wox + x, hy = woy + y, hz = woz + z;
  const F8 len = Sqrt8(hx * hx + (hy * hy + hz * hz));
  const I8 ok = (z > zero) & (len > Broadcast8(1e-7f));
  const F8 mx = hx / len, my = hy / len, mz = hz / len;
  const F8 cos_h = wox * mx + (woy * my + woz * mz);
  // D(wm), in the anisotropy axes.
  const F8 ax = cr * mx + sr * my, ay = -sr * mx + cr * my;
  const F8 tx = ax / g.alpha_x, ty = ay / g.alpha_y;
  const F8 e = (tx * tx + ty * ty) + mz * mz;
  const float pi_axy = kPi * g.alpha_x * g.alpha_y;
  const F8 d = mz <= zero ? zero : one / (((pi_axy * e) * e));
  // G = 1 / (1 + Λ(wo) + Λ(wi)).
  const F8 lambda_i = Lambda8(g, x, y, z);
  const F8 mf = d * (one / ((1.0f + lambda_o) + lambda_i)) / ((4.0f * woz) * z);
  F82TintTimes(p, cos_h, mf, ok, rgb);
}

// GgxF82Lanes with 2 divisions instead of 9, from the unnormalised half
// vector h = wo + wi: with E = |h|²·e (e of D in the anisotropy axes) and
// S = cosθi·sqrt(1 + α²tan²θi) (so that Λ(wi) = (S/cosθi − 1)/2),
//   D·G/(4 cosθo cosθi) = |h|⁴ / (π αx αy E² · 4 cosθo ((1/2 + Λ(wo)) cosθi + S/2)),
// and cos θh = (wo·h)/|h| for the Fresnel term. Within 1e-6 (relative) of
// Eval (bsdf_test bounds it), not bit-identical: for the integrator's
// directional-light blocks only, where each image still depends only on its
// own light and the pixel, whatever the other lights or the thread count.
inline __attribute__((always_inline)) void GgxF82LanesFast(const GgxF82Lobe& p, F8 wox, F8 woy,
                                                           F8 woz, F8 lambda_o, F8 x, F8 y, F8 z,
                                                           F8 rgb[3]) {
  const F8 zero = Broadcast8(0.0f);
  const GgxDistribution& g = p.ggx;
  const float cr = g.cos_rotation, sr = g.sin_rotation;
  const F8 hx = wox + x, hy = woy + y, hz = woz + z;
  const F8 len2 = hx * hx + (hy * hy + hz * hz);
  const I8 ok = (z > zero) & (len2 > Broadcast8(1e-14f)) & (hz > zero);
  const F8 cos_h = (wox * hx + (woy * hy + woz * hz)) / Sqrt8(len2);
  // E = |h|²·e, in the anisotropy axes.
  const F8 ax = (cr * hx + sr * hy) * (1.0f / g.alpha_x);
  const F8 ay = (-sr * hx + cr * hy) * (1.0f / g.alpha_y);
  const F8 e = (ax * ax + ay * ay) + hz * hz;
  // S = sqrt(cos²θi + (α-scaled sinθi)²).
  const F8 bx = (cr * x + sr * y) * g.alpha_x, by = (-sr * x + cr * y) * g.alpha_y;
  const F8 s = Sqrt8(z * z + (bx * bx + by * by));
  const float pi_axy = kPi * g.alpha_x * g.alpha_y;
  const F8 denominator = ((pi_axy * e) * e) * ((4.0f * woz) * ((0.5f + lambda_o) * z + 0.5f * s));
  const F8 mf = ok ? (len2 * len2) / denominator : zero;
  F82TintTimes(p, cos_h, mf, ok, rgb);
}

#endif  // __x86_64__

}  // namespace lanes
}  // namespace flawforge::render
