// A user's real defect photos with their masks, in the layouts users bring:
//
//   DIR/<type>/NAME.jpg + NAME.png          (mask beside a non-PNG image, same stem)
//   DIR/<type>/NAME.png + NAME_mask.png     (any image format; the mask's stem ends in _mask)
//   DIR/test/<type>/NAME.png + DIR/ground_truth/<type>/NAME_mask.png   (MVTec AD; test/good
//   skipped) LIST.txt: one image path per line, relative to the list's folder, each in
//             a <type>/ folder laid out as above ("defects/Blowhole/a.jpg")
//
// The type of a defect is the name of its folder. Reading checks every pair
// (mask present, same size as its image) and decodes nothing else later than
// it has to: `LoadRealDefect` gives the pixels.
#pragma once

#include <cstdint>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

namespace flawforge::dataset {

// One real defect photo.
struct RealDefect {
  // The type: the name of the folder the photo is in.
  std::string type;
  // Image and mask files.
  std::string image_path, mask_path;
  // Image size, pixels.
  int width = 0, height = 0;
  // Defect pixels in the mask (> 127); 0 for an empty mask.
  int64_t defect_px = 0;
};

// The real defects of a folder or list.
struct RealDefectSet {
  std::string root;
  // "folders", "mvtec" or "list".
  std::string layout;
  // Types in sorted order, each with at least one defect.
  std::vector<std::string> types;
  // Sorted by type, then by file name.
  std::vector<RealDefect> items;
  // Photos whose mask is empty (kept out of `items`), for the caller to report.
  std::vector<std::string> empty_masks;
  // Defects of `type`.
  std::vector<const RealDefect*> OfType(const std::string& type) const;
};

// Reads a folder or list in one of the layouts above. Throws flawforge::Error
// naming the file and the fix for: a missing path, a folder with no type
// folders or no images, a type folder whose images have no masks, an image
// without a mask, a mask of another size than its image, an unreadable file.
RealDefectSet ReadRealDefects(const std::string& path);

// A decoded real defect.
struct RealDefectPixels {
  // Linear float in [0, 1], 1 or 3 channels (8/16-bit files read as sRGB).
  cv::Mat linear;
  // CV_8UC1, 255 where the mask is > 127, else 0.
  cv::Mat mask;
};

// Decodes a defect's image and mask. Throws flawforge::Error naming the file.
RealDefectPixels LoadRealDefect(const RealDefect& defect);

// Reads a mask file as CV_8UC1 0/255 (> 127 of its first channel, 16-bit scaled).
cv::Mat ReadBinaryMask(const std::string& path);

}  // namespace flawforge::dataset
