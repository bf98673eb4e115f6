// The built-in procedural metal surface: brushed, cast and ground finishes.
//
// Each finish is a sum of value-noise layers (value_noise.h) with cells shaped
// like the marks a process leaves: long thin cells along the lay for brushing,
// short thin cells at two angles for grinding, round cells of several sizes for
// the mottling of a casting. Brightness is base_level × (1 + relief), so the
// mean stays at base_level and texture_strength scales only the variation.
#include <algorithm>
#include <cmath>
#include <opencv2/imgproc.hpp>

#include "flawforge/image/value_noise.h"
#include "flawforge/photo/input.h"

namespace flawforge::photo {
namespace {

constexpr double kDegToRad = M_PI / 180.0;

// Adds layers too smooth to need full resolution: `fill` adds them to a
// 1/`factor` size field (with cell sizes divided by `factor`), which is then
// upsampled bilinearly. Saves most of the per-pixel cost of coarse noise.
template <typename Fill>
void AddCoarse(cv::Mat& relief, int factor, Fill&& fill) {
  cv::Mat small((relief.rows + factor - 1) / factor, (relief.cols + factor - 1) / factor, CV_32FC1,
                cv::Scalar(0));
  fill(small, 1.0 / factor);
  cv::Mat up;
  cv::resize(small, up, cv::Size(small.cols * factor, small.rows * factor), 0, 0, cv::INTER_LINEAR);
  relief += up(cv::Rect(0, 0, relief.cols, relief.rows));
}

// Lay lines: fine streaks along the lay at three widths, plus a slow sheen.
void AddBrushed(cv::Mat& relief, double lay_rad, const Rng& rng) {
  image::AddValueNoise(relief, lay_rad, 90.0, 1.1, 0.55f, rng, 1);
  image::AddValueNoise(relief, lay_rad, 260.0, 2.8, 0.38f, rng, 2);
  AddCoarse(relief, 4, [&](cv::Mat& small, double s) {
    image::AddValueNoise(small, lay_rad, 700.0 * s, 10.0 * s, 0.25f, rng, 3);
    image::AddValueNoise(small, 0.0, 160.0 * s, 160.0 * s, 0.15f, rng, 4);
  });
  image::AddPixelNoise(relief, 0.12f, rng, 5);
}

// Blotchy mottling of several sizes, a rough grain, and small dark pores.
void AddCast(cv::Mat& relief, Rng& rng) {
  AddCoarse(relief, 4, [&](cv::Mat& small, double s) {
    cv::Mat blotch(small.size(), CV_32FC1, cv::Scalar(0));
    image::AddValueNoise(blotch, 0.0, 120.0 * s, 120.0 * s, 0.55f, rng, 1);
    image::AddValueNoise(blotch, 0.7, 50.0 * s, 50.0 * s, 0.35f, rng, 2);
    image::AddValueNoise(blotch, 1.3, 21.0 * s, 21.0 * s, 0.25f, rng, 3);
    // A soft threshold turns smooth noise into patches with edges, as oxide
    // scale and sand marks look on a casting.
    for (int y = 0; y < blotch.rows; ++y) {
      const float* b = blotch.ptr<float>(y);
      float* out = small.ptr<float>(y);
      for (int x = 0; x < blotch.cols; ++x) out[x] += 0.7f * std::tanh(2.5f * b[x]);
    }
  });
  image::AddValueNoise(relief, 0.4, 6.0, 6.0, 0.22f, rng, 4);
  image::AddValueNoise(relief, 1.1, 2.3, 2.3, 0.22f, rng, 5);
  image::AddPixelNoise(relief, 0.20f, rng, 6);
  // Pores: a few per 10^4 px, dark round spots a pixel or three across.
  const double area = static_cast<double>(relief.total());
  const int num_pores = static_cast<int>(area / 2000.0 * (0.6 + 0.8 * rng.Uniform()));
  for (int k = 0; k < num_pores; ++k) {
    const double cx = rng.Uniform(0, relief.cols), cy = rng.Uniform(0, relief.rows);
    const double radius = 0.6 + 2.0 * rng.Uniform() * rng.Uniform();
    const float darkness = static_cast<float>(1.5 + 2.0 * rng.Uniform());
    const int r = static_cast<int>(std::ceil(2.5 * radius));
    for (int y = std::max(0, static_cast<int>(cy) - r);
         y <= std::min(relief.rows - 1, static_cast<int>(cy) + r); ++y) {
      float* row = relief.ptr<float>(y);
      for (int x = std::max(0, static_cast<int>(cx) - r);
           x <= std::min(relief.cols - 1, static_cast<int>(cx) + r); ++x) {
        const double dx = x + 0.5 - cx, dy = y + 0.5 - cy;
        const double t = (dx * dx + dy * dy) / (radius * radius);
        row[x] -= darkness * static_cast<float>(std::exp(-t));
      }
    }
  }
}

// Grinding marks: short fine scratches at two angles around the lay.
void AddGround(cv::Mat& relief, double lay_rad, Rng& rng) {
  const double spread = (10.0 + 12.0 * rng.Uniform()) * kDegToRad;
  image::AddValueNoise(relief, lay_rad + spread, 60.0, 1.0, 0.50f, rng, 1);
  image::AddValueNoise(relief, lay_rad - spread, 60.0, 1.0, 0.50f, rng, 2);
  image::AddValueNoise(relief, lay_rad, 150.0, 3.0, 0.25f, rng, 3);
  AddCoarse(relief, 4, [&](cv::Mat& small, double s) {
    image::AddValueNoise(small, 0.0, 130.0 * s, 130.0 * s, 0.15f, rng, 4);
  });
  image::AddPixelNoise(relief, 0.15f, rng, 5);
}

}  // namespace

cv::Mat MakeProceduralSurface(const ProceduralOptions& o, Rng& rng) {
  o.Check();
  const double lay_rad = o.lay_angle_deg.Sample(rng) * kDegToRad;
  // A fork keeps the texture lattices apart from the sequential draws above.
  Rng texture_rng = rng.Fork(1);
  cv::Mat relief(o.height, o.width, CV_32FC1, cv::Scalar(0));
  double scale = 0.0;  // relief amplitude at texture_strength 1
  if (o.finish == "brushed") {
    AddBrushed(relief, lay_rad, texture_rng);
    scale = 0.20;
  } else if (o.finish == "cast") {
    AddCast(relief, texture_rng);
    scale = 0.22;
  } else {
    AddGround(relief, lay_rad, texture_rng);
    scale = 0.20;
  }
  // Coarse layers have few cells on a small image; removing their sample mean
  // keeps the image mean at base_level whatever the size.
  relief -= cv::mean(relief)[0];
  const float gain = static_cast<float>(scale * o.texture_strength);
  const float level = static_cast<float>(o.base_level);
  cv::Mat gray(relief.size(), CV_32FC1);
  for (int y = 0; y < relief.rows; ++y) {
    const float* r = relief.ptr<float>(y);
    float* g = gray.ptr<float>(y);
    for (int x = 0; x < relief.cols; ++x)
      g[x] = std::clamp(level * (1.0f + gain * r[x]), 0.0f, 1.0f);
  }
  if (!o.color) return gray;
  cv::Mat out(gray.size(), CV_32FC3);
  const float tb = static_cast<float>(o.tint_bgr[0]), tg = static_cast<float>(o.tint_bgr[1]),
              tr = static_cast<float>(o.tint_bgr[2]);
  for (int y = 0; y < gray.rows; ++y) {
    const float* g = gray.ptr<float>(y);
    cv::Vec3f* p = out.ptr<cv::Vec3f>(y);
    for (int x = 0; x < gray.cols; ++x) {
      p[x] = cv::Vec3f(std::min(1.0f, g[x] * tb), std::min(1.0f, g[x] * tg),
                       std::min(1.0f, g[x] * tr));
    }
  }
  return out;
}

}  // namespace flawforge::photo
