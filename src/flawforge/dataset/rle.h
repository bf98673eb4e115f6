// COCO run-length encoding of binary masks (column-major runs, starting with
// a run of zeros), and its compressed string form as COCO tools read it.
#pragma once

#include <cstdint>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

namespace flawforge::dataset {

// Run lengths of a CV_8UC1 mask (non-zero = 1), column-major.
std::vector<uint32_t> RleCounts(const cv::Mat& mask);
// The compressed string of run lengths (COCO's "counts" when it is a string).
std::string RleToString(const std::vector<uint32_t>& counts);
// Inverse of RleToString; throws flawforge::Error on a malformed string.
std::vector<uint32_t> RleFromString(const std::string& s);
// Decodes run lengths to a 0/255 mask of `height` x `width`.
cv::Mat RleDecode(const std::vector<uint32_t>& counts, int height, int width);

}  // namespace flawforge::dataset
