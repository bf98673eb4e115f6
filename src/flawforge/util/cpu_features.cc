#include "flawforge/util/cpu_features.h"

namespace flawforge::cpu {
namespace {

#if defined(__x86_64__)
// __builtin_cpu_supports reads tables filled by a constructor; callers may
// run from other static initialisers, so fill them first.
bool Supports(bool (*probe)()) {
  __builtin_cpu_init();
  return probe();
}
#endif

}  // namespace

#if defined(__x86_64__)
bool HasAvx() {
  static const bool has = Supports([] { return __builtin_cpu_supports("avx") != 0; });
  return has;
}
bool HasAvx2() {
  static const bool has = Supports([] { return __builtin_cpu_supports("avx2") != 0; });
  return has;
}
bool HasAvx512f() {
  static const bool has = Supports([] { return __builtin_cpu_supports("avx512f") != 0; });
  return has;
}
bool HasX86_64V4() {
  static const bool has = Supports([] {
    return __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512bw") &&
           __builtin_cpu_supports("avx512cd") && __builtin_cpu_supports("avx512dq") &&
           __builtin_cpu_supports("avx512vl");
  });
  return has;
}
#else
bool HasAvx() { return false; }
bool HasAvx2() { return false; }
bool HasAvx512f() { return false; }
bool HasX86_64V4() { return false; }
#endif

}  // namespace flawforge::cpu
