// Cheap lattice noise for procedural textures and defect irregularity.
//
// Lattice values come from positional Philox draws (Rng::At4, four lattice
// points per block), so a texture is a pure function of (rng, layer) and costs
// one Philox call per four lattice points, not per pixel.
#pragma once

#include <cstdint>
#include <opencv2/core.hpp>

#include "flawforge/util/rng.h"

namespace flawforge::image {

// Adds `amplitude` × value noise (lattice values uniform in [-1, 1], smoothstep
// interpolation) to `acc` (CV_32FC1). The lattice is rotated by `angle_rad`
// (counter-clockwise from the image x axis, with y pointing up) and its cells
// are `cell_along_px` long along that direction and `cell_across_px` across,
// so a long, thin cell gives streaks along the angle. `layer` selects an
// independent lattice of `rng`; `origin_px` is the image position of acc(0, 0),
// so a window of a larger field shows the same noise as the full field.
void AddValueNoise(cv::Mat& acc, double angle_rad, double cell_along_px, double cell_across_px,
                   float amplitude, const Rng& rng, uint32_t layer,
                   cv::Point origin_px = cv::Point(0, 0));

// Adds `amplitude` × per-pixel noise uniform in [-1, 1] to `acc` (CV_32FC1).
void AddPixelNoise(cv::Mat& acc, float amplitude, const Rng& rng, uint32_t layer,
                   cv::Point origin_px = cv::Point(0, 0));

}  // namespace flawforge::image
