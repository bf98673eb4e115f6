#include "flawforge/ps/solver.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <numeric>
#include <string>

#include "flawforge/ps/material_solver.h"
#include "flawforge/ps/solver_internal.h"
#include "flawforge/util/error.h"
#include "flawforge/util/huge_pages.h"
#include "flawforge/util/thread_pool.h"
namespace flawforge::ps {
namespace solver_internal {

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
    t.gram[0] += l[0] * l[0], t.gram[1] += l[0] * l[1], t.gram[2] += l[0] * l[2];
    t.gram[3] += l[1] * l[1], t.gram[4] += l[1] * l[2], t.gram[5] += l[2] * l[2];
    const cv::Vec3d& e = capture.light_intensities[i];  // (r, g, b)
    // The images' scale to linear values is folded into the normalisation.
    const double scale = capture.image_scale;
    if (t.channels == 1) {
      // A grey camera sees the light's luminance.
      const double grey = kLumaR * e[0] + kLumaG * e[1] + kLumaB * e[2];
      t.inv_intensity.push_back(static_cast<float>(scale / grey));
      t.luma_coeff.push_back(static_cast<float>(scale / grey));
    } else {
      for (int c = 0; c < 3; ++c) {
        const double ec = e[2 - c];  // BGR channel c is RGB component 2 - c
        t.inv_intensity.push_back(static_cast<float>(scale / ec));
        t.luma_coeff.push_back(static_cast<float>(luma_bgr[c] * scale / ec));
      }
    }
  }
  return t;
}

}  // namespace solver_internal

namespace {

using solver_internal::LightTable;
using solver_internal::MakeLightTable;
using solver_internal::OutRow;
using solver_internal::RowOut;
using solver_internal::SolveRowLambertian;
using solver_internal::SolveRowRobust;

// Outputs of at least this many bytes are written with non-temporal stores.
constexpr size_t kStreamOutputBytes = size_t{16} << 20;

}  // namespace

void SolverOptions::Check() const {
  FF_CHECK_OPTION(solver == "lambertian" || solver == "robust" || solver == "material", "solver",
                  "use 'lambertian', 'robust' or 'material'");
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
  FF_CHECK_OPTION(material_shadow_ratio >= 0.0 && material_shadow_ratio < 1.0,
                  "material_shadow_ratio",
                  "use a fraction in [0, 1), e.g. 0.3 (0: no shadow test)");
  FF_CHECK_OPTION(material_iterations >= 0, "material_iterations",
                  "use 0 (lookup only) or e.g. 12");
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
  if (!(capture.image_scale > 0.0 && std::isfinite(capture.image_scale))) {
    throw Error("the images' scale to linear values is not a positive number", {},
                "give image_scale > 0, e.g. 1 / 65535 for 16-bit codes");
  }
  const cv::Size size = capture.images[0].size();
  const int type = capture.images[0].type();
  for (size_t i = 0; i < m; ++i) {
    const cv::Mat& img = capture.images[i];
    if (img.type() != CV_32FC1 && img.type() != CV_32FC3 && img.type() != CV_16UC1 &&
        img.type() != CV_16UC3) {
      throw Error("image is neither linear float nor 16-bit, grey or colour", name(i),
                  "read captures with image::ReadLinear, or keep 16-bit codes with image_scale");
    }
    if (img.size() != size) {
      throw Error("image is " + std::to_string(img.cols) + "x" + std::to_string(img.rows) +
                      " but the first is " + std::to_string(size.width) + "x" +
                      std::to_string(size.height),
                  name(i), "give every image of a capture the same size");
    }
    if (img.type() != type) {
      throw Error(img.depth() != capture.images[0].depth()
                      ? "image is " + std::string(img.depth() == CV_16U ? "16-bit" : "float") +
                            " but the first is " +
                            (capture.images[0].depth() == CV_16U ? "16-bit" : "float")
                      : "image has " + std::to_string(img.channels()) +
                            " channels but the first has " +
                            std::to_string(capture.images[0].channels()),
                  name(i), "use all grey or all colour images, all float or all 16-bit");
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
  if (options.solver == "material") return SolveMaterial(capture, options);
  CheckCapture(capture);
  LightTable table = MakeLightTable(capture);
  table.signal_floor = static_cast<float>(SignalFloor(capture, options));
  const cv::Size size = capture.images[0].size();
  const int m = table.num_lights;
  const bool robust = options.solver == "robust";
  const bool codes = capture.images[0].depth() == CV_16U;
  SolverResult res;
  // The least-squares solver writes every pixel; the robust one only those it solves.
  auto make = [&](int type) {
    cv::Mat mat = MakeHugePageMat(size, type);
    if (robust) mat.setTo(0);
    return mat;
  };
  res.normal = make(CV_32FC3);
  res.albedo = make(table.channels == 3 && options.color_albedo ? CV_32FC3 : CV_32FC1);
  res.residual = make(CV_32FC1);
  res.confidence = make(CV_32FC1);
  res.valid = make(CV_8UC1);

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

  // Outputs far larger than the caches are streamed to memory (RowOut::stream).
  const size_t out_bytes = static_cast<size_t>(size.area()) *
                           (res.normal.elemSize() + res.albedo.elemSize() + 2 * sizeof(float) + 1);
  const bool stream = !robust && out_bytes >= kStreamOutputBytes && options.stream_outputs;

  ThreadPool pool(options.threads);
  ParallelFor(pool, 0, size.height, [&](int64_t row) {
    const int r = static_cast<int>(row);
    RowOut out = OutRow(res, capture.mask, r);
    out.stream = stream;
    if (robust) {
      if (codes) {
        SolveRowRobust<uint16_t>(capture, table, options, drop_dark, drop_bright, r, out);
      } else {
        SolveRowRobust<float>(capture, table, options, drop_dark, drop_bright, r, out);
      }
    } else if (codes) {
      SolveRowLambertian<uint16_t>(capture, table, options, r, out);
    } else {
      SolveRowLambertian<float>(capture, table, options, r, out);
    }
  });
  return res;
}

double SignalFloor(const Capture& capture, const SolverOptions& options) {
  double sum = 0.0;
  for (const cv::Vec3d& e : capture.light_intensities) {
    sum += kLumaR * e[0] + kLumaG * e[1] + kLumaB * e[2];
  }
  const double mean = capture.light_intensities.empty()
                          ? 1.0
                          : sum / static_cast<double>(capture.light_intensities.size());
  return mean > 0.0 ? options.min_intensity / mean : options.min_intensity;
}

SolveReport ReportSolve(const Capture& capture, const SolverResult& result,
                        const SolverOptions& options) {
  const solver_internal::LightTable table = solver_internal::MakeLightTable(capture);
  const cv::Size size = capture.images[0].size();
  const int m = table.num_lights, nc = table.channels;
  const bool codes = capture.images[0].depth() == CV_16U;
  const double floor = SignalFloor(capture, options);
  // Pixels with an observation at the largest 16-bit code, any channel.
  cv::Mat clipped = cv::Mat::zeros(size, CV_8UC1);
  if (codes) {
    for (const cv::Mat& view : capture.images) {
      const cv::Mat img = view.isContinuous() ? view : view.clone();  // reshape needs it
      cv::Mat at_max, any;
      cv::compare(img.reshape(1, img.rows), 65535, at_max, cv::CMP_EQ);
      cv::reduce(at_max.reshape(1, img.rows * img.cols), any, 1, cv::REDUCE_MAX);
      clipped |= any.reshape(1, img.rows);
    }
  }
  SolveReport report;
  report.reason = cv::Mat::zeros(size, CV_8UC1);
  for (int r = 0; r < size.height; ++r) {
    const uint8_t* mask = capture.mask.empty() ? nullptr : capture.mask.ptr<uint8_t>(r);
    const uint8_t* valid = result.valid.ptr<uint8_t>(r);
    const uint8_t* clip = clipped.ptr<uint8_t>(r);
    uint8_t* reason = report.reason.ptr<uint8_t>(r);
    for (int x = 0; x < size.width; ++x) {
      if (mask != nullptr && mask[x] == 0) continue;
      ++report.pixels;
      report.clipped += clip[x] != 0 ? 1 : 0;
      if (valid[x] != 0) {
        ++report.solved;
        continue;
      }
      // Unsolved (few): no signal or no fit, from its brightest observation.
      double ymax = 0.0;
      for (int i = 0; i < m; ++i) {
        const float* lc = &table.luma_coeff[static_cast<size_t>(i) * nc];
        double y = 0.0;
        for (int c = 0; c < nc; ++c) {
          y += lc[c] * (codes ? capture.images[i].ptr<uint16_t>(r)[nc * x + c]
                              : capture.images[i].ptr<float>(r)[nc * x + c]);
        }
        ymax = std::max(ymax, y);
      }
      if (!(ymax > floor)) {
        ++report.dark;
        reason[x] = kUnsolvedDark;
      } else {
        ++report.no_fit;
        reason[x] = kUnsolvedNoFit;
      }
    }
  }
  return report;
}

}  // namespace flawforge::ps
