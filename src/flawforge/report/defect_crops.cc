#include "flawforge/report/defect_crops.h"

#include <algorithm>
#include <cmath>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "flawforge/image/io.h"
#include "flawforge/report/report.h"
#include "flawforge/util/error.h"

namespace flawforge::report {
namespace {

cv::Mat ToBgr8(const cv::Mat& image) {
  cv::Mat d = ToDisplay8(image);
  if (d.channels() == 1) {
    cv::cvtColor(d, d, cv::COLOR_GRAY2BGR);
  } else if (d.channels() == 4) {
    cv::cvtColor(d, d, cv::COLOR_BGRA2BGR);
  }
  return d;
}

// Grey levels of `bgr8` stretched from its 1st to its 99th percentile.
void Stretch(cv::Mat* bgr8) {
  cv::Mat grey;
  cv::cvtColor(*bgr8, grey, cv::COLOR_BGR2GRAY);
  int hist[256] = {};
  for (int y = 0; y < grey.rows; ++y) {
    const uint8_t* p = grey.ptr<uint8_t>(y);
    for (int x = 0; x < grey.cols; ++x) ++hist[p[x]];
  }
  const int64_t n = static_cast<int64_t>(grey.total());
  int lo = 0, hi = 255;
  int64_t acc = 0;
  for (int v = 0; v < 256; ++v) {
    acc += hist[v];
    if (acc * 100 >= n) {
      lo = v;
      break;
    }
  }
  acc = 0;
  for (int v = 255; v >= 0; --v) {
    acc += hist[v];
    if (acc * 100 >= n) {
      hi = v;
      break;
    }
  }
  if (hi - lo < 2) return;  // flat crop: nothing to stretch
  const double scale = 255.0 / (hi - lo);
  bgr8->convertTo(*bgr8, CV_8U, scale, -lo * scale);
}

}  // namespace

void CropOptions::Check() const {
  FF_CHECK_OPTION(side_px >= 16 && side_px <= 4096, "side_px", "use a crop side of 16..4096 px");
  FF_CHECK_OPTION(margin >= 0 && margin <= 10, "margin", "use a margin of 0..10 box sides");
  FF_CHECK_OPTION(min_window_px >= 2, "min_window_px", "use a window of at least 2 px");
  FF_CHECK_OPTION(outline_px >= 0 && outline_px <= 16, "outline_px", "use an outline of 0..16 px");
}

cv::Mat ToDisplay8(const cv::Mat& image) {
  FF_CHECK(!image.empty());
  switch (image.depth()) {
    case CV_8U:
      return image;
    case CV_16U: {
      cv::Mat out;
      image.convertTo(out, CV_8U, 1.0 / 257.0);
      return out;
    }
    case CV_32F:
      return image::ToFixed(image, 8, image::ColorSpace::kSrgb);
    default: {
      cv::Mat f;
      image.convertTo(f, CV_32F);
      return image::ToFixed(f, 8, image::ColorSpace::kSrgb);
    }
  }
}

cv::Rect DefectWindow(const cv::Mat& mask, const CropOptions& options) {
  FF_CHECK(mask.type() == CV_8UC1);
  const cv::Rect box = cv::boundingRect(mask);
  double cx = mask.cols / 2.0, cy = mask.rows / 2.0;
  int side = options.min_window_px;
  if (box.area() > 0) {
    cx = box.x + box.width / 2.0;
    cy = box.y + box.height / 2.0;
    const int longer = std::max(box.width, box.height);
    side = std::max(side, static_cast<int>(std::lround(longer * (1.0 + 2.0 * options.margin))));
  }
  int x = static_cast<int>(std::lround(cx - side / 2.0));
  int y = static_cast<int>(std::lround(cy - side / 2.0));
  // Slide into the image where the window fits; centre it where it does not.
  x = side <= mask.cols ? std::clamp(x, 0, mask.cols - side) : (mask.cols - side) / 2;
  y = side <= mask.rows ? std::clamp(y, 0, mask.rows - side) : (mask.rows - side) / 2;
  return {x, y, side, side};
}

void DrawMaskOutline(cv::Mat* bgr8, const cv::Mat& mask, const cv::Scalar& colour_bgr,
                     int width_px) {
  FF_CHECK(bgr8 != nullptr && bgr8->type() == CV_8UC3 && mask.type() == CV_8UC1 &&
           mask.size() == bgr8->size());
  if (width_px <= 0) return;
  const cv::Mat inside = mask > 0;
  cv::Mat grown;
  cv::dilate(inside, grown,
             cv::getStructuringElement(cv::MORPH_ELLIPSE, {2 * width_px + 1, 2 * width_px + 1}));
  bgr8->setTo(colour_bgr, grown & ~inside);
}

cv::Mat DefectCrop(const cv::Mat& image, const cv::Mat& mask, const CropOptions& options,
                   const std::string& label) {
  options.Check();
  if (image.size() != mask.size()) {
    throw Error("the defect mask is " + std::to_string(mask.cols) + "x" +
                    std::to_string(mask.rows) + " but its image is " + std::to_string(image.cols) +
                    "x" + std::to_string(image.rows),
                {}, "give a mask of the image's size");
  }
  const cv::Mat bin = mask.type() == CV_8UC1 ? (mask > 0) : cv::Mat();
  FF_CHECK_MSG(!bin.empty(), "the mask is CV_8UC1");
  const cv::Rect window = DefectWindow(bin, options);
  const cv::Rect inside = window & cv::Rect(0, 0, image.cols, image.rows);
  cv::Mat crop(window.size(), CV_8UC3, cv::Scalar(128, 128, 128));
  cv::Mat crop_mask(window.size(), CV_8UC1, cv::Scalar(0));
  const cv::Rect at(inside.x - window.x, inside.y - window.y, inside.width, inside.height);
  ToBgr8(image(inside)).copyTo(crop(at));
  bin(inside).copyTo(crop_mask(at));
  if (options.stretch) Stretch(&crop);

  const cv::Size out_size(options.side_px, options.side_px);
  cv::Mat shown, shown_mask;
  // Enlarged crops keep their pixels square (a 3-px pit stays 3 blocks);
  // shrunk ones are averaged. The mask keeps every output pixel a defect pixel falls in.
  const bool enlarge = window.width < options.side_px;
  cv::resize(crop, shown, out_size, 0, 0, enlarge ? cv::INTER_NEAREST : cv::INTER_AREA);
  if (enlarge) {
    cv::resize(crop_mask, shown_mask, out_size, 0, 0, cv::INTER_NEAREST);
  } else {
    cv::resize(crop_mask, shown_mask, out_size, 0, 0, cv::INTER_AREA);
    shown_mask = shown_mask > 0;
  }
  DrawMaskOutline(&shown, shown_mask, options.outline_bgr, options.outline_px);
  if (!label.empty()) {
    const int strip = std::max(14, options.side_px / 9);
    const double scale = strip / 30.0;
    cv::Mat band = shown(cv::Rect(0, options.side_px - strip, options.side_px, strip));
    band.convertTo(band, -1, 0.35);
    cv::putText(shown, label, {3, options.side_px - strip / 4 - 1}, cv::FONT_HERSHEY_SIMPLEX, scale,
                cv::Scalar(255, 255, 255), 1, cv::LINE_AA);
  }
  return shown;
}

cv::Mat OutlinedThumbnail(const cv::Mat& image, const std::vector<cv::Mat>& masks,
                          const std::vector<cv::Scalar>& colours_bgr, int max_side_px) {
  FF_CHECK(max_side_px >= 1 && !image.empty());
  const int longer = std::max(image.cols, image.rows);
  const double scale = std::min(1.0, static_cast<double>(max_side_px) / longer);
  const cv::Size size(std::max(1, static_cast<int>(std::lround(image.cols * scale))),
                      std::max(1, static_cast<int>(std::lround(image.rows * scale))));
  cv::Mat thumb;
  cv::resize(ToBgr8(image), thumb, size, 0, 0, cv::INTER_AREA);
  const std::vector<cv::Scalar> colours =
      colours_bgr.empty() ? std::vector<cv::Scalar>{cv::Scalar(0, 200, 255)} : colours_bgr;
  for (size_t k = 0; k < masks.size(); ++k) {
    if (masks[k].size() != image.size()) {
      throw Error("a defect mask is not the size of its image", {},
                  "give masks of the image's size");
    }
    cv::Mat small;
    cv::resize(masks[k] > 0, small, size, 0, 0, cv::INTER_AREA);
    DrawMaskOutline(&thumb, small > 0, colours[k % colours.size()], 1);
  }
  return thumb;
}

cv::Mat ContactSheet(const std::vector<cv::Mat>& tiles, int columns, int gap_px,
                     const cv::Scalar& background_bgr) {
  FF_CHECK(columns >= 1 && gap_px >= 0);
  if (tiles.empty()) return {};
  int cell_w = 0, cell_h = 0;
  for (const cv::Mat& t : tiles) {
    cell_w = std::max(cell_w, t.cols);
    cell_h = std::max(cell_h, t.rows);
  }
  const int n = static_cast<int>(tiles.size());
  const int cols = std::min(columns, n);
  const int rows = (n + cols - 1) / cols;
  cv::Mat sheet(rows * cell_h + (rows + 1) * gap_px, cols * cell_w + (cols + 1) * gap_px, CV_8UC3,
                background_bgr);
  for (int i = 0; i < n; ++i) {
    if (tiles[static_cast<size_t>(i)].empty()) continue;
    const cv::Mat t = ToBgr8(tiles[static_cast<size_t>(i)]);
    const int x = gap_px + (i % cols) * (cell_w + gap_px) + (cell_w - t.cols) / 2;
    const int y = gap_px + (i / cols) * (cell_h + gap_px) + (cell_h - t.rows) / 2;
    t.copyTo(sheet(cv::Rect(x, y, t.cols, t.rows)));
  }
  return sheet;
}

std::string ImageDataUri(const cv::Mat& image, const std::string& format, int jpeg_quality) {
  FF_CHECK(format == ".jpg" || format == ".png");
  const cv::Mat shown = ToDisplay8(image);
  std::vector<uchar> bytes;
  std::vector<int> params;
  if (format == ".jpg") params = {cv::IMWRITE_JPEG_QUALITY, std::clamp(jpeg_quality, 1, 100)};
  if (!cv::imencode(format, shown, bytes, params)) {
    throw Error("could not encode an image as " + format, {}, "report this as a bug");
  }
  return std::string(format == ".jpg" ? "data:image/jpeg;base64," : "data:image/png;base64,") +
         Base64(std::string(bytes.begin(), bytes.end()));
}

}  // namespace flawforge::report
