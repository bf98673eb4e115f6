// Pictures of defects for HTML pages: a square 8-bit crop around a defect
// with its mask outlined, a whole sample shrunk to a thumbnail with its
// outlines, crops laid out as a contact sheet, and an image as a data URI.
//
// Used by `info --html` (synthetic crops beside a user's real ones) and by
// `fit-defects`' report, so that both show defects the same way: the same
// context around the defect, the same side, the same outline.
#pragma once

#include <opencv2/core.hpp>
#include <string>
#include <vector>

namespace flawforge::report {

// How a defect crop is cut and drawn.
struct CropOptions {
  // Side of the square output crop, pixels.
  int side_px = 128;
  // Context on each side of the defect's bounding box, as a fraction of the box's longer side.
  double margin = 0.6;
  // Smallest window cut from the image, pixels, so that a 3-px pit shows its surroundings.
  int min_window_px = 48;
  // Outline colour (BGR, 8-bit) and width in output pixels; width 0 draws no outline.
  cv::Scalar outline_bgr = cv::Scalar(0, 200, 255);
  int outline_px = 1;
  // Stretch the crop's grey levels from its 1st to its 99th percentile (faint defects become
  // visible, but crops no longer compare in brightness).
  bool stretch = false;
  // Throws flawforge::Error naming the bad field.
  void Check() const;
};

// An image for display: 8-bit, same channels. Float images are linear light in
// [0, 1] and get the sRGB curve; 8-bit images are taken as already encoded for
// display; 16-bit ones are scaled to 8 bits.
cv::Mat ToDisplay8(const cv::Mat& image);

// The square window (in image pixels) that `DefectCrop` cuts around the
// non-zero pixels of `mask`: the bounding box grown by the margin, at least
// min_window_px, centred on the box and moved to lie inside the image where
// it fits. An empty mask gives the centred window of min_window_px.
cv::Rect DefectWindow(const cv::Mat& mask, const CropOptions& options);

// A CV_8UC3 crop of side_px x side_px around the defect of `mask` (CV_8UC1,
// non-zero = defect, the image's size) in `image` (any of ToDisplay8's
// types, grey or BGR). The outline is drawn just outside the mask so the
// defect's own pixels stay visible; where the window leaves the image the
// crop is padded with mid-grey. A non-empty `label` is written in a strip at
// the bottom. Throws flawforge::Error on an image and mask of different sizes.
cv::Mat DefectCrop(const cv::Mat& image, const cv::Mat& mask, const CropOptions& options,
                   const std::string& label = {});

// Draws the outline of `mask` (CV_8UC1, `bgr8`'s size) just outside it, in
// place, `width_px` pixels wide.
void DrawMaskOutline(cv::Mat* bgr8, const cv::Mat& mask, const cv::Scalar& colour_bgr,
                     int width_px = 1);

// `image` shrunk (never enlarged) so that its longer side is at most
// `max_side_px`, as CV_8UC3, with the outline of each of `masks` (image size)
// in `colours_bgr[k % colours_bgr.size()]`. A defect smaller than a
// thumbnail pixel still gets an outline (the shrunk mask keeps any pixel that
// a defect pixel falls in).
cv::Mat OutlinedThumbnail(const cv::Mat& image, const std::vector<cv::Mat>& masks,
                          const std::vector<cv::Scalar>& colours_bgr, int max_side_px);

// Lays `tiles` (8-bit, grey or BGR, any sizes) out row by row in a grid of
// `columns` cells as large as the largest tile, `gap_px` apart, each tile
// centred in its cell, on `background_bgr`. CV_8UC3; empty for no tiles.
cv::Mat ContactSheet(const std::vector<cv::Mat>& tiles, int columns, int gap_px = 4,
                     const cv::Scalar& background_bgr = cv::Scalar(40, 40, 40));

// `image` (8-bit, grey or BGR; other depths go through ToDisplay8) as a
// `data:image/jpeg;base64,...` URI (`format` ".jpg", with `jpeg_quality`) or
// `data:image/png;base64,...` (".png"). JPEG keeps a page of many crops small.
std::string ImageDataUri(const cv::Mat& image, const std::string& format = ".jpg",
                         int jpeg_quality = 85);

}  // namespace flawforge::report
