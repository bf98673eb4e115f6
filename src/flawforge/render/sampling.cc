#include "flawforge/render/sampling.h"

#include "flawforge/util/error.h"
#include "flawforge/util/rng.h"

namespace flawforge::render {

std::vector<Vec2f> StratifiedSamples2D(int nx, int ny, Rng* rng) {
  FF_CHECK(nx > 0 && ny > 0);
  std::vector<Vec2f> out;
  out.reserve(static_cast<size_t>(nx) * static_cast<size_t>(ny));
  for (int i = 0; i < nx * ny; ++i) {
    const Vec2f jitter =
        rng != nullptr ? Vec2f(rng->UniformF(), rng->UniformF()) : Vec2f(0.5f, 0.5f);
    out.push_back(StratifiedSample2D(i, nx, ny, jitter));
  }
  return out;
}

int SampleDiscrete(const float* weights, int n, float u, float* u_remapped) {
  float sum = 0.0f;
  for (int i = 0; i < n; ++i) sum += weights[i];
  FF_CHECK(n > 0 && sum > 0.0f);
  float target = u * sum;
  int last = 0;
  for (int i = 0; i < n; ++i) {
    if (weights[i] <= 0.0f) continue;
    last = i;
    if (target < weights[i]) {
      if (u_remapped != nullptr) *u_remapped = std::min(target / weights[i], kOneMinusEpsilon);
      return i;
    }
    target -= weights[i];
  }
  // Rounding pushed `target` past the end: the last non-empty bucket.
  if (u_remapped != nullptr) *u_remapped = kOneMinusEpsilon;
  return last;
}

}  // namespace flawforge::render
