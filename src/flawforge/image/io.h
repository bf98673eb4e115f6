// Image I/O through OpenCV and the pixel conventions of flawforge.
//
// Internally pixels are linear float (CV_32FC1 or CV_32FC3, BGR order as
// OpenCV), nominally in [0, 1]. Encoding to 8/16-bit applies the sRGB curve only
// where asked. Geometry layers (normals, depth, masks) are never resampled with
// interpolation.
#pragma once

#include <opencv2/core.hpp>
#include <string>

namespace flawforge::image {

enum class ColorSpace { kLinear, kSrgb };

// Reads any OpenCV-readable image (PNG 8/16, TIFF, JPEG, EXR) unchanged.
// Throws flawforge::Error naming the path on a missing, unreadable or corrupt file.
cv::Mat Read(const std::string& path);

// Reads an image and converts it to linear float in [0, 1] with 1 or 3
// channels (alpha dropped). 8/16-bit data is decoded with `encoding`; float
// data is taken as linear.
cv::Mat ReadLinear(const std::string& path, ColorSpace encoding);

// Converts a decoded image to linear float (as ReadLinear); `path` names it in errors.
cv::Mat RawToLinear(cv::Mat raw, ColorSpace encoding, const std::string& path);

// Encodes an image to bytes in the format of `ext` (".png", ".tif", ".exr",
// ".jpg"). Throws flawforge::Error if OpenCV cannot encode it.
std::string Encode(const cv::Mat& image, const std::string& ext);
// Decodes bytes; throws flawforge::Error naming `what` on failure.
cv::Mat Decode(const std::string& bytes, const std::string& what);

// Writes `image` atomically to `path` (format from the extension) and returns
// the encoded bytes' SHA-256 and size.
struct WriteResult {
  std::string sha256;
  int64_t bytes = 0;
};
WriteResult Write(const std::string& path, const cv::Mat& image);

// Linear float [0, 1] -> 8 or 16-bit with `encoding`, rounding to nearest.
cv::Mat ToFixed(const cv::Mat& linear, int bit_depth, ColorSpace encoding);
// 8/16-bit -> linear float [0, 1].
cv::Mat ToLinear(const cv::Mat& fixed, ColorSpace encoding);

// sRGB transfer functions.
float SrgbToLinear(float v);
float LinearToSrgb(float v);

// Makes OpenCV's EXR codec usable (OpenCV gates it behind an environment
// variable); called by every function here, idempotent.
void EnableExr();

}  // namespace flawforge::image
