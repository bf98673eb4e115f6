// Strict decoding of the formats whose libraries recover silently from
// damage. cv::imdecode returns a truncated JPEG with its missing rows filled
// by repeating the last decoded one, and a PNG with a damaged chunk as far as
// it got; flawforge would then draw defects on a streaked photo and train on
// it. JPEG is decoded here by libjpeg with every warning an error; PNG
// chunks are walked, each CRC checked, up to IEND.
#pragma once

#include <cstdint>
#include <opencv2/core.hpp>
#include <optional>
#include <string>

namespace flawforge::image {

// The most pixels an image may have: OpenCV's decoders' limit,
// OPENCV_IO_MAX_IMAGE_PIXELS (default 2^30), which the strict JPEG decoder
// applies too, so that a damaged header cannot claim gigabytes.
int64_t MaxImagePixels();

// `bytes` decoded by libjpeg when they are a baseline or progressive 8-bit
// JPEG in grey, YCbCr or RGB (CV_8UC1 or CV_8UC3 BGR); nullopt when they are
// not a JPEG or one libjpeg decodes to another colour space (left to OpenCV).
// Throws flawforge::Error naming `what` with libjpeg's message on any error
// or warning (truncated data, corrupt entropy-coded data).
std::optional<cv::Mat> DecodeJpegStrict(const std::string& bytes, const std::string& what);

// Throws flawforge::Error naming `what` when `bytes` start as a PNG but its
// chunks are damaged: a chunk running past the end, a CRC mismatch, no IEND.
void CheckPngChunks(const std::string& bytes, const std::string& what);

}  // namespace flawforge::image
