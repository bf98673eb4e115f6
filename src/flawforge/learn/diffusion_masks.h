// Defect masks for route 3: the training masks warped into new shapes (for
// the generator's `masks: training`, and as random masks while the model
// learns the surface), and random shapes. No libtorch here.
#pragma once

#include <opencv2/core.hpp>

#include "flawforge/learn/diffusion.h"
#include "flawforge/recipe/distribution.h"

namespace flawforge {
class Rng;
}

namespace flawforge::learn {

// How a training mask is warped: flipped, turned, scaled (an affine map) and
// displaced by a smooth random field (elastic).
struct MaskWarpOptions {
  // Mirror left-right and top-bottom at random.
  bool flip = true;
  // Turn, degrees (masks that touch their photo's border are not turned, so
  // that they stay against it).
  recipe::Distribution rotate_deg = recipe::Distribution::Uniform(-20.0, 20.0);
  // Size factor, the same along both axes.
  recipe::Distribution scale = recipe::Distribution::Uniform(0.8, 1.25);
  // Amplitude of the elastic displacement, pixels (0 = none).
  double elastic_px = 2.0;
  // Cell of the displacement field, pixels (smaller = more wiggly).
  double elastic_cell_px = 8.0;
  // Throws flawforge::Error naming the bad field.
  void Check() const;
};

// A warped mask and the borders it touches.
struct WarpedMask {
  // CV_8UC1 0 / 255, cut to its bounding box (never empty).
  cv::Mat mask;
  bool left = false, right = false, top = false, bottom = false;
};

// Warps `m` (its mask cut to its bounding box). A mask that touched borders of
// its photo touches the same (mirrored) borders afterwards: it is not turned,
// and the elastic field fades to nothing at those borders. A pure function
// of its arguments.
WarpedMask WarpMask(const TrainingMask& m, const MaskWarpOptions& o, Rng& rng);

// A random mask in a `size` window for learning the surface: an ellipse, a
// stroke, a blob of thresholded smooth noise, or (when `masks` is not empty)
// a warped training mask, about a quarter each. Never empty.
cv::Mat RandomMask(cv::Size size, const std::vector<TrainingMask>& masks, Rng& rng);

}  // namespace flawforge::learn
