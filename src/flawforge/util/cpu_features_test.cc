#include "flawforge/util/cpu_features.h"

#include <gtest/gtest.h>

namespace flawforge::cpu {
namespace {

// Each feature set contains the ones below it: a dispatcher that picks the
// widest kernel by asking in order must never pick one the CPU lacks.
TEST(CpuFeaturesTest, FeaturesAreNested) {
  EXPECT_TRUE(!HasX86_64V4() || HasAvx512f());
  EXPECT_TRUE(!HasAvx512f() || HasAvx2());
  EXPECT_TRUE(!HasAvx2() || HasAvx());
}

#if defined(__x86_64__)
// The cached answers are the compiler's own probe of this CPU.
TEST(CpuFeaturesTest, AgreesWithCompilerProbe) {
  __builtin_cpu_init();
  EXPECT_EQ(HasAvx2(), __builtin_cpu_supports("avx2") != 0);
  EXPECT_EQ(HasAvx512f(), __builtin_cpu_supports("avx512f") != 0);
}
#endif

}  // namespace
}  // namespace flawforge::cpu
