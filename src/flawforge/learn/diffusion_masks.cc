#include "flawforge/learn/diffusion_masks.h"

#include <algorithm>
#include <cmath>
#include <opencv2/imgproc.hpp>

#include "flawforge/util/error.h"
#include "flawforge/util/rng.h"

namespace flawforge::learn {

void MaskWarpOptions::Check() const {
  recipe::CheckRange(rotate_deg, "rotate_deg", -180, true, 180,
                     "use degrees in [-180, 180], e.g. {uniform: [-20, 20]}");
  recipe::CheckRange(scale, "scale", 0.1, true, 10,
                     "use a size factor, e.g. {uniform: [0.8, 1.25]}");
  FF_CHECK_OPTION(elastic_px >= 0 && elastic_px <= 50, "elastic_px", "use 0..50 pixels (0 = none)");
  FF_CHECK_OPTION(elastic_cell_px >= 2 && elastic_cell_px <= 500, "elastic_cell_px",
                  "use 2..500 pixels");
}

namespace {

// A smooth random field in [-1, 1]-ish of `size`: normals on a grid of
// `cell` pixels, interpolated bicubically.
cv::Mat SmoothField(cv::Size size, double cell, Rng& rng) {
  const int gw = std::max(2, static_cast<int>(std::ceil(size.width / cell)) + 1);
  const int gh = std::max(2, static_cast<int>(std::ceil(size.height / cell)) + 1);
  cv::Mat grid(gh, gw, CV_32FC1);
  for (int y = 0; y < gh; ++y) {
    for (int x = 0; x < gw; ++x) grid.at<float>(y, x) = static_cast<float>(rng.Normal());
  }
  cv::Mat field;
  cv::resize(grid, field, size, 0, 0, cv::INTER_CUBIC);
  return field;
}

// `mask` cut to its bounding box; an empty mask stays one pixel.
cv::Mat CutToBox(const cv::Mat& mask) {
  const cv::Rect box = cv::boundingRect(mask);
  if (box.empty()) return cv::Mat(1, 1, CV_8UC1, cv::Scalar(255));
  return mask(box).clone();
}

}  // namespace

WarpedMask WarpMask(const TrainingMask& m, const MaskWarpOptions& o, Rng& rng) {
  FF_CHECK(m.mask.type() == CV_8UC1 && !m.mask.empty());
  WarpedMask w;
  w.left = m.left;
  w.right = m.right;
  w.top = m.top;
  w.bottom = m.bottom;
  cv::Mat mask = m.mask;
  const uint32_t bits = rng.NextU32();
  if (o.flip && (bits & 1u) != 0) {
    cv::flip(mask, mask, 1);
    std::swap(w.left, w.right);
  }
  if (o.flip && (bits & 2u) != 0) {
    cv::flip(mask, mask, 0);
    std::swap(w.top, w.bottom);
  }
  const bool edge = w.left || w.right || w.top || w.bottom;
  const double angle = edge ? 0.0 : o.rotate_deg.Sample(rng);
  const double scale = o.scale.Sample(rng);
  cv::Mat f;
  mask.convertTo(f, CV_32F, 1.0 / 255.0);
  // The affine map about the mask's centre, into a canvas that holds all of it
  // (and room for the elastic displacement).
  const double a = angle * 3.14159265358979323846 / 180.0;
  const double c = std::abs(std::cos(a)) * scale, s = std::abs(std::sin(a)) * scale;
  const int margin = static_cast<int>(std::ceil(o.elastic_px)) + 2;
  const cv::Size canvas(static_cast<int>(std::ceil(f.cols * c + f.rows * s)) + 2 * margin,
                        static_cast<int>(std::ceil(f.cols * s + f.rows * c)) + 2 * margin);
  cv::Mat affine =
      cv::getRotationMatrix2D(cv::Point2f(0.5f * (f.cols - 1), 0.5f * (f.rows - 1)), angle, scale);
  affine.at<double>(0, 2) += 0.5 * (canvas.width - f.cols);
  affine.at<double>(1, 2) += 0.5 * (canvas.height - f.rows);
  cv::Mat warped;
  cv::warpAffine(f, warped, affine, canvas, cv::INTER_LINEAR, cv::BORDER_CONSTANT, cv::Scalar(0));
  if (edge) {
    // Scaling about the centre moves the touching sides: cut the canvas at
    // the scaled mask's own bounds on those sides, so the mask still reaches them.
    const cv::Rect box = cv::boundingRect(warped > 0.5f);
    int x0 = 0, y0 = 0, x1 = canvas.width, y1 = canvas.height;
    if (w.left) x0 = box.x;
    if (w.right) x1 = box.x + box.width;
    if (w.top) y0 = box.y;
    if (w.bottom) y1 = box.y + box.height;
    if (!box.empty()) warped = warped(cv::Rect(x0, y0, x1 - x0, y1 - y0)).clone();
  }
  if (o.elastic_px > 0) {
    cv::Mat dx = SmoothField(warped.size(), o.elastic_cell_px, rng) * o.elastic_px;
    cv::Mat dy = SmoothField(warped.size(), o.elastic_cell_px, rng) * o.elastic_px;
    // No displacement across a touching border, so that the mask keeps it.
    for (int y = 0; y < warped.rows; ++y) {
      for (int x = 0; x < warped.cols; ++x) {
        const double reach = std::max(1.0, 2.0 * o.elastic_px);
        double fade = 1.0;
        if (w.left) fade = std::min(fade, x / reach);
        if (w.right) fade = std::min(fade, (warped.cols - 1 - x) / reach);
        if (w.top) fade = std::min(fade, y / reach);
        if (w.bottom) fade = std::min(fade, (warped.rows - 1 - y) / reach);
        fade = std::clamp(fade, 0.0, 1.0);
        dx.at<float>(y, x) = static_cast<float>(x + fade * dx.at<float>(y, x));
        dy.at<float>(y, x) = static_cast<float>(y + fade * dy.at<float>(y, x));
      }
    }
    cv::Mat moved;
    cv::remap(warped, moved, dx, dy, cv::INTER_LINEAR, cv::BORDER_REPLICATE);
    warped = moved;
  }
  w.mask = CutToBox(warped > 0.5f);
  return w;
}

cv::Mat RandomMask(cv::Size size, const std::vector<TrainingMask>& masks, Rng& rng) {
  cv::Mat out = cv::Mat::zeros(size, CV_8UC1);
  const int kinds = masks.empty() ? 3 : 4;
  const int kind = rng.UniformIndex(kinds);
  const double side = std::min(size.width, size.height);
  if (kind == 0) {
    const cv::Point2d c(rng.Uniform(0.2, 0.8) * size.width, rng.Uniform(0.2, 0.8) * size.height);
    const cv::Size2d axes(rng.Uniform(1.5, side / 3.0), rng.Uniform(1.5, side / 3.0));
    cv::ellipse(out, cv::RotatedRect(c, axes * 2.0, static_cast<float>(rng.Uniform(0, 180))),
                cv::Scalar(255), cv::FILLED);
  } else if (kind == 1) {
    std::vector<cv::Point> pts;
    const int n = 2 + rng.UniformIndex(3);
    pts.reserve(static_cast<size_t>(n));
    for (int i = 0; i < n; ++i) {
      pts.emplace_back(static_cast<int>(rng.Uniform(0.1, 0.9) * size.width),
                       static_cast<int>(rng.Uniform(0.1, 0.9) * size.height));
    }
    cv::polylines(out, pts, false, cv::Scalar(255), 1 + rng.UniformIndex(4));
  } else if (kind == 2) {
    const cv::Mat field = SmoothField(size, rng.Uniform(0.15, 0.5) * side, rng);
    // A threshold that keeps 3-30 % of the window.
    const double keep = rng.Uniform(0.03, 0.3);
    std::vector<float> v(field.begin<float>(), field.end<float>());
    const size_t k = static_cast<size_t>((1.0 - keep) * static_cast<double>(v.size() - 1));
    std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(k), v.end());
    out = field > v[k];
  } else {
    const TrainingMask& m = masks[rng.UniformInt(masks.size())];
    TrainingMask free = m;  // placed anywhere in the window, not against a border
    free.left = free.right = free.top = free.bottom = false;
    const WarpedMask w = WarpMask(free, MaskWarpOptions{}, rng);
    const cv::Point at(static_cast<int>(rng.Uniform(0, size.width)) - w.mask.cols / 2,
                       static_cast<int>(rng.Uniform(0, size.height)) - w.mask.rows / 2);
    const cv::Rect dst = cv::Rect(at, w.mask.size()) & cv::Rect(cv::Point(0, 0), size);
    if (!dst.empty()) w.mask(dst - at).copyTo(out(dst));
  }
  if (cv::countNonZero(out) == 0) {
    cv::circle(out, cv::Point(size.width / 2, size.height / 2), std::max(1, size.width / 8),
               cv::Scalar(255), cv::FILLED);
  }
  return out;
}

}  // namespace flawforge::learn
