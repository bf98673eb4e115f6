#include "flawforge/image/png.h"

#include <zlib.h>

#include <cstring>
#include <vector>

#include "flawforge/util/error.h"

namespace flawforge::image {
namespace {

void PutU32(std::string* out, uint32_t v) {
  const char b[4] = {static_cast<char>(v >> 24), static_cast<char>(v >> 16),
                     static_cast<char>(v >> 8), static_cast<char>(v)};
  out->append(b, 4);
}

void PutChunk(std::string* out, const char type[4], const std::string& data) {
  PutU32(out, static_cast<uint32_t>(data.size()));
  const size_t start = out->size();
  out->append(type, 4);
  out->append(data);
  const auto* p = reinterpret_cast<const Bytef*>(out->data() + start);
  PutU32(out, static_cast<uint32_t>(crc32(0, p, static_cast<uInt>(out->size() - start))));
}

}  // namespace

std::string EncodePng(const cv::Mat& image) {
  const int depth = image.depth(), channels = image.channels();
  FF_CHECK_MSG(
      (depth == CV_8U || depth == CV_16U) && channels >= 1 && channels <= 4 && channels != 2,
      "EncodePng: unsupported type " << image.type());
  const int bytes_per_sample = depth == CV_8U ? 1 : 2;
  const int bpp = bytes_per_sample * channels;  // bytes per pixel
  const size_t row_bytes = static_cast<size_t>(image.cols) * bpp;

  // Filtered scanlines: filter type 1 (Sub) on every row. Sub needs only the
  // current row, costs one subtraction per byte, and is what libpng's adaptive
  // search picks for most rows of noisy metal textures anyway.
  std::vector<uint8_t> raw((row_bytes + 1) * image.rows);
  std::vector<uint8_t> row(row_bytes);
  for (int y = 0; y < image.rows; ++y) {
    const uint8_t* src = image.ptr<uint8_t>(y);
    // To RGB(A) order and, for 16-bit, big-endian samples.
    for (int x = 0; x < image.cols; ++x) {
      for (int c = 0; c < channels; ++c) {
        const int from = (channels >= 3 && c < 3) ? 2 - c : c;
        uint8_t* dst = row.data() + static_cast<size_t>(x) * bpp + c * bytes_per_sample;
        if (bytes_per_sample == 1) {
          dst[0] = src[x * channels + from];
        } else {
          const uint16_t v = reinterpret_cast<const uint16_t*>(src)[x * channels + from];
          dst[0] = static_cast<uint8_t>(v >> 8);
          dst[1] = static_cast<uint8_t>(v);
        }
      }
    }
    uint8_t* out = raw.data() + static_cast<size_t>(y) * (row_bytes + 1);
    out[0] = 1;
    for (size_t i = 0; i < row_bytes; ++i) {
      out[1 + i] =
          static_cast<uint8_t>(row[i] - (i >= static_cast<size_t>(bpp) ? row[i - bpp] : 0));
    }
  }

  z_stream zs{};
  FF_CHECK(deflateInit2(&zs, 1, Z_DEFLATED, 15, 8, Z_RLE) == Z_OK);
  std::string idat(deflateBound(&zs, static_cast<uLong>(raw.size())), '\0');
  zs.next_in = raw.data();
  zs.avail_in = static_cast<uInt>(raw.size());
  zs.next_out = reinterpret_cast<Bytef*>(idat.data());
  zs.avail_out = static_cast<uInt>(idat.size());
  const int rc = deflate(&zs, Z_FINISH);
  FF_CHECK_MSG(rc == Z_STREAM_END, "deflate failed: " << rc);
  idat.resize(zs.total_out);
  deflateEnd(&zs);

  std::string png("\x89PNG\r\n\x1a\n", 8);
  std::string ihdr;
  PutU32(&ihdr, static_cast<uint32_t>(image.cols));
  PutU32(&ihdr, static_cast<uint32_t>(image.rows));
  static const uint8_t kColorType[5] = {0, 0, 0, 2, 6};  // grey, -, -, RGB, RGBA
  ihdr.push_back(static_cast<char>(bytes_per_sample * 8));
  ihdr.push_back(static_cast<char>(kColorType[channels]));
  ihdr.append(3, '\0');  // deflate, adaptive filtering method 0, no interlace
  PutChunk(&png, "IHDR", ihdr);
  PutChunk(&png, "IDAT", idat);
  PutChunk(&png, "IEND", "");
  return png;
}

}  // namespace flawforge::image
