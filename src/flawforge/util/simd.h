// The SIMD vocabulary of the code base: GCC vector-extension lane types, the
// always-inline loads and stores, and the macros that build a function for a
// given x86-64 target. The lane widths are fixed per type (F8 is eight floats
// on every CPU: one AVX register where AVX2 code is built, two SSE registers
// otherwise), so a kernel computes the same float operations in the same
// order whatever the CPU, and with -ffp-contract=off (the build's default)
// every target gives the same bits. Which target runs is chosen either by
// GCC's target_clones (FF_CLONES_*) or explicitly from util/cpu_features.h.
#pragma once

#include <cstring>

// The vectors never cross a non-inlined call by value (every helper here is
// always inlined), so GCC's ABI note about passing AVX vectors without AVX
// (reported at the end of each file that uses them) does not apply.
#pragma GCC diagnostic ignored "-Wpsabi"

// Inline whatever the optimiser thinks: lane helpers must disappear into the
// target-specific caller, or the vectors cross a call.
#define FF_ALWAYS_INLINE inline __attribute__((always_inline))

// One clone per listed target, chosen by the loader from the CPU (GCC ifunc).
// Not under ThreadSanitizer: the loader runs an ifunc's resolver while it
// relocates, before TSan's runtime is up, and TSan's instrumentation of the
// resolver then crashes every program at startup (scripts/test
// --sanitize=thread); that build keeps the default clone only.
#if defined(__SANITIZE_THREAD__)
#define FF_CLONES_AVX512_AVX2
#define FF_CLONES_AVX2
#else
#define FF_CLONES_AVX512_AVX2 __attribute__((target_clones("avx512f", "avx2", "default")))
#define FF_CLONES_AVX2 __attribute__((target_clones("avx2", "default")))
#endif

// FF_TARGET_BEGIN("avx2") ... FF_TARGET_END: the functions defined between
// them are built for that target (GCC's push_options / target pragmas;
// clang's attribute push, for clang-tidy).
#define FF_PRAGMA(x) _Pragma(#x)
#if defined(__clang__)
#define FF_TARGET_BEGIN(t) \
  FF_PRAGMA(clang attribute push(__attribute__((target(t))), apply_to = function))
#define FF_TARGET_END FF_PRAGMA(clang attribute pop)
#else
#define FF_TARGET_BEGIN(t) FF_PRAGMA(GCC push_options) FF_PRAGMA(GCC target(t))
#define FF_TARGET_END FF_PRAGMA(GCC pop_options)
#endif

// FF_SHUFFLE(a, b, m): lane i of the result is lane m[i] of the 2n lanes of a
// then b (GCC's __builtin_shuffle). clang has no such builtin for a mask that
// is not a constant expression; its spelling there, a lane loop, only serves
// clang-tidy, which parses the code with clang. GCC sees the builtin itself.
#if defined(__clang__)
#define FF_SHUFFLE(a, b, m) ::flawforge::simd::ShuffleLanes((a), (b), (m))
#else
#define FF_SHUFFLE(a, b, m) __builtin_shuffle((a), (b), (m))
#endif

namespace flawforge::simd {

// Float lanes: 4 (one SSE register), 8 (one AVX register), 16 (one AVX-512 register).
typedef float F4 __attribute__((vector_size(16)));
typedef float F8 __attribute__((vector_size(32)));
typedef float F16 __attribute__((vector_size(64)));
// Integer lanes of the same widths as F8 and F16 (masks, indices).
typedef int I8 __attribute__((vector_size(32)));
typedef int I16 __attribute__((vector_size(64)));
// Sixteen 16-bit codes (one per F16 lane) and sixteen bytes (packed flags).
typedef unsigned short U16x16 __attribute__((vector_size(32)));
typedef signed char S8x16 __attribute__((vector_size(16)));

// The lanes of a vector type V of floats, and its mask type (what V < V gives).
template <class V>
constexpr int kLanesOf = static_cast<int>(sizeof(V) / sizeof(float));
template <class V>
using MaskOf = decltype(V{} < V{});

// Unaligned loads and stores of a whole vector (memcpy: no alignment needed).
template <class V>
FF_ALWAYS_INLINE V Load(const void* p) {
  V v;
  std::memcpy(&v, p, sizeof v);
  return v;
}
template <class V>
FF_ALWAYS_INLINE void Store(void* p, V v) {
  std::memcpy(p, &v, sizeof v);
}

#if defined(__clang__)
template <class V, class M>
V ShuffleLanes(V a, V b, M m) {
  constexpr int n = static_cast<int>(sizeof(V) / sizeof(a[0]));
  V r{};
  for (int i = 0; i < n; ++i) {
    const int k = static_cast<int>(m[i]) & (2 * n - 1);
    r[i] = k < n ? a[k] : b[k - n];
  }
  return r;
}
#endif

}  // namespace flawforge::simd
