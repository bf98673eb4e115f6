#include "flawforge/dataset/rle.h"

#include "flawforge/util/error.h"

namespace flawforge::dataset {

std::vector<uint32_t> RleCounts(const cv::Mat& mask) {
  FF_CHECK(mask.type() == CV_8UC1);
  std::vector<uint32_t> counts;
  uint8_t current = 0;
  uint32_t run = 0;
  for (int x = 0; x < mask.cols; ++x) {
    for (int y = 0; y < mask.rows; ++y) {
      const uint8_t v = mask.at<uint8_t>(y, x) != 0 ? 1 : 0;
      if (v != current) {
        counts.push_back(run);
        run = 0;
        current = v;
      }
      ++run;
    }
  }
  counts.push_back(run);
  return counts;
}

std::string RleToString(const std::vector<uint32_t>& counts) {
  std::string s;
  for (size_t i = 0; i < counts.size(); ++i) {
    // Runs after the second are stored as differences to the run two back.
    int64_t x = counts[i];
    if (i > 2) x -= counts[i - 2];
    bool more = true;
    while (more) {
      int64_t c = x & 0x1f;
      x >>= 5;  // arithmetic shift keeps the sign
      more = (c & 0x10) ? x != -1 : x != 0;
      if (more) c |= 0x20;
      s.push_back(static_cast<char>(c + 48));
    }
  }
  return s;
}

std::vector<uint32_t> RleFromString(const std::string& s) {
  std::vector<uint32_t> counts;
  size_t p = 0;
  while (p < s.size()) {
    int64_t x = 0;
    int k = 0;
    bool more = true;
    while (more) {
      if (p >= s.size() || k > 12)
        throw Error("malformed RLE string", {}, "regenerate the annotations");
      const int64_t c = static_cast<int64_t>(s[p]) - 48;
      if (c < 0 || c > 63) throw Error("malformed RLE string", {}, "regenerate the annotations");
      x |= (c & 0x1f) << (5 * k);
      more = (c & 0x20) != 0;
      ++p;
      ++k;
      if (!more && (c & 0x10)) x |= -(int64_t{1} << (5 * k));
    }
    if (counts.size() > 2) x += counts[counts.size() - 2];
    if (x < 0) throw Error("malformed RLE string", {}, "regenerate the annotations");
    counts.push_back(static_cast<uint32_t>(x));
  }
  return counts;
}

cv::Mat RleDecode(const std::vector<uint32_t>& counts, int height, int width) {
  cv::Mat mask = cv::Mat::zeros(height, width, CV_8UC1);
  int64_t pos = 0;
  const int64_t total = static_cast<int64_t>(height) * width;
  uint8_t v = 0;
  for (uint32_t run : counts) {
    for (uint32_t i = 0; i < run && pos < total; ++i, ++pos) {
      if (v) mask.at<uint8_t>(static_cast<int>(pos % height), static_cast<int>(pos / height)) = 255;
    }
    v ^= 1;
  }
  FF_CHECK_MSG(pos == total, "RLE covers " << pos << " of " << total << " pixels");
  return mask;
}

}  // namespace flawforge::dataset
