// Seamless (Poisson) cloning: pixels moved from one photo into another keep
// their own gradients but meet the new surroundings without a step.
//
// Inside `region` the result f solves the discrete Poisson equation with the
// source's gradients as guidance (Pérez, Gangnet and Blake, "Poisson image
// editing", SIGGRAPH 2003): for each region pixel p and each of its
// 4-neighbours q inside the image, f_p - f_q = src_p - src_q in the least-
// squares sense, with f_q = dst_q wherever q is outside the region. So f is
// the source plus the smooth (harmonic) field that makes it equal the
// destination across the region's border: a defect keeps its contrast and
// texture while its surroundings' brightness, gradient and shading carry
// through it. A neighbour outside the image adds no equation (the border is
// free); a part of the region that touches no pixel outside it keeps the
// source as it is.
#pragma once

#include <opencv2/core.hpp>

namespace flawforge::image {

// `src` and `dst`: the same size and type, CV_32FC1 or CV_32FC3; `region`:
// CV_8UC1 of that size, nonzero = solved. Returns a copy of `dst` whose
// region pixels are the solution. Throws on mismatched inputs.
cv::Mat PoissonClone(const cv::Mat& src, const cv::Mat& dst, const cv::Mat& region);

}  // namespace flawforge::image
