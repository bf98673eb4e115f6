// Sixteen float lanes (GCC vector extension) for the photometric-stereo
// solvers (solver.cc, material_solver.cc): one AVX-512 register in the
// avx512f clones, two AVX registers in the avx2 clones, four SSE registers
// otherwise. Loads and stores go through memcpy (no alignment needed). With
// -ffp-contract=off every clone and the scalar tails do the same float
// operations in the same order, so results agree to the bit whatever the
// CPU. Internal to ps/.
#pragma once

#include <cstring>

// The helpers are always inlined, so the ABI note about passing AVX vectors
// without AVX does not apply (it is off in each file that includes this).
#pragma GCC diagnostic ignored "-Wpsabi"

namespace flawforge::ps {

typedef float VF __attribute__((vector_size(64)));
constexpr int kLanes = 16;

inline __attribute__((always_inline)) VF LoadVF(const float* p) {
  VF v;
  std::memcpy(&v, p, sizeof v);
  return v;
}
inline __attribute__((always_inline)) void StoreVF(float* p, VF v) { std::memcpy(p, &v, sizeof v); }

}  // namespace flawforge::ps
