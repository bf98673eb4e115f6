// The x86-64 features the SIMD code dispatches on, read once from CPUID.
// Functions built with FF_CLONES_* (util/simd.h) are dispatched by the loader
// instead; these are for code that picks a kernel itself. On other
// architectures every feature is absent.
#pragma once

namespace flawforge::cpu {

// AVX (256-bit float vectors).
bool HasAvx();
// AVX2 (256-bit integer vectors too).
bool HasAvx2();
// AVX-512 Foundation.
bool HasAvx512f();
// Everything GCC's arch=x86-64-v4 may use: AVX-512 F, BW, CD, DQ and VL.
bool HasX86_64V4();

}  // namespace flawforge::cpu
