// The lane width of the photometric-stereo solvers (solver.cc,
// material_solver.cc): sixteen floats (util/simd.h's F16), one AVX-512
// register in the avx512f clones, two AVX registers in the avx2 clones, four
// SSE registers otherwise. With -ffp-contract=off every clone and the scalar
// tails do the same float operations in the same order, so results agree to
// the bit whatever the CPU. Internal to ps/.
#pragma once

#include "flawforge/util/simd.h"

namespace flawforge::ps {

using VF = simd::F16;
constexpr int kLanes = simd::kLanesOf<VF>;

FF_ALWAYS_INLINE VF LoadVF(const float* p) { return simd::Load<VF>(p); }
FF_ALWAYS_INLINE void StoreVF(float* p, VF v) { simd::Store(p, v); }

}  // namespace flawforge::ps
