#include "flawforge/image/io.h"

#include <array>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <mutex>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <optional>
#include <vector>

#include "flawforge/image/png.h"
#include "flawforge/image/strict_decode.h"
#include "flawforge/util/error.h"
#include "flawforge/util/file.h"

namespace flawforge::image {
namespace {

// Lookup tables for 8-bit and 16-bit sRGB decoding.
const std::vector<float>& SrgbLut(int bits) {
  static const std::vector<float> lut8 = [] {
    std::vector<float> t(256);
    for (int i = 0; i < 256; ++i) t[i] = SrgbToLinear(i / 255.0f);
    return t;
  }();
  static const std::vector<float> lut16 = [] {
    std::vector<float> t(65536);
    for (int i = 0; i < 65536; ++i) t[i] = SrgbToLinear(i / 65535.0f);
    return t;
  }();
  return bits == 8 ? lut8 : lut16;
}

// Linear -> 8-bit sRGB code without a pow per pixel: the code is the number of
// decision thresholds (the linear values of the half-codes) at or below v; a
// coarse table gives a starting code within one step of the answer.
class SrgbEncoder8 {
 public:
  SrgbEncoder8() {
    for (int k = 0; k < 255; ++k) threshold_[k] = SrgbToLinear((k + 0.5f) / 255.0f);
    threshold_[255] = 2.0f;  // above every clamped value
    int code = 0;
    for (int b = 0; b <= kBuckets; ++b) {
      const float v = static_cast<float>(b) / kBuckets;
      while (v >= threshold_[code]) ++code;
      start_[b] = static_cast<uint8_t>(code);
    }
  }
  uint8_t Encode(float v) const {
    v = std::clamp(v, 0.0f, 1.0f);
    int code = start_[static_cast<int>(v * kBuckets)];
    while (v >= threshold_[code]) ++code;
    return static_cast<uint8_t>(code);
  }

 private:
  static constexpr int kBuckets = 4096;
  float threshold_[256];
  uint8_t start_[kBuckets + 1];
};

}  // namespace

void EnableExr() {
  static std::once_flag once;
  std::call_once(once, [] { setenv("OPENCV_IO_ENABLE_OPENEXR", "1", 0); });
}

float SrgbToLinear(float v) {
  return v <= 0.04045f ? v / 12.92f : std::pow((v + 0.055f) / 1.055f, 2.4f);
}

float LinearToSrgb(float v) {
  v = std::clamp(v, 0.0f, 1.0f);
  return v <= 0.0031308f ? v * 12.92f : std::min(1.0f, 1.055f * std::pow(v, 1.0f / 2.4f) - 0.055f);
}

cv::Mat Read(const std::string& path) {
  EnableExr();
  std::error_code ec;
  if (!std::filesystem::exists(path, ec)) {
    throw Error("image file does not exist", path, "check the path (and the input glob)");
  }
  // Decode from our own read so that I/O errors and decode errors are told apart.
  const std::string bytes = ReadFile(path);
  return Decode(bytes, path);
}

cv::Mat Decode(const std::string& bytes, const std::string& what) {
  EnableExr();
  // JPEG and PNG damage is an error, not a silently patched image.
  if (std::optional<cv::Mat> jpeg = DecodeJpegStrict(bytes, what)) return *jpeg;
  CheckPngChunks(bytes, what);
  cv::Mat img;
  try {
    const cv::Mat buf(1, static_cast<int>(bytes.size()), CV_8U,
                      const_cast<char*>(bytes.data()));  // NOLINT: read-only view
    img = cv::imdecode(buf, cv::IMREAD_UNCHANGED);
  } catch (const cv::Exception& e) {
    throw Error("image could not be decoded (" + e.msg + ")", what,
                "replace or remove the corrupt file");
  }
  if (img.empty()) {
    throw Error("image is corrupt or in an unsupported format", what,
                "replace or remove the file; flawforge reads PNG, TIFF, JPEG and EXR");
  }
  return img;
}

cv::Mat ToLinear(const cv::Mat& fixed, ColorSpace encoding) {
  const int depth = fixed.depth();
  cv::Mat out;
  if (depth == CV_32F || depth == CV_64F) {
    fixed.convertTo(out, CV_32F);
    return out;
  }
  FF_CHECK_MSG(depth == CV_8U || depth == CV_16U, "unsupported depth " << depth);
  const int bits = depth == CV_8U ? 8 : 16;
  if (encoding == ColorSpace::kLinear) {
    fixed.convertTo(out, CV_32F, 1.0 / (bits == 8 ? 255.0 : 65535.0));
    return out;
  }
  const auto& lut = SrgbLut(bits);
  out.create(fixed.size(), CV_MAKETYPE(CV_32F, fixed.channels()));
  const int n = fixed.cols * fixed.channels();
  for (int y = 0; y < fixed.rows; ++y) {
    float* dst = out.ptr<float>(y);
    if (bits == 8) {
      const uint8_t* src = fixed.ptr<uint8_t>(y);
      for (int i = 0; i < n; ++i) dst[i] = lut[src[i]];
    } else {
      const uint16_t* src = fixed.ptr<uint16_t>(y);
      for (int i = 0; i < n; ++i) dst[i] = lut[src[i]];
    }
  }
  return out;
}

cv::Mat ToFixed(const cv::Mat& linear, int bit_depth, ColorSpace encoding) {
  FF_CHECK(bit_depth == 8 || bit_depth == 16);
  FF_CHECK(linear.depth() == CV_32F);
  const double scale = bit_depth == 8 ? 255.0 : 65535.0;
  cv::Mat out(linear.size(), CV_MAKETYPE(bit_depth == 8 ? CV_8U : CV_16U, linear.channels()));
  const int n = linear.cols * linear.channels();
  if (bit_depth == 8 && encoding == ColorSpace::kSrgb) {
    static const SrgbEncoder8 encoder;
    for (int y = 0; y < linear.rows; ++y) {
      const float* src = linear.ptr<float>(y);
      uint8_t* dst = out.ptr<uint8_t>(y);
      for (int i = 0; i < n; ++i) dst[i] = encoder.Encode(src[i]);
    }
    return out;
  }
  for (int y = 0; y < linear.rows; ++y) {
    const float* src = linear.ptr<float>(y);
    for (int i = 0; i < n; ++i) {
      float v = std::clamp(src[i], 0.0f, 1.0f);
      if (encoding == ColorSpace::kSrgb) v = LinearToSrgb(v);
      const auto q = static_cast<int>(std::lround(v * scale));
      if (bit_depth == 8) {
        out.ptr<uint8_t>(y)[i] = static_cast<uint8_t>(q);
      } else {
        out.ptr<uint16_t>(y)[i] = static_cast<uint16_t>(q);
      }
    }
  }
  return out;
}

cv::Mat ReadLinear(const std::string& path, ColorSpace encoding) {
  return RawToLinear(Read(path), encoding, path);
}

cv::Mat RawToLinear(cv::Mat img, ColorSpace encoding, const std::string& path) {
  if (img.channels() == 4) {
    cv::cvtColor(img, img, cv::COLOR_BGRA2BGR);
  } else if (img.channels() == 2) {
    std::vector<cv::Mat> ch;
    cv::split(img, ch);
    img = ch[0];
  } else if (img.channels() != 1 && img.channels() != 3) {
    throw Error("image has " + std::to_string(img.channels()) + " channels", path,
                "use a grey or RGB image");
  }
  if (img.depth() != CV_8U && img.depth() != CV_16U && img.depth() != CV_32F &&
      img.depth() != CV_64F) {
    throw Error("image has an unsupported pixel type", path, "use 8 or 16-bit, or float");
  }
  return ToLinear(img, encoding);
}

std::string Encode(const cv::Mat& image, const std::string& ext) {
  EnableExr();
  if (ext == ".png" && (image.depth() == CV_8U || image.depth() == CV_16U) &&
      image.channels() != 2) {
    return EncodePng(image);
  }
  std::vector<uchar> buf;
  std::vector<int> params;
  if (ext == ".png") {
    // Run-length zlib at level 1: about twice as fast as the default strategy,
    // and as small or smaller on sensor-noisy textures and binary masks.
    params = {cv::IMWRITE_PNG_COMPRESSION, 1, cv::IMWRITE_PNG_STRATEGY,
              cv::IMWRITE_PNG_STRATEGY_RLE};
  } else if (ext == ".exr") {
    params = {cv::IMWRITE_EXR_TYPE, cv::IMWRITE_EXR_TYPE_FLOAT};
  }
  bool ok = false;
  try {
    ok = cv::imencode(ext, image, buf, params);
  } catch (const cv::Exception& e) {
    throw InternalError("could not encode image as " + ext + ": " + e.msg);
  }
  if (!ok) throw InternalError("could not encode image as " + ext);
  return std::string(buf.begin(), buf.end());
}

WriteResult Write(const std::string& path, const cv::Mat& image) {
  const std::string ext = std::filesystem::path(path).extension().string();
  const std::string bytes = Encode(image, ext);
  WriteFileAtomic(path, bytes);
  return {Sha256Hex(bytes), static_cast<int64_t>(bytes.size())};
}

}  // namespace flawforge::image
