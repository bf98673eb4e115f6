#include "flawforge/image/value_noise.h"

#include <algorithm>
#include <array>
#include <climits>
#include <cmath>
#include <vector>

#include "flawforge/util/error.h"

namespace flawforge::image {
namespace {

constexpr float kToSigned = 2.0f / 4294967296.0f;

inline float ToSigned(uint32_t word) { return static_cast<float>(word) * kToSigned - 1.0f; }

inline float Smooth(float t) { return t * t * (3.0f - 2.0f * t); }

}  // namespace

void AddValueNoise(cv::Mat& acc, double angle_rad, double cell_along_px, double cell_across_px,
                   float amplitude, const Rng& rng, uint32_t layer, cv::Point origin_px) {
  FF_CHECK(acc.type() == CV_32FC1);
  FF_CHECK(cell_along_px > 0 && cell_across_px > 0);
  if (acc.empty() || amplitude == 0.0f) return;
  // Lattice coordinates: u along the angle, v across. Image rows go down while
  // angles are measured with y up, hence the sign of the row terms.
  const double c = std::cos(angle_rad), s = std::sin(angle_rad);
  const double du_dx = c / cell_along_px, du_dy = -s / cell_along_px;
  const double dv_dx = -s / cell_across_px, dv_dy = -c / cell_across_px;
  // Lattice indices are absolute (from the image origin), so windows agree.
  double umin = 1e300, umax = -1e300, vmin = 1e300, vmax = -1e300;
  for (int corner = 0; corner < 4; ++corner) {
    const double x = origin_px.x + ((corner & 1) ? acc.cols : 0);
    const double y = origin_px.y + ((corner & 2) ? acc.rows : 0);
    const double u = x * du_dx + y * du_dy, v = x * dv_dx + y * dv_dy;
    umin = std::min(umin, u), umax = std::max(umax, u);
    vmin = std::min(vmin, v), vmax = std::max(vmax, v);
  }
  const int i0 = static_cast<int>(std::floor(umin)) - 1;
  // Four lattice points share one Philox block; aligning j0 keeps blocks absolute.
  const int j0 = (static_cast<int>(std::floor(vmin)) - 1) & ~3;
  const int ni = static_cast<int>(std::floor(umax)) - i0 + 3;
  const int nj = static_cast<int>(std::floor(vmax)) - j0 + 3;
  // Rows of the table run along v (the fast, fine direction of streaks).
  const int nj4 = (nj + 3) & ~3;
  std::vector<float> table(static_cast<size_t>(ni) * nj4);
  for (int i = 0; i < ni; ++i) {
    float* row = &table[static_cast<size_t>(i) * nj4];
    const uint32_t ui = static_cast<uint32_t>(i + i0);
    for (int j = 0; j < nj4; j += 4) {
      const auto w = rng.At4(ui, static_cast<uint32_t>((j + j0) >> 2), layer);
      for (int k = 0; k < 4; ++k) row[j + k] = ToSigned(w[static_cast<size_t>(k)]);
    }
  }
  const float fdu_dx = static_cast<float>(du_dx), fdv_dx = static_cast<float>(dv_dx);
  for (int y = 0; y < acc.rows; ++y) {
    float* out = acc.ptr<float>(y);
    const double yy = origin_px.y + y + 0.5, x0 = origin_px.x + 0.5;
    // Offsets keep lattice coordinates non-negative so a cast floors.
    float u = static_cast<float>(x0 * du_dx + yy * du_dy - i0);
    float v = static_cast<float>(x0 * dv_dx + yy * dv_dy - j0);
    for (int x = 0; x < acc.cols; ++x, u += fdu_dx, v += fdv_dx) {
      const int iu = std::clamp(static_cast<int>(u), 0, ni - 2);
      const int iv = std::clamp(static_cast<int>(v), 0, nj - 2);
      const float fu = Smooth(std::clamp(u - static_cast<float>(iu), 0.0f, 1.0f));
      const float fv = Smooth(std::clamp(v - static_cast<float>(iv), 0.0f, 1.0f));
      const float* r0 = &table[static_cast<size_t>(iu) * nj4 + iv];
      const float* r1 = r0 + nj4;
      const float a = r0[0] + fv * (r0[1] - r0[0]);
      const float b = r1[0] + fv * (r1[1] - r1[0]);
      out[x] += amplitude * (a + fu * (b - a));
    }
  }
}

void AddPixelNoise(cv::Mat& acc, float amplitude, const Rng& rng, uint32_t layer,
                   cv::Point origin_px) {
  FF_CHECK(acc.type() == CV_32FC1);
  for (int y = 0; y < acc.rows; ++y) {
    float* out = acc.ptr<float>(y);
    const uint32_t gy = static_cast<uint32_t>(origin_px.y + y);
    // One Philox block gives eight 16-bit values; blocks are aligned to
    // absolute x so windows of a field agree with the field.
    std::array<uint32_t, 4> w{};
    int block = INT32_MIN;
    for (int x = 0; x < acc.cols; ++x) {
      const int gx = origin_px.x + x;
      if ((gx >> 3) != block) {
        block = gx >> 3;
        w = rng.At4(static_cast<uint32_t>(block), gy, layer);
      }
      const uint32_t half = w[static_cast<size_t>((gx & 7) >> 1)] >> ((gx & 1) * 16) & 0xFFFFu;
      out[x] += amplitude * (static_cast<float>(half) * (2.0f / 65535.0f) - 1.0f);
    }
  }
}

}  // namespace flawforge::image
