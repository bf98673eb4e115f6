// The robust solver: per pixel, least squares on the lights left after
// dropping the darkest and brightest observations (shadows, highlights).
#include <algorithm>
#include <cmath>
#include <numeric>
#include <vector>

#include "flawforge/ps/solver_internal.h"

namespace flawforge::ps::solver_internal {
namespace {

// Solves the symmetric 3x3 system a * b = rhs by Cramer's rule; false if
// (nearly) singular relative to a's scale.
bool Solve3x3(const double a[6], const double rhs[3], double b[3]) {
  // a = {a00, a01, a02, a11, a12, a22}
  const double c00 = a[3] * a[5] - a[4] * a[4];
  const double c01 = a[2] * a[4] - a[1] * a[5];
  const double c02 = a[1] * a[4] - a[2] * a[3];
  const double c11 = a[0] * a[5] - a[2] * a[2];
  const double c12 = a[1] * a[2] - a[0] * a[4];
  const double c22 = a[0] * a[3] - a[1] * a[1];
  const double det = a[0] * c00 + a[1] * c01 + a[2] * c02;
  const double trace = a[0] + a[3] + a[5];
  // Kept lights nearly coplanar: the normal is ill-determined.
  if (!(det > 1e-6 * trace * trace * trace)) return false;
  b[0] = (c00 * rhs[0] + c01 * rhs[1] + c02 * rhs[2]) / det;
  b[1] = (c01 * rhs[0] + c11 * rhs[1] + c12 * rhs[2]) / det;
  b[2] = (c02 * rhs[0] + c12 * rhs[1] + c22 * rhs[2]) / det;
  return true;
}

}  // namespace

// Rank-trimmed least squares, one row.
template <typename T>
void SolveRowRobust(const Capture& capture, const LightTable& t, const SolverOptions& opt,
                    int drop_dark, int drop_bright, int r, const RowOut& out) {
  const int w = capture.images[0].cols, m = t.num_lights, nc = t.channels;
  const int ac = out.albedo_channels;
  std::vector<const T*> rows(m);
  for (int i = 0; i < m; ++i) rows[i] = capture.images[i].ptr<T>(r);
  std::vector<float> lum(static_cast<size_t>(m) * w);  // [i * w + x]
  for (int i = 0; i < m; ++i) {
    const float* lc = &t.luma_coeff[static_cast<size_t>(i) * nc];
    float* dst = &lum[static_cast<size_t>(i) * w];
    for (int x = 0; x < w; ++x) {
      float y = 0.0f;
      for (int c = 0; c < nc; ++c) y += lc[c] * rows[i][nc * x + c];
      dst[x] = y;
    }
  }
  std::vector<int> order(m), all(m);
  std::iota(all.begin(), all.end(), 0);
  std::vector<float> vals(m);
  std::vector<int> selected(m);
  const int need = std::max(3, std::min(m, opt.min_lights));
  for (int x = 0; x < w; ++x) {
    if (out.mask != nullptr && out.mask[x] == 0) continue;
    float ymax = 0.0f;
    for (int i = 0; i < m; ++i) {
      vals[i] = lum[static_cast<size_t>(i) * w + x];
      ymax = std::max(ymax, vals[i]);
    }
    if (!(ymax > t.signal_floor)) continue;
    std::iota(order.begin(), order.end(), 0);
    std::sort(order.begin(), order.end(), [&](int a, int b) { return vals[a] < vals[b]; });
    const int* kept = order.data() + drop_dark;
    int num_kept = m - drop_dark - drop_bright;
    double a[6] = {0, 0, 0, 0, 0, 0}, rhs[3] = {0, 0, 0}, b[3];
    auto accumulate = [&](const int* idx, int count) {
      std::fill(a, a + 6, 0.0);
      std::fill(rhs, rhs + 3, 0.0);
      for (int k = 0; k < count; ++k) {
        const int i = idx[k];
        const double l0 = t.lx[i], l1 = t.ly[i], l2 = t.lz[i], y = vals[i];
        a[0] += l0 * l0, a[1] += l0 * l1, a[2] += l0 * l2;
        a[3] += l1 * l1, a[4] += l1 * l2, a[5] += l2 * l2;
        rhs[0] += l0 * y, rhs[1] += l1 * y, rhs[2] += l2 * y;
      }
    };
    accumulate(kept, num_kept);
    if (!Solve3x3(a, rhs, b)) {
      // The kept lights do not span 3-D here; use them all.
      kept = all.data();
      num_kept = m;
      accumulate(kept, num_kept);
      if (!Solve3x3(a, rhs, b)) continue;
    }
    // Drop kept observations that the current normal puts in attached shadow
    // (n.l <= shadow_cos): shadows beyond the trimmed fraction bias the fit.
    for (int iter = 0; iter < opt.refine_iterations && kept != all.data(); ++iter) {
      const double len = std::sqrt(b[0] * b[0] + b[1] * b[1] + b[2] * b[2]);
      if (!(len > 0.0)) break;
      int count = 0;
      for (int k = 0; k < num_kept; ++k) {
        const int i = kept[k];
        const double s = (b[0] * t.lx[i] + b[1] * t.ly[i] + b[2] * t.lz[i]) / len;
        if (s > opt.shadow_cos) selected[count++] = i;
      }
      if (count == num_kept || count < need) break;
      double a2[6], rhs2[3], b2[3];
      std::copy(a, a + 6, a2);
      std::copy(rhs, rhs + 3, rhs2);
      accumulate(selected.data(), count);
      if (!Solve3x3(a, rhs, b2)) {
        std::copy(a2, a2 + 6, a);
        std::copy(rhs2, rhs2 + 3, rhs);
        break;
      }
      std::copy(b2, b2 + 3, b);
      std::copy(selected.begin(), selected.begin() + count, order.begin() + drop_dark);
      num_kept = count;
    }
    const double len = std::sqrt(b[0] * b[0] + b[1] * b[1] + b[2] * b[2]);
    if (!(len > 0.0)) continue;
    const float n[3] = {static_cast<float>(b[0] / len), static_cast<float>(b[1] / len),
                        static_cast<float>(b[2] / len)};
    double ss = 0, sy = 0, yy = 0, ysum = 0, si[3] = {0, 0, 0};
    for (int k = 0; k < num_kept; ++k) {
      const int i = kept[k];
      const double s = n[0] * t.lx[i] + n[1] * t.ly[i] + n[2] * t.lz[i];
      const double y = vals[i];
      ss += s * s, sy += s * y, yy += y * y, ysum += y;
      if (ac == 3) {
        const float* ic = &t.inv_intensity[static_cast<size_t>(i) * nc];
        for (int c = 0; c < 3; ++c) si[c] += s * ic[c] * rows[i][3 * x + c];
      }
    }
    if (!(ss > 0.0)) continue;
    const double rho_y = sy / ss;
    float rho[3] = {static_cast<float>(rho_y), static_cast<float>(rho_y),
                    static_cast<float>(rho_y)};
    if (ac == 3) {
      for (int c = 0; c < 3; ++c) rho[c] = static_cast<float>(si[c] / ss);
    }
    const double sq = std::max(0.0, yy - 2.0 * rho_y * sy + rho_y * rho_y * ss);
    const double mean_y = ysum / num_kept;
    const float residual =
        mean_y > 0.0 ? static_cast<float>(std::sqrt(sq / num_kept) / mean_y) : 1.0f;
    WritePixel(out, x, n, rho, residual);
  }
}

template void SolveRowRobust<float>(const Capture& capture, const LightTable& t,
                                    const SolverOptions& opt, int drop_dark, int drop_bright, int r,
                                    const RowOut& out);
template void SolveRowRobust<uint16_t>(const Capture& capture, const LightTable& t,
                                       const SolverOptions& opt, int drop_dark, int drop_bright,
                                       int r, const RowOut& out);

}  // namespace flawforge::ps::solver_internal
