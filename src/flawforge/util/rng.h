// Counter-based random numbers (Philox4x32-10, Salmon et al. 2011).
//
// Every random draw in flawforge is a pure function of (recipe seed, sample
// index, stream, counter): no global state, no dependence on thread order.
// That is what makes output byte-identical on any number of threads or shards.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>

namespace flawforge {

// Named streams, so that e.g. adding a noise draw never shifts the defects.
enum class Stream : uint32_t {
  kInput = 1,      // choice and augmentation of the base image
  kSurface = 2,    // procedural base surface
  kPlacement = 3,  // defect counts and positions
  kDefect = 4,     // defect shape parameters (offset by defect instance)
  kSplit = 5,      // train / val / test assignment
  kPatch = 6,      // patch subsampling
  kNoise = 7,      // sensor and texture noise
  kBaseline = 8,   // DRAEM / CutPaste baselines
  kUser = 1000,    // first stream free for extensions
};

// The Philox4x32-10 block function: 4 x 32-bit counter, 2 x 32-bit key.
std::array<uint32_t, 4> Philox4x32(std::array<uint32_t, 4> counter, std::array<uint32_t, 2> key);

// Mixes two 64-bit values into one (SplitMix64 finaliser of a ^ rotated b).
uint64_t MixSeed(uint64_t a, uint64_t b);

// A random stream keyed by (seed, index, stream). Copyable and cheap; draws are
// sequential within one Rng, and `Fork(k)` makes an independent sub-stream.
class Rng {
 public:
  Rng(uint64_t seed, uint64_t index, uint32_t stream);
  Rng(uint64_t seed, uint64_t index, Stream stream)
      : Rng(seed, index, static_cast<uint32_t>(stream)) {}

  // Next 32 random bits.
  uint32_t NextU32();
  // Next 64 random bits.
  uint64_t NextU64();
  // Uniform in [0, 1), 53-bit resolution.
  double Uniform();
  // Uniform in [a, b).
  double Uniform(double a, double b) { return a + (b - a) * Uniform(); }
  // Uniform float in [0, 1), 24-bit resolution (faster path for per-pixel noise).
  float UniformF();
  // Uniform integer in [0, n) without modulo bias; n > 0.
  uint64_t UniformInt(uint64_t n);
  // The same draw as an int index in [0, n); n > 0.
  int UniformIndex(int n) { return static_cast<int>(UniformInt(static_cast<uint64_t>(n))); }
  // Standard normal (Box-Muller, both values used).
  double Normal();
  double Normal(double mean, double std) { return mean + std * Normal(); }
  // True with probability p.
  bool Bernoulli(double p) { return Uniform() < p; }

  // An independent stream derived from this one's key and `sub` (e.g. a defect instance).
  Rng Fork(uint64_t sub) const;
  // This stream as it would be for another index, from its start: equal to
  // Rng(seed, index, stream) forked as this one was, without redoing the key
  // setup (Fork's key does not depend on the index), e.g. one per pixel.
  Rng WithIndex(uint64_t index) const;
  // out[i] = the 4 words of sequential block `block` of WithIndex(index0 + i),
  // i in [0, n): its draws 4·block .. 4·block + 3 (NextU32 order). Eight
  // indices per Philox pass where the CPU has AVX2; the same words either way.
  void BlocksForIndices(uint64_t index0, size_t n, uint32_t block,
                        std::array<uint32_t, 4>* out) const;
  // The uniform float UniformF makes from the random word `bits`.
  static float ToUniformF(uint32_t bits) {
    return static_cast<float>(bits >> 8) * (1.0f / 16777216.0f);
  }

  // Random 32 bits at an absolute position (x, y, z) of this stream, without
  // advancing it: for per-cell random fields that must not depend on visit order.
  uint32_t At(uint32_t x, uint32_t y, uint32_t z) const;
  // Four random words at an absolute position (one Philox block).
  std::array<uint32_t, 4> At4(uint32_t x, uint32_t y, uint32_t z) const;
  // Uniform in [0, 1) at an absolute position.
  float UniformAt(uint32_t x, uint32_t y, uint32_t z) const {
    return static_cast<float>(At(x, y, z) >> 8) * (1.0f / 16777216.0f);
  }

 private:
  void Refill();

  std::array<uint32_t, 2> key_;
  uint64_t index_;
  uint32_t stream_;
  uint32_t block_ = 0;
  std::array<uint32_t, 4> buffer_{};
  int used_ = 4;
  bool has_spare_normal_ = false;
  double spare_normal_ = 0.0;
};

}  // namespace flawforge
