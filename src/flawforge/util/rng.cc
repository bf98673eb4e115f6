#include "flawforge/util/rng.h"

#include <cmath>
#if defined(__x86_64__)
#include <immintrin.h>
#endif

#include "flawforge/util/cpu_features.h"

namespace flawforge {
namespace {

constexpr uint32_t kPhiloxM0 = 0xD2511F53u;
constexpr uint32_t kPhiloxM1 = 0xCD9E8D57u;
constexpr uint32_t kPhiloxW0 = 0x9E3779B9u;
constexpr uint32_t kPhiloxW1 = 0xBB67AE85u;

inline void MulHiLo(uint32_t a, uint32_t b, uint32_t* hi, uint32_t* lo) {
  const uint64_t p = static_cast<uint64_t>(a) * b;
  *hi = static_cast<uint32_t>(p >> 32);
  *lo = static_cast<uint32_t>(p);
}

uint64_t SplitMix64(uint64_t z) {
  z += 0x9E3779B97F4A7C15ull;
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
  return z ^ (z >> 31);
}

}  // namespace

std::array<uint32_t, 4> Philox4x32(std::array<uint32_t, 4> c, std::array<uint32_t, 2> k) {
  for (int round = 0; round < 10; ++round) {
    uint32_t hi0, lo0, hi1, lo1;
    MulHiLo(kPhiloxM0, c[0], &hi0, &lo0);
    MulHiLo(kPhiloxM1, c[2], &hi1, &lo1);
    c = {hi1 ^ c[1] ^ k[0], lo1, hi0 ^ c[3] ^ k[1], lo0};
    k[0] += kPhiloxW0;
    k[1] += kPhiloxW1;
  }
  return c;
}

uint64_t MixSeed(uint64_t a, uint64_t b) {
  return SplitMix64(a ^ SplitMix64(b + 0x632BE59BD9B4E019ull));
}

Rng::Rng(uint64_t seed, uint64_t index, uint32_t stream) : index_(index), stream_(stream) {
  const uint64_t k = SplitMix64(seed);
  key_ = {static_cast<uint32_t>(k), static_cast<uint32_t>(k >> 32)};
}

void Rng::Refill() {
  buffer_ = Philox4x32(
      {static_cast<uint32_t>(index_), static_cast<uint32_t>(index_ >> 32), stream_, block_++},
      key_);
  used_ = 0;
}

uint32_t Rng::NextU32() {
  if (used_ == 4) Refill();
  return buffer_[used_++];
}

uint64_t Rng::NextU64() {
  const uint64_t hi = NextU32();
  return (hi << 32) | NextU32();
}

double Rng::Uniform() { return static_cast<double>(NextU64() >> 11) * 0x1.0p-53; }

float Rng::UniformF() { return ToUniformF(NextU32()); }

uint64_t Rng::UniformInt(uint64_t n) {
  // Lemire-style rejection on 64 bits.
  const uint64_t limit = (~uint64_t{0}) - ((~uint64_t{0}) % n);
  uint64_t x;
  do {
    x = NextU64();
  } while (x >= limit);
  return x % n;
}

double Rng::Normal() {
  if (has_spare_normal_) {
    has_spare_normal_ = false;
    return spare_normal_;
  }
  double u1;
  do {
    u1 = Uniform();
  } while (u1 <= 0.0);
  const double u2 = Uniform();
  const double r = std::sqrt(-2.0 * std::log(u1));
  const double t = 2.0 * M_PI * u2;
  spare_normal_ = r * std::sin(t);
  has_spare_normal_ = true;
  return r * std::cos(t);
}

Rng Rng::Fork(uint64_t sub) const {
  Rng r = *this;
  const uint64_t k = MixSeed((static_cast<uint64_t>(key_[1]) << 32) | key_[0], sub + 1);
  r.key_ = {static_cast<uint32_t>(k), static_cast<uint32_t>(k >> 32)};
  r.block_ = 0;
  r.used_ = 4;
  r.has_spare_normal_ = false;
  return r;
}

Rng Rng::WithIndex(uint64_t index) const {
  Rng r = *this;
  r.index_ = index;
  r.block_ = 0;
  r.used_ = 4;
  r.has_spare_normal_ = false;
  return r;
}

namespace {

#if defined(__x86_64__)
// 32 x 32 -> 64-bit products of a's lanes with m, as high and low words per
// lane (the even and the odd lanes multiplied apart, then recombined).
__attribute__((target("avx2"), always_inline)) inline void MulHiLo8(const __m256i& a,
                                                                    const __m256i& m, __m256i* hi,
                                                                    __m256i* lo) {
  const __m256i even = _mm256_mul_epu32(a, m);
  const __m256i odd = _mm256_mul_epu32(_mm256_srli_epi64(a, 32), m);
  *lo = _mm256_blend_epi32(even, _mm256_slli_epi64(odd, 32), 0xAA);
  *hi = _mm256_blend_epi32(_mm256_srli_epi64(even, 32), odd, 0xAA);
}

// Philox4x32-10 of 8 counters at once (lane i: c[w][i]), the words of each
// lane exactly those of Philox4x32.
__attribute__((target("avx2"))) void Philox4x32x8(__m256i* c, std::array<uint32_t, 2> k) {
  const __m256i m0 = _mm256_set1_epi32(static_cast<int>(kPhiloxM0));
  const __m256i m1 = _mm256_set1_epi32(static_cast<int>(kPhiloxM1));
  for (int round = 0; round < 10; ++round) {
    __m256i hi0, lo0, hi1, lo1;
    MulHiLo8(c[0], m0, &hi0, &lo0);
    MulHiLo8(c[2], m1, &hi1, &lo1);
    const __m256i k0 = _mm256_set1_epi32(static_cast<int>(k[0]));
    const __m256i k1 = _mm256_set1_epi32(static_cast<int>(k[1]));
    c[0] = _mm256_xor_si256(_mm256_xor_si256(hi1, c[1]), k0);
    c[1] = lo1;
    c[2] = _mm256_xor_si256(_mm256_xor_si256(hi0, c[3]), k1);
    c[3] = lo0;
    k[0] += kPhiloxW0;
    k[1] += kPhiloxW1;
  }
}

// BlocksForIndices for 8 consecutive indices.
__attribute__((target("avx2"))) void Blocks8(uint64_t index0, uint32_t stream, uint32_t block,
                                             std::array<uint32_t, 2> key,
                                             std::array<uint32_t, 4>* out) {
  alignas(32) uint32_t lo[8], hi[8];
  for (int i = 0; i < 8; ++i) {
    const uint64_t index = index0 + static_cast<uint64_t>(i);
    lo[i] = static_cast<uint32_t>(index);
    hi[i] = static_cast<uint32_t>(index >> 32);
  }
  __m256i c[4] = {_mm256_load_si256(reinterpret_cast<const __m256i*>(lo)),
                  _mm256_load_si256(reinterpret_cast<const __m256i*>(hi)),
                  _mm256_set1_epi32(static_cast<int>(stream)),
                  _mm256_set1_epi32(static_cast<int>(block))};
  Philox4x32x8(c, key);
  alignas(32) uint32_t words[4][8];
  for (int w = 0; w < 4; ++w) _mm256_store_si256(reinterpret_cast<__m256i*>(words[w]), c[w]);
  for (int i = 0; i < 8; ++i) out[i] = {words[0][i], words[1][i], words[2][i], words[3][i]};
}

#endif

}  // namespace

void Rng::BlocksForIndices(uint64_t index0, size_t n, uint32_t block,
                           std::array<uint32_t, 4>* out) const {
  size_t i = 0;
#if defined(__x86_64__)
  if (cpu::HasAvx2()) {
    for (; i + 8 <= n; i += 8) Blocks8(index0 + i, stream_, block, key_, out + i);
  }
#endif
  for (; i < n; ++i) {
    const uint64_t index = index0 + i;
    out[i] = Philox4x32(
        {static_cast<uint32_t>(index), static_cast<uint32_t>(index >> 32), stream_, block}, key_);
  }
}

std::array<uint32_t, 4> Rng::At4(uint32_t x, uint32_t y, uint32_t z) const {
  // The high bit of the stream word keeps positional draws apart from sequential ones.
  return Philox4x32({x, y, z, stream_ ^ 0x80000000u ^ static_cast<uint32_t>(index_)},
                    {key_[0] ^ static_cast<uint32_t>(index_ >> 32), key_[1]});
}

uint32_t Rng::At(uint32_t x, uint32_t y, uint32_t z) const { return At4(x, y, z)[0]; }

}  // namespace flawforge
