// Per-defect statistics of a photo crop: the shape of a defect's mask and how
// it looks against its surroundings. `fit-defects` compares their
// distributions between real and synthetic defects; `info --html` draws their
// histograms. The same numbers for a real photo and for a synthetic sample, so
// both sides of a comparison are measured by one function.
//
// Intensities are the image's luminance as given (linear float in [0, 1] for
// both real photos read by dataset::LoadRealDefect and generated samples);
// every photometric statistic is relative to the defect's surroundings (a
// ring around the mask), so a darker or brighter photo of the same defect
// gives the same value.
#pragma once

#include <opencv2/core.hpp>
#include <string>
#include <vector>

namespace flawforge::metrics {

// Statistics of one defect region.
struct DefectStats {
  // Mask area, pixels, and mm² (area_px × pixel size²).
  double area_px = 0.0;
  double area_mm2 = 0.0;
  // sqrt(λ_max / λ_min) of the mask's second-moment matrix: 1 for a disc,
  // ~length / width for a line (capped at 100).
  double elongation = 1.0;
  // Area over the area of the convex hull: 1 for a convex blob, low for a
  // ring or a wiggly line (elongation alone cannot tell a ring from a disc).
  double solidity = 1.0;
  // Direction of the major axis, degrees in [0, 180), counter-clockwise from
  // the image x axis with y up (the recipes' angle convention).
  double orientation_deg = 0.0;
  // Distance of the centroid to the nearest image border, over half the
  // shorter image side: 0 on the border, 1 at the centre.
  double border_position = 0.0;
  // Whether the region reaches the image border (clipped: its size and shape
  // are not the defect's).
  bool touches_border = false;
  // Distance of the centroid to the part's outline (the edge of the foreground
  // mask), mm; signed: > 0 inside the part. NaN without a foreground mask.
  double outline_distance_mm = 0.0;
  // (mean inside − mean ring) / mean ring: < 0 for a dark defect.
  double contrast = 0.0;
  // Quantiles 10 %, 50 %, 90 % of the pixels inside over the ring mean
  // (1 = as bright as the surroundings).
  double darkness_q10 = 1.0, darkness_q50 = 1.0, darkness_q90 = 1.0;
  // Mean gradient magnitude on the mask boundary over that in the ring:
  // > 1 for a defect with a crisp edge, ~1 for one that fades into the surface.
  double edge_sharpness = 1.0;
  // Standard deviation inside over that in the ring (texture of the defect).
  double texture = 1.0;
  // Whether the ring had enough pixels to measure against (false: photometric
  // fields are left at their neutral values).
  bool has_ring = false;
};

// Names of the numeric statistics in the order of DefectStatValues(), for
// tables, histograms and the fit objective.
const std::vector<std::string>& DefectStatNames();
// The numeric statistics of `s` in the order of DefectStatNames().
std::vector<double> DefectStatValues(const DefectStats& s);

struct DefectStatsOptions {
  // Physical size of one pixel, µm (for area_mm2 and outline_distance_mm).
  double pixel_size_um = 100.0;
  // Width of the surrounding ring, in units of the region's equivalent radius
  // (sqrt(area / π)), clamped to [min_ring_px, max_ring_px].
  double ring_width_radii = 0.75;
  // Narrowest and widest ring, pixels.
  int min_ring_px = 3;
  int max_ring_px = 20;
  // Gap between the mask and its ring, pixels (mask edges are rarely exact).
  int ring_gap_px = 1;
  // Fewest ring pixels for the photometric statistics.
  int min_ring_pixels = 8;
  // Connected regions below this many pixels are left out (mask specks).
  int min_region_px = 4;
  // Regions closer than this many pixels are one defect (a crack's mask that
  // breaks into pieces); 0 = 8-connectivity only.
  int merge_gap_px = 2;
  void Check() const;
};

// Statistics of the defect `region` (CV_8UC1, non-zero = defect, image size)
// in `image` (CV_32FC1 or CV_32FC3, any range). `exclude` (optional, CV_8UC1)
// marks pixels kept out of the ring (other defects); `foreground` (optional,
// CV_8UC1) is the part, for outline_distance_mm. An empty region gives zero area.
DefectStats ComputeDefectStats(const cv::Mat& image, const cv::Mat& region,
                               const DefectStatsOptions& options, const cv::Mat& exclude = {},
                               const cv::Mat& foreground = {});

// Splits a defect mask into regions (8-connected once grown to bridge gaps of
// merge_gap_px, specks below min_region_px dropped), each a CV_8UC1 mask of
// the image's size, largest first.
std::vector<cv::Mat> SplitDefectRegions(const cv::Mat& mask, const DefectStatsOptions& options);

// Statistics of every region of `mask` in `image` (the union of the mask is
// kept out of every ring).
std::vector<DefectStats> ComputeMaskStats(const cv::Mat& image, const cv::Mat& mask,
                                          const DefectStatsOptions& options,
                                          const cv::Mat& foreground = {});

// A crop of `image` around `region`'s bounding box with `margin` of its size
// on each side (at least 8 px), the region's outline drawn in, as 8-bit BGR of
// `size` × `size` pixels (sRGB-encoded from linear), for reports.
cv::Mat DefectCrop(const cv::Mat& image, const cv::Mat& region, int size = 96, double margin = 0.6);

}  // namespace flawforge::metrics
