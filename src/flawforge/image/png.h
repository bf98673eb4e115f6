// A fast PNG encoder for the images flawforge writes by the million: one
// fixed row filter instead of libpng's per-row adaptive search, and zlib's
// run-length strategy. Output is standard PNG (any reader decodes it) and
// byte-identical for identical input.
#pragma once

#include <opencv2/core.hpp>
#include <string>

namespace flawforge::image {

// Encodes CV_8UC1/3/4 or CV_16UC1/3/4 (OpenCV's BGR(A) order; written as RGB(A)).
std::string EncodePng(const cv::Mat& image);

}  // namespace flawforge::image
