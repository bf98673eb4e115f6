// Fast 2-D Perlin (gradient) noise on a lattice, as the DRAEM baseline uses it.
//
// The image is covered by res_x x res_y lattice cells (DRAEM draws powers of
// two). Each lattice point carries a random unit gradient drawn from a
// flawforge::Rng at the point's absolute lattice coordinates, so the value at
// a pixel depends only on (rng key, res, angle, pixel), never on visit order.
// Values are scaled by sqrt(2) as DRAEM does, which puts them in [-1, 1].
#pragma once

#include <cstdint>
#include <opencv2/core.hpp>
#include <vector>

#include "flawforge/util/rng.h"

namespace flawforge::baselines {

// Reusable row buffers for PerlinNoise; keep one per thread to avoid
// allocations on every call. Contents are meaningless between calls.
struct PerlinScratch {
  std::vector<float> floats;
  std::vector<int32_t> ints;
};

// Fills `out` (reallocated to CV_32FC1 of `size` if needed) with gradient noise
// of res_x x res_y cells over the image, quintic fade 6t^5 - 15t^4 + 10t^3,
// times sqrt(2). Pixel (x, y) samples lattice coordinates (x * res_x / width,
// y * res_y / height), so lattice points fall on pixels when res divides the
// size; there the noise is exactly 0. A non-zero `angle_rad` rotates the
// pattern about the image centre by sampling rotated coordinates (no blank
// corners, unlike rotating the finished image). res_x, res_y >= 1.
void PerlinNoise(cv::Size size, int res_x, int res_y, double angle_rad, const Rng& rng,
                 cv::Mat* out, PerlinScratch* scratch = nullptr);

// Convenience overload returning a new image.
cv::Mat PerlinNoise(cv::Size size, int res_x, int res_y, double angle_rad, const Rng& rng);

// The unit gradient PerlinNoise uses at lattice point (i, j): for tests and
// for code that must agree with the noise at lattice scale.
cv::Vec2f PerlinGradient(const Rng& rng, int64_t i, int64_t j);

}  // namespace flawforge::baselines
