// Test helpers: analytic photometric-stereo scenes (spheres and height fields
// rendered in closed form), shared by the ps tests. Header-only, tests only.
#pragma once

#include <algorithm>
#include <cmath>
#include <numbers>
#include <opencv2/core.hpp>
#include <vector>

#include "flawforge/ps/solver.h"

namespace flawforge::ps::testing {

// A ring of `count` lights at alternating elevations (degrees), evenly spread in azimuth.
inline std::vector<cv::Vec3d> RingLights(int count, double elevation_a_deg,
                                         double elevation_b_deg) {
  std::vector<cv::Vec3d> lights;
  for (int i = 0; i < count; ++i) {
    const double az = 2.0 * std::numbers::pi * (i + 0.25) / count;
    const double el = (i % 2 == 0 ? elevation_a_deg : elevation_b_deg) * std::numbers::pi / 180.0;
    lights.emplace_back(std::cos(el) * std::cos(az), std::cos(el) * std::sin(az), std::sin(el));
  }
  return lights;
}

// Ground-truth normals of a sphere of `radius_px` centred in a size x size image
// (camera frame, y up); (0, 0, 0) outside. Also fills `mask`.
inline cv::Mat SphereNormals(int size, double radius_px, cv::Mat* mask) {
  cv::Mat n = cv::Mat::zeros(size, size, CV_32FC3);
  *mask = cv::Mat::zeros(size, size, CV_8UC1);
  for (int r = 0; r < size; ++r) {
    for (int c = 0; c < size; ++c) {
      const double x = (c + 0.5 - size / 2.0) / radius_px, y = -(r + 0.5 - size / 2.0) / radius_px;
      const double rr = x * x + y * y;
      if (rr >= 0.98) continue;  // leave out the grazing rim
      n.at<cv::Vec3f>(r, c) = cv::Vec3f(static_cast<float>(x), static_cast<float>(y),
                                        static_cast<float>(std::sqrt(1.0 - rr)));
      mask->at<uint8_t>(r, c) = 255;
    }
  }
  return n;
}

// The capture `cap` (float images) quantised to 16-bit codes: `codes` holds
// CV_16U images with image_scale = (the brightest value, over 60000) so that
// no code clips, and `floats` the same codes times that scale as float images
// (image_scale 1): both describe the same linear values.
inline void QuantiseCapture(const Capture& cap, Capture* codes, Capture* floats) {
  double vmax = 0.0;
  for (const cv::Mat& img : cap.images) {
    double lo = 0.0, hi = 0.0;
    cv::minMaxLoc(img.reshape(1), &lo, &hi);
    vmax = std::max(vmax, hi);
  }
  const double scale = vmax / 60000.0;
  *codes = cap;
  *floats = cap;
  codes->images.clear();
  floats->images.clear();
  codes->image_scale = scale;
  floats->image_scale = 1.0;
  for (const cv::Mat& img : cap.images) {
    cv::Mat c, f;
    img.convertTo(c, CV_MAKETYPE(CV_16U, img.channels()), 1.0 / scale);
    c.convertTo(f, CV_MAKETYPE(CV_32F, img.channels()), scale);
    codes->images.push_back(c);
    floats->images.push_back(f);
  }
}

// Renders a Lambertian capture of a normal map: albedo * max(0, n.l) * intensity,
// plus an optional Blinn-Phong highlight ks * max(0, n.h)^shininess (viewer +z).
// `albedo_bgr` with 3 channels gives colour images, with 1 grey ones.
inline Capture RenderCapture(const cv::Mat& normal, const cv::Mat& mask,
                             const std::vector<cv::Vec3d>& lights,
                             const std::vector<cv::Vec3d>& intensities_rgb,
                             const std::vector<float>& albedo_bgr, double ks = 0.0,
                             double shininess = 50.0) {
  Capture cap;
  const int nc = static_cast<int>(albedo_bgr.size());
  for (size_t i = 0; i < lights.size(); ++i) {
    const cv::Vec3d& l = lights[i];
    cv::Vec3d h = l + cv::Vec3d(0, 0, 1);
    h /= cv::norm(h);
    cv::Mat img = cv::Mat::zeros(normal.size(), CV_MAKETYPE(CV_32F, nc));
    for (int r = 0; r < normal.rows; ++r) {
      for (int c = 0; c < normal.cols; ++c) {
        const cv::Vec3d n(normal.at<cv::Vec3f>(r, c));
        const double shade = std::max(0.0, n.dot(l));
        const double spec = shade > 0.0 ? ks * std::pow(std::max(0.0, n.dot(h)), shininess) : 0.0;
        for (int k = 0; k < nc; ++k) {
          const double e = nc == 1
                               ? (0.2126 * intensities_rgb[i][0] + 0.7152 * intensities_rgb[i][1] +
                                  0.0722 * intensities_rgb[i][2])
                               : intensities_rgb[i][2 - k];
          img.ptr<float>(r)[nc * c + k] = static_cast<float>(e * (albedo_bgr[k] * shade + spec));
        }
      }
    }
    cap.images.push_back(img);
  }
  cap.light_directions = lights;
  cap.light_intensities = intensities_rgb;
  cap.mask = mask.clone();
  return cap;
}

// Normals of a height field z (CV_64FC1, same unit as `pixel_size`) whose
// analytic gradients (dz/dx, dz/dy in the y-up frame) are given.
inline cv::Mat NormalsFromGradients(const cv::Mat& zx, const cv::Mat& zy) {
  cv::Mat n(zx.size(), CV_32FC3);
  for (int r = 0; r < zx.rows; ++r) {
    for (int c = 0; c < zx.cols; ++c) {
      cv::Vec3d v(-zx.at<double>(r, c), -zy.at<double>(r, c), 1.0);
      v /= cv::norm(v);
      n.at<cv::Vec3f>(r, c) = cv::Vec3f(v);
    }
  }
  return n;
}

}  // namespace flawforge::ps::testing
