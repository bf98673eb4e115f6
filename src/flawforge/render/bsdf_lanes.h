// The F82-tint GGX lobe lane-wise, for the SIMD paths of Bsdf::EvalMany /
// EvalPairs (bsdfs.cc) and the integrator's blocks: GCC vectors of 4, 8 or
// 16 lanes (F4, F8, F16; the functions are templates on the vector type),
// each lane the operations of ConductorBsdf::Eval in the same order, so the
// same bits as the scalar code at every width (IEEE lanes, fp-contract off;
// bsdf_test and integrator_test check it). Everything here is always
// inlined, from one copy per target (bsdf_lanes.inc, below): baseline
// x86-64, AVX2 and AVX-512. The lane types and the target macros are
// util/simd.h's. Internal to render/.
#pragma once

#include <algorithm>
#include <cmath>

#include "flawforge/render/bsdf.h"
#include "flawforge/render/sampling.h"

#if defined(__x86_64__)
#include <cstdint>
#include <cstring>
#endif

#include "flawforge/util/simd.h"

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

// What GgxF82LanesIso needs of one light seen from one direction (every
// pixel of an orthographic camera): with c = wo·wi of the two unit vectors,
// |h|² = |wo + wi|² = 2 + 2c, and the Fresnel factor at cos θh = (1 + c)/|h|
// (FresnelF82Tint: the same operations as F82TintTimes).
struct IsoF82View {
  float len2 = 0.0f;
  Rgb fresnel = Rgb::Zero();
};
inline IsoF82View MakeIsoF82View(const GgxF82Lobe& p, float cos_wo_wi) {
  IsoF82View v;
  v.len2 = 2.0f + 2.0f * cos_wo_wi;
  const float len = std::sqrt(std::max(v.len2, 0.0f));
  v.fresnel = FresnelF82Tint(len > 0.0f ? (1.0f + cos_wo_wi) / len : 0.0f, p.f0, p.f82);
  return v;
}

#if defined(__x86_64__)
using simd::F16;
using simd::F4;
using simd::F8;
using simd::I8;
using simd::kLanesOf;
using simd::MaskOf;

#include "flawforge/render/bsdf_lanes.inc"

// The same functions built for AVX2, for 8-lane callers built for it.
FF_TARGET_BEGIN("avx2")
namespace avx2 {
#include "flawforge/render/bsdf_lanes.inc"
}  // namespace avx2
FF_TARGET_END

// And built for AVX-512, for the 16-lane callers (which are built for it too).
FF_TARGET_BEGIN("arch=x86-64-v4")
namespace v4 {
#include "flawforge/render/bsdf_lanes.inc"
}  // namespace v4
FF_TARGET_END

#endif  // __x86_64__

}  // namespace lanes
}  // namespace flawforge::render
