// fit-textures' pixels -> texels: each fitted pixel lands on the texel under
// its UV; texels take the mean of their pixels, holes up to 2 texels wide
// are filled from their neighbours, texels no pixel sees keep the prior.
#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <vector>

#include "flawforge/fit/texture_fit_internal.h"

namespace flawforge::fit::texture_fit_internal {
namespace {

float MedianOf(std::vector<float> v) {
  if (v.empty()) return 0.0f;
  const size_t mid = v.size() / 2;
  std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(mid), v.end());
  return v[mid];
}

// Wrapped fractional part in [0, 1).
float Wrap(float t) {
  const float f = t - std::floor(t);
  return f >= 1.0f ? 0.0f : f;
}

// The texture size: options' width and height, or where 0 one texel per
// pixel from the median UV distance between neighbouring part pixels.
void TextureSize(const std::vector<uint8_t>& fitted, const render::AovImages& aov,
                 const TextureFitOptions& options, float uv_scale, int* tw, int* th) {
  const int w = aov.mask.cols, h = aov.mask.rows;
  std::vector<float> du, dv;
  for (int y = 0; y < h; ++y) {
    for (int x = 0; x < w; ++x) {
      const size_t px = static_cast<size_t>(y) * static_cast<size_t>(w) + static_cast<size_t>(x);
      if (!fitted[px]) continue;
      const cv::Vec2f uv = aov.uv.at<cv::Vec2f>(y, x);
      if (x + 1 < w && aov.mask.at<uint8_t>(y, x + 1) != 0) {
        const cv::Vec2f n = aov.uv.at<cv::Vec2f>(y, x + 1);
        du.push_back(std::hypot(n[0] - uv[0], n[1] - uv[1]) * uv_scale);
      }
      if (y + 1 < h && aov.mask.at<uint8_t>(y + 1, x) != 0) {
        const cv::Vec2f n = aov.uv.at<cv::Vec2f>(y + 1, x);
        dv.push_back(std::hypot(n[0] - uv[0], n[1] - uv[1]) * uv_scale);
      }
    }
  }
  *tw = options.texture_width;
  *th = options.texture_height;
  const auto auto_size = [](const std::vector<float>& d) {
    const float m = MedianOf(d);
    return m > 0.0f ? std::clamp(static_cast<int>(std::lround(1.0 / m)), 1, 8192) : 256;
  };
  if (*tw == 0) *tw = auto_size(du);
  if (*th == 0) *th = auto_size(dv);
}

// Per texel: the sums of its pixels' fitted values (BGR colour, roughness,
// metallic) and how many pixels (or 1 for a filled hole).
struct TexelSums {
  cv::Mat color, roughness, metallic, count;
};

// Splats pixels onto texels in a fixed order (deterministic sums).
TexelSums Splat(const std::vector<PixelFit>& fits, const std::vector<uint8_t>& fitted,
                const render::AovImages& aov, float uv_scale, int tw, int th) {
  const int w = aov.mask.cols, h = aov.mask.rows;
  TexelSums s{cv::Mat(th, tw, CV_64FC3, cv::Scalar::all(0)), cv::Mat(th, tw, CV_64F, cv::Scalar(0)),
              cv::Mat(th, tw, CV_64F, cv::Scalar(0)), cv::Mat(th, tw, CV_64F, cv::Scalar(0))};
  for (int y = 0; y < h; ++y) {
    for (int x = 0; x < w; ++x) {
      const size_t px = static_cast<size_t>(y) * static_cast<size_t>(w) + static_cast<size_t>(x);
      if (!fitted[px]) continue;
      const cv::Vec2f uv = aov.uv.at<cv::Vec2f>(y, x);
      const float u = Wrap(uv[0] * uv_scale), v = Wrap(uv[1] * uv_scale);
      const int tx = std::clamp(static_cast<int>(u * static_cast<float>(tw)), 0, tw - 1);
      const int ty = std::clamp(static_cast<int>((1.0f - v) * static_cast<float>(th)), 0, th - 1);
      const PixelFit& f = fits[px];
      s.color.at<cv::Vec3d>(ty, tx) += cv::Vec3d(f.color[2], f.color[1], f.color[0]);
      s.roughness.at<double>(ty, tx) += f.roughness;
      s.metallic.at<double>(ty, tx) += f.metallic;
      s.count.at<double>(ty, tx) += 1.0;
    }
  }
  return s;
}

// Two passes of hole filling: an empty texel with observed (or filled)
// neighbours takes their mean; marked 128 in `coverage`.
void FillHoles(TexelSums* s, cv::Mat* coverage) {
  const int tw = s->count.cols, th = s->count.rows;
  for (int pass = 0; pass < 2; ++pass) {
    const cv::Mat c0 = s->color.clone(), r0 = s->roughness.clone(), m0 = s->metallic.clone(),
                  n0 = s->count.clone();
    for (int y = 0; y < th; ++y) {
      for (int x = 0; x < tw; ++x) {
        if (n0.at<double>(y, x) > 0.0) continue;
        cv::Vec3d c(0, 0, 0);
        double r = 0, m = 0, n = 0;
        for (int dy = -1; dy <= 1; ++dy) {
          for (int dx = -1; dx <= 1; ++dx) {
            const int yy = y + dy, xx = x + dx;
            if (yy < 0 || yy >= th || xx < 0 || xx >= tw) continue;
            const double nn = n0.at<double>(yy, xx);
            if (nn <= 0.0) continue;
            c += c0.at<cv::Vec3d>(yy, xx) / nn;
            r += r0.at<double>(yy, xx) / nn;
            m += m0.at<double>(yy, xx) / nn;
            n += 1.0;
          }
        }
        // At least two neighbours: a hole between observed texels, not the
        // edge of the observed region growing outward.
        if (n < 2.0) continue;
        s->color.at<cv::Vec3d>(y, x) = c / n;
        s->roughness.at<double>(y, x) = r / n;
        s->metallic.at<double>(y, x) = m / n;
        s->count.at<double>(y, x) = 1.0;
        coverage->at<uint8_t>(y, x) = 128;
      }
    }
  }
}

}  // namespace

void MapsFromPixels(const std::vector<PixelFit>& fits, const std::vector<uint8_t>& fitted,
                    const render::AovImages& aov, const render::Material& material,
                    const TextureFitOptions& options, float uv_scale, TextureFitResult* result) {
  int tw = 0, th = 0;
  TextureSize(fitted, aov, options, uv_scale, &tw, &th);
  TexelSums sums = Splat(fits, fitted, aov, uv_scale, tw, th);
  result->coverage = cv::Mat(th, tw, CV_8U, cv::Scalar(0));
  int64_t covered = 0;
  for (int y = 0; y < th; ++y) {
    for (int x = 0; x < tw; ++x) {
      if (sums.count.at<double>(y, x) > 0.0) {
        result->coverage.at<uint8_t>(y, x) = 255;
        ++covered;
      }
    }
  }
  result->coverage_fraction = static_cast<double>(covered) / (static_cast<double>(tw) * th);
  FillHoles(&sums, &result->coverage);

  const Rgb prior_c = material.type == render::MaterialType::kConductor ? material.conductor_f0
                                                                        : material.base_color;
  result->base_color = cv::Mat(th, tw, CV_32FC3);
  result->roughness = cv::Mat(th, tw, CV_32F);
  if (options.fit_metallic && material.type == render::MaterialType::kPrincipled) {
    result->metallic = cv::Mat(th, tw, CV_32F);
  }
  for (int y = 0; y < th; ++y) {
    for (int x = 0; x < tw; ++x) {
      const double n = sums.count.at<double>(y, x);
      if (n > 0.0) {
        const cv::Vec3d c = sums.color.at<cv::Vec3d>(y, x) / n;
        result->base_color.at<cv::Vec3f>(y, x) =
            cv::Vec3f(static_cast<float>(c[0]), static_cast<float>(c[1]), static_cast<float>(c[2]));
        result->roughness.at<float>(y, x) = static_cast<float>(sums.roughness.at<double>(y, x) / n);
        if (!result->metallic.empty()) {
          result->metallic.at<float>(y, x) = static_cast<float>(sums.metallic.at<double>(y, x) / n);
        }
      } else {
        result->base_color.at<cv::Vec3f>(y, x) = cv::Vec3f(prior_c[2], prior_c[1], prior_c[0]);
        result->roughness.at<float>(y, x) = material.roughness;
        if (!result->metallic.empty()) result->metallic.at<float>(y, x) = material.metallic;
      }
    }
  }
}

}  // namespace flawforge::fit::texture_fit_internal
