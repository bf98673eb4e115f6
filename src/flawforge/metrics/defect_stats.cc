#include "flawforge/metrics/defect_stats.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>
#include <opencv2/imgproc.hpp>

#include "flawforge/image/io.h"
#include "flawforge/util/error.h"

namespace flawforge::metrics {
namespace {

cv::Mat Luminance(const cv::Mat& image) {
  FF_CHECK(image.depth() == CV_32F && (image.channels() == 1 || image.channels() == 3));
  if (image.channels() == 1) return image;
  cv::Mat grey;
  cv::cvtColor(image, grey, cv::COLOR_BGR2GRAY);
  return grey;
}

cv::Mat Disc(int radius) {
  return cv::getStructuringElement(cv::MORPH_ELLIPSE, {2 * radius + 1, 2 * radius + 1});
}

// Value at quantile q of `v` (sorted in place), linear between order statistics.
double Quantile(std::vector<float>& v, double q) {
  if (v.empty()) return std::numeric_limits<double>::quiet_NaN();
  std::sort(v.begin(), v.end());
  const double pos = q * static_cast<double>(v.size() - 1);
  const auto i = static_cast<size_t>(pos);
  const size_t j = std::min(i + 1, v.size() - 1);
  const double t = pos - static_cast<double>(i);
  return (1.0 - t) * v[i] + t * v[j];
}

void MeanStd(const std::vector<float>& v, double* mean, double* std) {
  double s = 0.0, s2 = 0.0;
  for (float x : v) {
    s += x;
    s2 += static_cast<double>(x) * x;
  }
  const double n = static_cast<double>(v.size());
  *mean = n > 0 ? s / n : 0.0;
  *std = n > 1 ? std::sqrt(std::max(0.0, s2 / n - *mean * *mean)) : 0.0;
}

std::vector<float> Gather(const cv::Mat& values, const cv::Mat& where) {
  std::vector<float> out;
  for (int y = 0; y < values.rows; ++y) {
    const auto* v = values.ptr<float>(y);
    const auto* m = where.ptr<uint8_t>(y);
    for (int x = 0; x < values.cols; ++x) {
      if (m[x] != 0) out.push_back(v[x]);
    }
  }
  return out;
}

}  // namespace

const std::vector<std::string>& DefectStatNames() {
  static const std::vector<std::string> names = {
      "area_px",         "area_mm2",        "elongation",          "solidity",
      "orientation_deg", "border_position", "outline_distance_mm", "contrast",
      "darkness_q10",    "darkness_q50",    "darkness_q90",        "edge_sharpness",
      "texture"};
  return names;
}

std::vector<double> DefectStatValues(const DefectStats& s) {
  return {s.area_px,         s.area_mm2,        s.elongation,          s.solidity,
          s.orientation_deg, s.border_position, s.outline_distance_mm, s.contrast,
          s.darkness_q10,    s.darkness_q50,    s.darkness_q90,        s.edge_sharpness,
          s.texture};
}

void DefectStatsOptions::Check() const {
  FF_CHECK_OPTION(pixel_size_um > 0, "pixel_size_um", "give the pixel size in µm (> 0)");
  FF_CHECK_OPTION(ring_width_radii > 0, "ring_width_radii", "use a positive ring width");
  FF_CHECK_OPTION(min_ring_px >= 1 && max_ring_px >= min_ring_px, "min_ring_px",
                  "use 1 <= min_ring_px <= max_ring_px");
  FF_CHECK_OPTION(ring_gap_px >= 0, "ring_gap_px", "use a gap >= 0");
  FF_CHECK_OPTION(min_ring_pixels >= 1, "min_ring_pixels", "use at least 1");
  FF_CHECK_OPTION(min_region_px >= 1, "min_region_px", "use at least 1");
  FF_CHECK_OPTION(merge_gap_px >= 0, "merge_gap_px", "use a gap >= 0");
}

DefectStats ComputeDefectStats(const cv::Mat& image, const cv::Mat& region,
                               const DefectStatsOptions& options, const cv::Mat& exclude,
                               const cv::Mat& foreground) {
  options.Check();
  FF_CHECK(region.type() == CV_8UC1 && region.size() == image.size());
  DefectStats s;
  const cv::Mat inside = region != 0;
  const cv::Moments m = cv::moments(inside, true);
  s.area_px = m.m00;
  if (m.m00 <= 0) return s;
  const double mm_per_px = options.pixel_size_um * 1e-3;
  s.area_mm2 = m.m00 * mm_per_px * mm_per_px;

  // Shape from the second moments (+1/12 px² per axis: a pixel is a square,
  // so a one-pixel-wide line has a finite width).
  const double cx = m.m10 / m.m00, cy = m.m01 / m.m00;
  const double a = m.mu20 / m.m00 + 1.0 / 12.0, c = m.mu02 / m.m00 + 1.0 / 12.0;
  const double b = m.mu11 / m.m00;
  const double root = std::sqrt((a - c) * (a - c) / 4.0 + b * b);
  const double l1 = (a + c) / 2.0 + root, l2 = std::max((a + c) / 2.0 - root, 1e-9);
  s.elongation = std::min(100.0, std::sqrt(l1 / l2));
  // Image y points down; the recipes' angles have y up, hence the minus sign.
  double theta = 0.5 * std::atan2(-2.0 * b, a - c) * 180.0 / std::numbers::pi;
  if (theta < 0) theta += 180.0;
  if (theta >= 180.0) theta -= 180.0;
  s.orientation_deg = theta;
  {
    std::vector<cv::Point> points;
    cv::findNonZero(inside, points);
    std::vector<cv::Point> hull;
    cv::convexHull(points, hull);
    // Pixel squares, not centres: the hull of the centres misses half a pixel
    // all round (a one-pixel line would have zero hull area).
    const double hull_area = cv::contourArea(hull) + 0.5 * cv::arcLength(hull, true) + 1.0;
    s.solidity = std::min(1.0, m.m00 / hull_area);
  }
  const cv::Rect box = cv::boundingRect(inside);
  s.touches_border =
      box.x == 0 || box.y == 0 || box.br().x == image.cols || box.br().y == image.rows;
  const double px = cx + 0.5, py = cy + 0.5;
  const double border = std::min(
      {px, py, static_cast<double>(image.cols) - px, static_cast<double>(image.rows) - py});
  s.border_position = std::clamp(border / (0.5 * std::min(image.cols, image.rows)), 0.0, 1.0);
  s.outline_distance_mm = std::numeric_limits<double>::quiet_NaN();
  if (!foreground.empty()) {
    FF_CHECK(foreground.type() == CV_8UC1 && foreground.size() == image.size());
    const cv::Mat fg = foreground != 0;
    cv::Mat in_dist, out_dist;
    cv::distanceTransform(fg, in_dist, cv::DIST_L2, 3);
    cv::distanceTransform(~fg, out_dist, cv::DIST_L2, 3);
    const int ix = std::clamp(static_cast<int>(cx), 0, image.cols - 1);
    const int iy = std::clamp(static_cast<int>(cy), 0, image.rows - 1);
    const double d = fg.at<uint8_t>(iy, ix) != 0 ? in_dist.at<float>(iy, ix)
                                                 : -static_cast<double>(out_dist.at<float>(iy, ix));
    s.outline_distance_mm = d * mm_per_px;
  }

  // The ring: a band around the mask, off other defects.
  const double radius = std::sqrt(m.m00 / std::numbers::pi);
  const int width = std::clamp(static_cast<int>(std::lround(options.ring_width_radii * radius)),
                               options.min_ring_px, options.max_ring_px);
  cv::Mat near, outer;
  if (options.ring_gap_px > 0) {
    cv::dilate(inside, near, Disc(options.ring_gap_px));
  } else {
    near = inside.clone();
  }
  cv::dilate(inside, outer, Disc(options.ring_gap_px + width));
  cv::Mat ring = outer & ~near;
  if (!exclude.empty()) {
    FF_CHECK(exclude.type() == CV_8UC1 && exclude.size() == image.size());
    cv::Mat excl;
    cv::dilate(exclude != 0, excl, Disc(options.ring_gap_px));
    ring &= ~excl;
  }
  if (cv::countNonZero(ring) < options.min_ring_pixels) return s;
  s.has_ring = true;

  const cv::Mat lum = Luminance(image);
  std::vector<float> in_v = Gather(lum, inside), ring_v = Gather(lum, ring);
  double in_mean = 0, in_std = 0, ring_mean = 0, ring_std = 0;
  MeanStd(in_v, &in_mean, &in_std);
  MeanStd(ring_v, &ring_mean, &ring_std);
  const double ref = std::max(ring_mean, 1e-4);
  s.contrast = (in_mean - ring_mean) / ref;
  s.darkness_q10 = Quantile(in_v, 0.1) / ref;
  s.darkness_q50 = Quantile(in_v, 0.5) / ref;
  s.darkness_q90 = Quantile(in_v, 0.9) / ref;
  // Texture: relative std, floored so that a flat synthetic ring does not
  // turn noise into a huge ratio.
  const double floor = 0.005 * ref;
  s.texture = (in_std + floor) / (ring_std + floor);

  // Edge: gradient on the mask's boundary (both sides of it) against the ring's.
  cv::Mat gx, gy, grad;
  cv::Sobel(lum, gx, CV_32F, 1, 0, 3);
  cv::Sobel(lum, gy, CV_32F, 0, 1, 3);
  cv::magnitude(gx, gy, grad);
  cv::Mat grown, shrunk;
  cv::dilate(inside, grown, Disc(1));
  cv::erode(inside, shrunk, Disc(1));
  const cv::Mat boundary = grown & ~shrunk;
  double edge_mean = 0, edge_std = 0, bg_mean = 0, bg_std = 0;
  MeanStd(Gather(grad, boundary), &edge_mean, &edge_std);
  MeanStd(Gather(grad, ring), &bg_mean, &bg_std);
  s.edge_sharpness = (edge_mean + 0.01 * ref) / (bg_mean + 0.01 * ref);
  return s;
}

std::vector<cv::Mat> SplitDefectRegions(const cv::Mat& mask, const DefectStatsOptions& options) {
  options.Check();
  FF_CHECK(mask.type() == CV_8UC1);
  const cv::Mat binary = mask != 0;
  cv::Mat joined = binary.clone();  // not a view: dilate would grow `binary` too
  if (options.merge_gap_px > 0) {
    // Grown by half the gap from both sides, regions that far apart touch.
    const int r = (options.merge_gap_px + 1) / 2;
    cv::dilate(binary, joined, cv::getStructuringElement(cv::MORPH_RECT, {2 * r + 1, 2 * r + 1}));
  }
  cv::Mat labels;
  const int n = cv::connectedComponents(joined, labels, 8, CV_32S);
  std::vector<std::pair<int, cv::Mat>> regions;
  for (int k = 1; k < n; ++k) {
    // The region is the original mask's pixels in this joined component.
    cv::Mat region = (labels == k) & binary;
    const int area = cv::countNonZero(region);
    if (area < options.min_region_px) continue;
    regions.emplace_back(area, std::move(region));
  }
  std::stable_sort(regions.begin(), regions.end(),
                   [](const auto& p, const auto& q) { return p.first > q.first; });
  std::vector<cv::Mat> out;
  out.reserve(regions.size());
  for (auto& [area, region] : regions) out.push_back(std::move(region));
  return out;
}

std::vector<DefectStats> ComputeMaskStats(const cv::Mat& image, const cv::Mat& mask,
                                          const DefectStatsOptions& options,
                                          const cv::Mat& foreground) {
  std::vector<DefectStats> out;
  const cv::Mat all = mask != 0;
  for (const cv::Mat& region : SplitDefectRegions(mask, options)) {
    out.push_back(ComputeDefectStats(image, region, options, all & ~region, foreground));
  }
  return out;
}

cv::Mat DefectCrop(const cv::Mat& image, const cv::Mat& region, int size, double margin) {
  FF_CHECK(size > 0 && region.type() == CV_8UC1 && region.size() == image.size());
  cv::Rect box = cv::boundingRect(region);
  if (box.empty()) box = cv::Rect(0, 0, image.cols, image.rows);
  // A square window around the box, so the crop is not stretched.
  const int side = std::max(box.width, box.height);
  const int pad = std::max(8, static_cast<int>(std::lround(margin * side)));
  const int half = side / 2 + pad;
  const cv::Point centre(box.x + box.width / 2, box.y + box.height / 2);
  const cv::Rect want(centre.x - half, centre.y - half, 2 * half + 1, 2 * half + 1);
  const cv::Rect clip = want & cv::Rect(0, 0, image.cols, image.rows);
  cv::Mat lum;
  if (image.channels() == 3) {
    lum = image(clip).clone();
  } else {
    cv::cvtColor(image(clip), lum, cv::COLOR_GRAY2BGR);
  }
  cv::Mat srgb(lum.size(), CV_8UC3);
  for (int y = 0; y < lum.rows; ++y) {
    const auto* src = lum.ptr<cv::Vec3f>(y);
    auto* dst = srgb.ptr<cv::Vec3b>(y);
    for (int x = 0; x < lum.cols; ++x) {
      for (int ch = 0; ch < 3; ++ch) {
        const float v = image::LinearToSrgb(std::clamp(src[x][ch], 0.0f, 1.0f));
        dst[x][ch] = static_cast<uint8_t>(std::lround(v * 255.0f));
      }
    }
  }
  // Outline in a thin translucent colour, so the defect itself stays visible.
  std::vector<std::vector<cv::Point>> contours;
  cv::findContours(region(clip).clone(), contours, cv::RETR_EXTERNAL, cv::CHAIN_APPROX_NONE);
  cv::Mat scaled;
  const double f = static_cast<double>(size) / std::max(clip.width, clip.height);
  cv::resize(srgb, scaled, {}, f, f, f >= 1 ? cv::INTER_NEAREST : cv::INTER_AREA);
  for (auto& contour : contours) {
    for (cv::Point& p : contour) {
      p = cv::Point(static_cast<int>((p.x + 0.5) * f), static_cast<int>((p.y + 0.5) * f));
    }
  }
  cv::Mat overlay = scaled.clone();
  cv::drawContours(overlay, contours, -1, cv::Scalar(40, 200, 255), 1, cv::LINE_AA);
  cv::addWeighted(overlay, 0.55, scaled, 0.45, 0.0, scaled);
  cv::Mat out(size, size, CV_8UC3, cv::Scalar(255, 255, 255));
  const cv::Rect fit(0, 0, std::min(size, scaled.cols), std::min(size, scaled.rows));
  scaled(fit).copyTo(out(fit));
  return out;
}

}  // namespace flawforge::metrics
