#include "flawforge/image/strict_decode.h"

#include <jpeglib.h>
#include <zlib.h>

#include <csetjmp>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <opencv2/imgproc.hpp>
#include <string>

#include "flawforge/util/error.h"

namespace flawforge::image {

int64_t MaxImagePixels() {
  static const int64_t limit = [] {
    const char* env = std::getenv("OPENCV_IO_MAX_IMAGE_PIXELS");
    if (env != nullptr) {
      char* end = nullptr;
      const long long v = std::strtoll(env, &end, 10);
      if (end != env && *end == '\0' && v > 0) return static_cast<int64_t>(v);
    }
    return int64_t{1} << 30;  // OpenCV's default
  }();
  return limit;
}
namespace {

struct JpegError {
  jpeg_error_mgr mgr;
  std::jmp_buf jump;
  char message[JMSG_LENGTH_MAX] = {};
};

void OnJpegError(j_common_ptr cinfo) {
  auto* err = reinterpret_cast<JpegError*>(cinfo->err);  // NOLINT: libjpeg's C idiom
  (*cinfo->err->format_message)(cinfo, err->message);
  std::longjmp(err->jump, 1);
}

// libjpeg reports recoverable damage (a premature end of data, corrupt
// entropy-coded segments) as warnings (level -1) and goes on; here they stop it.
void OnJpegMessage(j_common_ptr cinfo, int level) {
  if (level < 0) OnJpegError(cinfo);
}

std::string Hex(uint32_t v) {
  char buf[16];
  std::snprintf(buf, sizeof buf, "%08x", v);
  return buf;
}

}  // namespace

std::optional<cv::Mat> DecodeJpegStrict(const std::string& bytes, const std::string& what) {
  if (bytes.size() < 3 || static_cast<uint8_t>(bytes[0]) != 0xFF ||
      static_cast<uint8_t>(bytes[1]) != 0xD8 || static_cast<uint8_t>(bytes[2]) != 0xFF) {
    return std::nullopt;
  }
  jpeg_decompress_struct cinfo{};
  JpegError err;
  cinfo.err = jpeg_std_error(&err.mgr);
  err.mgr.error_exit = OnJpegError;
  err.mgr.emit_message = OnJpegMessage;
  cv::Mat out;
  // Everything setjmp's frame can see after a longjmp is either declared
  // before it or heap memory owned by cv::Mat, which is released normally.
  if (setjmp(err.jump) != 0) {  // NOLINT(cert-err52-cpp): libjpeg reports errors by longjmp
    jpeg_destroy_decompress(&cinfo);
    throw Error(std::string("the JPEG is damaged or cut short (libjpeg: ") + err.message + ")",
                what, "replace the file with a complete copy, or remove it from the input");
  }
  jpeg_create_decompress(&cinfo);
  jpeg_mem_src(&cinfo, reinterpret_cast<const unsigned char*>(bytes.data()),  // NOLINT
               static_cast<unsigned long>(bytes.size()));
  jpeg_read_header(&cinfo, TRUE);
  const int64_t pixels = int64_t{cinfo.image_width} * cinfo.image_height;
  if (pixels > MaxImagePixels()) {
    jpeg_destroy_decompress(&cinfo);
    throw Error("the JPEG claims " + std::to_string(cinfo.image_width) + " x " +
                    std::to_string(cinfo.image_height) + " pixels, more than the " +
                    std::to_string(MaxImagePixels()) + " an image may have",
                what,
                "replace a damaged file; for a real image this large, raise "
                "OPENCV_IO_MAX_IMAGE_PIXELS (OpenCV's limit, which flawforge shares)");
  }
  const J_COLOR_SPACE in = cinfo.jpeg_color_space;
  if (in != JCS_GRAYSCALE && in != JCS_YCbCr && in != JCS_RGB) {
    jpeg_destroy_decompress(&cinfo);
    return std::nullopt;  // CMYK, YCCK: OpenCV converts those
  }
  cinfo.out_color_space = in == JCS_GRAYSCALE ? JCS_GRAYSCALE : JCS_RGB;
  jpeg_start_decompress(&cinfo);
  const int channels = static_cast<int>(cinfo.output_components);
  out.create(static_cast<int>(cinfo.output_height), static_cast<int>(cinfo.output_width),
             CV_MAKETYPE(CV_8U, channels));
  while (cinfo.output_scanline < cinfo.output_height) {
    JSAMPROW row = out.ptr<uint8_t>(static_cast<int>(cinfo.output_scanline));
    jpeg_read_scanlines(&cinfo, &row, 1);
  }
  jpeg_finish_decompress(&cinfo);
  jpeg_destroy_decompress(&cinfo);
  if (channels == 3) cv::cvtColor(out, out, cv::COLOR_RGB2BGR);
  return out;
}

void CheckPngChunks(const std::string& bytes, const std::string& what) {
  static const unsigned char kSignature[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1A, '\n'};
  if (bytes.size() < 8 || bytes.compare(0, 8, reinterpret_cast<const char*>(kSignature), 8) != 0) {
    return;
  }
  const auto* p = reinterpret_cast<const unsigned char*>(bytes.data());  // NOLINT
  size_t pos = 8;
  auto be32 = [&](size_t at) {
    return (uint32_t{p[at]} << 24) | (uint32_t{p[at + 1]} << 16) | (uint32_t{p[at + 2]} << 8) |
           uint32_t{p[at + 3]};
  };
  const std::string fix = "replace the file with a complete copy, or remove it from the input";
  while (true) {
    if (pos + 12 > bytes.size()) {
      throw Error("the PNG is cut short: it ends at byte " + std::to_string(bytes.size()) +
                      " without its IEND chunk",
                  what, fix);
    }
    const uint32_t length = be32(pos);
    const std::string type(bytes, pos + 4, 4);
    if (length > bytes.size() || pos + 12 + length > bytes.size()) {
      throw Error("the PNG is cut short: its " + type + " chunk at byte " + std::to_string(pos) +
                      " runs past the end of the file",
                  what, fix);
    }
    const uint32_t stored = be32(pos + 8 + length);
    const auto crc = static_cast<uint32_t>(crc32(crc32(0L, Z_NULL, 0), p + pos + 4, length + 4));
    if (crc != stored) {
      throw Error("the PNG is damaged: the CRC of its " + type + " chunk at byte " +
                      std::to_string(pos) + " is " + Hex(crc) + ", the file says " + Hex(stored),
                  what, fix);
    }
    pos += 12 + length;
    if (type == "IEND") return;
  }
}

}  // namespace flawforge::image
