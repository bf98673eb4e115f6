#include "flawforge/ps/solver.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <numeric>

#include "flawforge/util/error.h"
#include "flawforge/util/thread_pool.h"

namespace flawforge::ps {
namespace {

// Per-light constants shared by both solvers, in float for the inner loops.
struct LightTable {
  int num_lights = 0;
  int channels = 1;
  // Light direction components.
  std::vector<float> lx, ly, lz;
  // Rows of the pseudo-inverse (3 x m), so b = sum_i p_i * Y_i.
  std::vector<float> px, py, pz;
  // Per light and channel: 1 / intensity (channel order of the images).
  std::vector<float> inv_intensity;  // [i * channels + c]
  // Per light and channel: luminance weight / intensity.
  std::vector<float> luma_coeff;  // [i * channels + c]
};

LightTable MakeLightTable(const Capture& capture) {
  LightTable t;
  const int m = static_cast<int>(capture.images.size());
  t.num_lights = m;
  t.channels = capture.images[0].channels();
  cv::Mat light_matrix(m, 3, CV_64F);
  for (int i = 0; i < m; ++i) {
    for (int k = 0; k < 3; ++k) light_matrix.at<double>(i, k) = capture.light_directions[i][k];
  }
  cv::Mat pinv;
  cv::invert(light_matrix, pinv, cv::DECOMP_SVD);
  const double luma_bgr[3] = {kLumaB, kLumaG, kLumaR};
  for (int i = 0; i < m; ++i) {
    const cv::Vec3d& l = capture.light_directions[i];
    t.lx.push_back(static_cast<float>(l[0]));
    t.ly.push_back(static_cast<float>(l[1]));
    t.lz.push_back(static_cast<float>(l[2]));
    t.px.push_back(static_cast<float>(pinv.at<double>(0, i)));
    t.py.push_back(static_cast<float>(pinv.at<double>(1, i)));
    t.pz.push_back(static_cast<float>(pinv.at<double>(2, i)));
    const cv::Vec3d& e = capture.light_intensities[i];  // (r, g, b)
    if (t.channels == 1) {
      // A grey camera sees the light's luminance.
      const double grey = kLumaR * e[0] + kLumaG * e[1] + kLumaB * e[2];
      t.inv_intensity.push_back(static_cast<float>(1.0 / grey));
      t.luma_coeff.push_back(static_cast<float>(1.0 / grey));
    } else {
      for (int c = 0; c < 3; ++c) {
        const double ec = e[2 - c];  // BGR channel c is RGB component 2 - c
        t.inv_intensity.push_back(static_cast<float>(1.0 / ec));
        t.luma_coeff.push_back(static_cast<float>(luma_bgr[c] / ec));
      }
    }
  }
  return t;
}

// Output rows of one image row.
struct RowOut {
  float* normal;
  float* albedo;
  float* residual;
  float* confidence;
  uint8_t* valid;
  const uint8_t* mask;  // null: every pixel
  int albedo_channels;
};

RowOut OutRow(SolverResult& res, const cv::Mat& mask, int r) {
  return {res.normal.ptr<float>(r),   res.albedo.ptr<float>(r),
          res.residual.ptr<float>(r), res.confidence.ptr<float>(r),
          res.valid.ptr<uint8_t>(r),  mask.empty() ? nullptr : mask.ptr<uint8_t>(r),
          res.albedo.channels()};
}

// Writes one solved pixel. `rho_channels` holds the per-channel (or luminance) albedo.
void WritePixel(const RowOut& out, int x, const float n[3], const float* rho, float residual) {
  for (int k = 0; k < 3; ++k) out.normal[3 * x + k] = n[k];
  for (int c = 0; c < out.albedo_channels; ++c) out.albedo[out.albedo_channels * x + c] = rho[c];
  out.residual[x] = residual;
  out.confidence[x] = std::max(0.0f, 1.0f - residual);
  out.valid[x] = 255;
}

// Least squares on all lights, one row: light-outer loops so that the inner
// loops run over contiguous pixels.
void SolveRowLambertian(const Capture& capture, const LightTable& t, const SolverOptions& opt,
                        int r, const RowOut& out) {
  const int w = capture.images[0].cols, m = t.num_lights, nc = t.channels;
  const int ac = out.albedo_channels;
  // b (3), max Y, then second pass: ss, sY, YY, sumY, s*I per channel (up to 3).
  std::vector<float> buf(static_cast<size_t>(w) * 12, 0.0f);
  float* bx = buf.data();
  float* by = bx + w;
  float* bz = by + w;
  float* ymax = bz + w;
  float* ss = ymax + w;
  float* sy = ss + w;
  float* yy = sy + w;
  float* ysum = yy + w;
  float* si = ysum + w;  // 3 * w, interleaved by channel
  for (int i = 0; i < m; ++i) {
    const float* img = capture.images[i].ptr<float>(r);
    const float* lc = &t.luma_coeff[static_cast<size_t>(i) * nc];
    const float p0 = t.px[i], p1 = t.py[i], p2 = t.pz[i];
    for (int x = 0; x < w; ++x) {
      float y = 0.0f;
      for (int c = 0; c < nc; ++c) y += lc[c] * img[nc * x + c];
      bx[x] += p0 * y;
      by[x] += p1 * y;
      bz[x] += p2 * y;
      ymax[x] = std::max(ymax[x], y);
    }
  }
  // Unit normals in place of b; zero where unsolvable.
  for (int x = 0; x < w; ++x) {
    const float len = std::sqrt(bx[x] * bx[x] + by[x] * by[x] + bz[x] * bz[x]);
    if (len > 0.0f && ymax[x] > opt.min_intensity) {
      bx[x] /= len;
      by[x] /= len;
      bz[x] /= len;
    } else {
      bx[x] = by[x] = bz[x] = 0.0f;
    }
  }
  for (int i = 0; i < m; ++i) {
    const float* img = capture.images[i].ptr<float>(r);
    const float* lc = &t.luma_coeff[static_cast<size_t>(i) * nc];
    const float* ic = &t.inv_intensity[static_cast<size_t>(i) * nc];
    const float l0 = t.lx[i], l1 = t.ly[i], l2 = t.lz[i];
    for (int x = 0; x < w; ++x) {
      const float s = bx[x] * l0 + by[x] * l1 + bz[x] * l2;
      float y = 0.0f;
      for (int c = 0; c < nc; ++c) y += lc[c] * img[nc * x + c];
      ss[x] += s * s;
      sy[x] += s * y;
      yy[x] += y * y;
      ysum[x] += y;
      if (ac == 3) {
        for (int c = 0; c < 3; ++c) si[3 * x + c] += s * ic[c] * img[3 * x + c];
      }
    }
  }
  for (int x = 0; x < w; ++x) {
    if (out.mask != nullptr && out.mask[x] == 0) continue;
    if (bx[x] == 0.0f && by[x] == 0.0f && bz[x] == 0.0f) continue;
    if (ss[x] <= 0.0f) continue;
    const float n[3] = {bx[x], by[x], bz[x]};
    const float rho_y = sy[x] / ss[x];
    float rho[3] = {rho_y, rho_y, rho_y};
    if (ac == 3) {
      for (int c = 0; c < 3; ++c) rho[c] = si[3 * x + c] / ss[x];
    }
    const float sq = std::max(0.0f, yy[x] - 2.0f * rho_y * sy[x] + rho_y * rho_y * ss[x]);
    const float mean_y = ysum[x] / static_cast<float>(m);
    const float residual = mean_y > 0.0f ? std::sqrt(sq / static_cast<float>(m)) / mean_y : 1.0f;
    WritePixel(out, x, n, rho, residual);
  }
}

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

// Rank-trimmed least squares, one row.
void SolveRowRobust(const Capture& capture, const LightTable& t, const SolverOptions& opt,
                    int drop_dark, int drop_bright, int r, const RowOut& out) {
  const int w = capture.images[0].cols, m = t.num_lights, nc = t.channels;
  const int ac = out.albedo_channels;
  std::vector<const float*> rows(m);
  for (int i = 0; i < m; ++i) rows[i] = capture.images[i].ptr<float>(r);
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
    if (!(ymax > opt.min_intensity)) continue;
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

}  // namespace

void SolverOptions::Check() const {
  FF_CHECK_OPTION(solver == "lambertian" || solver == "robust", "solver",
                  "use 'lambertian' or 'robust' (the material-aware solver needs the renderer)");
  FF_CHECK_OPTION(dark_fraction >= 0.0 && dark_fraction < 1.0, "dark_fraction",
                  "use a fraction in [0, 1), e.g. 0.25");
  FF_CHECK_OPTION(bright_fraction >= 0.0 && bright_fraction < 1.0, "bright_fraction",
                  "use a fraction in [0, 1), e.g. 0.15");
  FF_CHECK_OPTION(dark_fraction + bright_fraction < 1.0, "dark_fraction",
                  "dark_fraction + bright_fraction must leave some observations");
  FF_CHECK_OPTION(min_lights >= 3, "min_lights", "a normal and an albedo need at least 3 lights");
  FF_CHECK_OPTION(refine_iterations >= 0, "refine_iterations", "use 0 (off) or a few, e.g. 2");
  FF_CHECK_OPTION(shadow_cos >= -1.0 && shadow_cos < 1.0, "shadow_cos",
                  "use a small cosine, e.g. 0.02");
  FF_CHECK_OPTION(min_intensity >= 0.0, "min_intensity", "use 0 or a small positive value");
}

void CheckCapture(const Capture& capture) {
  const size_t m = capture.images.size();
  auto name = [&](size_t i) {
    return i < capture.image_paths.size() ? capture.image_paths[i] : "image " + std::to_string(i);
  };
  if (m < 3) {
    throw Error("photometric stereo needs at least 3 images, got " + std::to_string(m), {},
                "capture one image per light, with 3 or more lights");
  }
  if (capture.light_directions.size() != m || capture.light_intensities.size() != m) {
    throw Error("got " + std::to_string(m) + " images but " +
                    std::to_string(capture.light_directions.size()) + " light directions and " +
                    std::to_string(capture.light_intensities.size()) + " light intensities",
                {}, "give exactly one light direction and intensity per image");
  }
  const cv::Size size = capture.images[0].size();
  const int type = capture.images[0].type();
  for (size_t i = 0; i < m; ++i) {
    const cv::Mat& img = capture.images[i];
    if (img.type() != CV_32FC1 && img.type() != CV_32FC3) {
      throw Error("image is not linear float grey or colour", name(i),
                  "read captures with image::ReadLinear");
    }
    if (img.size() != size) {
      throw Error("image is " + std::to_string(img.cols) + "x" + std::to_string(img.rows) +
                      " but the first is " + std::to_string(size.width) + "x" +
                      std::to_string(size.height),
                  name(i), "give every image of a capture the same size");
    }
    if (img.type() != type) {
      throw Error("image has " + std::to_string(img.channels()) + " channels but the first has " +
                      std::to_string(capture.images[0].channels()),
                  name(i), "use all grey or all colour images");
    }
    const cv::Vec3d& l = capture.light_directions[i];
    if (!(std::abs(cv::norm(l) - 1.0) < 1e-3)) {
      throw Error("light direction " + std::to_string(i) + " is not a unit vector", name(i),
                  "normalise the light directions");
    }
    const cv::Vec3d& e = capture.light_intensities[i];
    if (!(e[0] > 0 && e[1] > 0 && e[2] > 0 && std::isfinite(e[0] + e[1] + e[2]))) {
      throw Error("light intensity " + std::to_string(i) + " is not positive", name(i),
                  "give positive (r, g, b) intensities");
    }
  }
  if (!capture.mask.empty() && (capture.mask.size() != size || capture.mask.type() != CV_8UC1)) {
    throw Error("the mask is not a " + std::to_string(size.width) + "x" +
                    std::to_string(size.height) + " 8-bit single-channel image",
                {}, "give a mask of the images' size");
  }
  cv::Mat light_matrix(static_cast<int>(m), 3, CV_64F);
  for (size_t i = 0; i < m; ++i) {
    for (int k = 0; k < 3; ++k) {
      light_matrix.at<double>(static_cast<int>(i), k) = capture.light_directions[i][k];
    }
  }
  cv::Mat singular;
  cv::SVD::compute(light_matrix, singular, cv::SVD::NO_UV);
  if (!(singular.at<double>(2) > 1e-3 * singular.at<double>(0))) {
    throw Error("the light directions are (nearly) coplanar, so normals cannot be solved", {},
                "use lights from at least 3 directions that are not in one plane");
  }
}

SolverResult Solve(const Capture& capture, const SolverOptions& options) {
  options.Check();
  CheckCapture(capture);
  const LightTable table = MakeLightTable(capture);
  const cv::Size size = capture.images[0].size();
  const int m = table.num_lights;
  SolverResult res;
  res.normal = cv::Mat::zeros(size, CV_32FC3);
  res.albedo =
      cv::Mat::zeros(size, table.channels == 3 && options.color_albedo ? CV_32FC3 : CV_32FC1);
  res.residual = cv::Mat::zeros(size, CV_32FC1);
  res.confidence = cv::Mat::zeros(size, CV_32FC1);
  res.valid = cv::Mat::zeros(size, CV_8UC1);

  int drop_dark = static_cast<int>(std::floor(options.dark_fraction * m));
  int drop_bright = static_cast<int>(std::floor(options.bright_fraction * m));
  const int need = std::min(m, options.min_lights);
  // Give back trimmed observations (highlights first, they are rarer) until enough remain.
  while (m - drop_dark - drop_bright < need) {
    if (drop_bright > 0) {
      --drop_bright;
    } else {
      --drop_dark;
    }
  }

  ThreadPool pool(options.threads);
  const bool robust = options.solver == "robust";
  ParallelFor(pool, 0, size.height, [&](int64_t row) {
    const int r = static_cast<int>(row);
    const RowOut out = OutRow(res, capture.mask, r);
    if (robust) {
      SolveRowRobust(capture, table, options, drop_dark, drop_bright, r, out);
    } else {
      SolveRowLambertian(capture, table, options, r, out);
    }
  });
  return res;
}

}  // namespace flawforge::ps
