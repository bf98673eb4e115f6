#include "flawforge/photo/input.h"

#include <glob.h>

#include <algorithm>
#include <filesystem>
#include <map>
#include <opencv2/imgproc.hpp>

#include "flawforge/util/error.h"

namespace flawforge::photo {
namespace fs = std::filesystem;

namespace {

bool IsImageExtension(const fs::path& p) {
  std::string ext = p.extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(), ::tolower);
  static const char* const kExts[] = {".png", ".jpg", ".jpeg", ".tif", ".tiff", ".exr", ".bmp"};
  return std::any_of(std::begin(kExts), std::end(kExts), [&](const char* e) { return ext == e; });
}

std::string Resolve(const std::string& path, const std::string& base_dir) {
  if (path.empty() || fs::path(path).is_absolute() || base_dir.empty()) return path;
  return (fs::path(base_dir) / path).lexically_normal().string();
}

// A mask file as 0/255 CV_8UC1.
cv::Mat ReadBinaryMask(const std::string& path) {
  cv::Mat m = image::Read(path);
  if (m.channels() > 1)
    cv::cvtColor(m, m, m.channels() == 4 ? cv::COLOR_BGRA2GRAY : cv::COLOR_BGR2GRAY);
  if (m.depth() == CV_32F) {
    m.convertTo(m, CV_8U, 255.0);
  } else {
    m.convertTo(m, CV_8U, m.depth() == CV_16U ? 1.0 / 257.0 : 1.0);
  }
  cv::Mat roi = m > 127;
  if (cv::countNonZero(roi) == 0) {
    throw Error("the region-of-interest mask is all black", path,
                "paint the regions where defects may appear white");
  }
  return roi;
}

}  // namespace

void ProceduralOptions::Check() const {
  FF_CHECK_OPTION(finish == "brushed" || finish == "cast" || finish == "ground", "finish",
                  "use brushed, cast or ground");
  FF_CHECK_OPTION(width >= 16 && width <= 16384, "width", "use 16..16384 pixels");
  FF_CHECK_OPTION(height >= 16 && height <= 16384, "height", "use 16..16384 pixels");
  FF_CHECK_OPTION(base_level > 0 && base_level < 1, "base_level", "use a reflectance in (0, 1)");
  FF_CHECK_OPTION(texture_strength >= 0 && texture_strength <= 4, "texture_strength",
                  "use 0..4 (1 is the default)");
  FF_CHECK_OPTION(tint_bgr.size() == 3, "tint_bgr", "give three values [b, g, r]");
}

void InputOptions::Check() const {
  FF_CHECK_OPTION(color_space == "srgb" || color_space == "linear", "color_space",
                  "use srgb or linear");
  FF_CHECK_OPTION(pixel_size_um > 0 && pixel_size_um <= 1e5, "pixel_size_um",
                  "give the size of one pixel on the part in micrometres, e.g. 40");
  FF_CHECK_OPTION(bit_depth == 0 || bit_depth == 8 || bit_depth == 16, "bit_depth",
                  "use 8 or 16 (or 0 to keep the input's)");
  FF_CHECK_OPTION(foreground == "none" || foreground == "auto" || foreground == "auto_dark",
                  "foreground", "use none, auto or auto_dark");
  builtin.Check();
}

InputOptions ParseInputOptions(const recipe::Dict& dict, const std::string& base_dir) {
  InputOptions o;
  o.images = Resolve(dict.GetString("images", o.images), base_dir);
  o.color_space = dict.GetEnum("color_space", o.color_space, {"srgb", "linear"});
  o.pixel_size_um = dict.GetDouble("pixel_size_um", o.pixel_size_um);
  o.roi_mask = Resolve(dict.GetString("roi_mask", o.roi_mask), base_dir);
  o.bit_depth = static_cast<int>(dict.GetInt("bit_depth", o.bit_depth));
  o.foreground = dict.GetEnum("foreground", o.foreground, {"none", "auto", "auto_dark"});
  dict.Checked([&] { o.Check(); });
  if (o.images.empty() || dict.Has("builtin")) {
    const recipe::Dict b = dict.Child("builtin");
    auto& p = o.builtin;
    p.finish = b.GetEnum("finish", p.finish, {"brushed", "cast", "ground"});
    p.width = static_cast<int>(b.GetInt("width", p.width));
    p.height = static_cast<int>(b.GetInt("height", p.height));
    p.base_level = b.GetDouble("base_level", p.base_level);
    p.texture_strength = b.GetDouble("texture_strength", p.texture_strength);
    p.lay_angle_deg = b.GetDist("lay_angle_deg", p.lay_angle_deg);
    p.tint_bgr = b.GetDoubles("tint_bgr", p.tint_bgr);
    p.color = b.GetBool("color", p.color);
    b.Checked([&] { p.Check(); });
    if (!o.images.empty()) {
      dict.Fail(
          "builtin", "cannot be used together with 'images'",
          "remove one of them: 'images' for your photos, 'builtin' for the procedural surface");
    }
  }
  return o;
}

std::vector<std::string> ResolveImages(const std::string& spec) {
  std::vector<std::string> files;
  std::error_code ec;
  if (fs::is_directory(spec, ec)) {
    for (const auto& e : fs::directory_iterator(spec, ec)) {
      if (e.is_regular_file() && IsImageExtension(e.path())) files.push_back(e.path().string());
    }
    if (ec) throw Error("could not list folder: " + ec.message(), spec, "check its permissions");
  } else if (spec.find_first_of("*?[") != std::string::npos) {
    glob_t g{};
    const int rc = ::glob(spec.c_str(), 0, nullptr, &g);
    if (rc == 0) {
      for (size_t i = 0; i < g.gl_pathc; ++i) {
        if (IsImageExtension(g.gl_pathv[i]) && fs::is_regular_file(g.gl_pathv[i], ec)) {
          files.emplace_back(g.gl_pathv[i]);
        }
      }
    }
    globfree(&g);
  } else if (fs::is_regular_file(spec, ec)) {
    files.push_back(spec);
  } else {
    throw Error("input images not found", spec,
                "give a folder, a glob such as 'photos/*.png', or an image file");
  }
  std::sort(files.begin(), files.end());
  if (files.empty()) {
    throw Error("no images (.png, .jpg, .tif, .exr, .bmp) match the input", spec,
                "check the folder or glob in input.images");
  }
  return files;
}

std::vector<std::string> MatchMasks(const std::vector<std::string>& images,
                                    const std::vector<std::string>& masks,
                                    const std::string& mask_spec) {
  std::map<std::string, std::string> by_stem;
  for (const auto& m : masks) by_stem.emplace(fs::path(m).stem().string(), m);
  std::vector<std::string> out;
  for (const auto& image : images) {
    const std::string stem = fs::path(image).stem().string();
    std::string found;
    for (const std::string& key : {stem + "_mask", stem + "_roi", stem}) {
      const auto it = by_stem.find(key);
      // An image never serves as its own mask (masks beside their images).
      if (it != by_stem.end() && it->second != image) {
        found = it->second;
        break;
      }
    }
    if (found.empty()) {
      std::string fix = "add " + stem;
      fix.append("_mask.png (or ").append(stem).append("_roi.png, ").append(stem);
      fix.append(".png) to the masks, or remove the image from input.images");
      throw Error("no region-of-interest mask matches this image in '" + mask_spec + "'", image,
                  fix);
    }
    out.push_back(found);
  }
  return out;
}

cv::Mat FindForeground(const cv::Mat& linear, bool dark_part) {
  FF_CHECK(linear.depth() == CV_32F);
  cv::Mat grey;
  if (linear.channels() == 3) {
    cv::cvtColor(linear, grey, cv::COLOR_BGR2GRAY);
  } else {
    grey = linear.clone();
  }
  // The square root spreads the dark levels (where backgrounds usually sit)
  // before the 8-bit histogram.
  cv::sqrt(cv::max(grey, 0.0), grey);
  cv::Mat grey8;
  grey.convertTo(grey8, CV_8U, 255.0);
  const int side = std::min(grey8.cols, grey8.rows);
  const double sigma = std::max(1.0, side / 200.0);
  cv::GaussianBlur(grey8, grey8, cv::Size(), sigma);
  cv::Mat part;
  const double t =
      cv::threshold(grey8, part, 0, 255,
                    (dark_part ? cv::THRESH_BINARY_INV : cv::THRESH_BINARY) | cv::THRESH_OTSU);
  // Bimodality: the share of the grey variance between the two classes.
  // A single mode split at its middle gives <= 0.75 (uniform) or 0.64
  // (gaussian); a part on a distinct background gives well over 0.85.
  cv::Scalar mean, sd;
  cv::meanStdDev(grey8, mean, sd);
  const double total_var = sd[0] * sd[0];
  const cv::Mat low = grey8 <= t;
  const double n_low = cv::countNonZero(low), n = static_cast<double>(grey8.total());
  if (total_var <= 0.0 || n_low <= 0.0 || n_low >= n) return {};
  const double mean_low = cv::mean(grey8, low)[0], mean_high = cv::mean(grey8, ~low)[0];
  const double w = n_low / n;
  const double between = w * (1.0 - w) * (mean_high - mean_low) * (mean_high - mean_low);
  if (between / total_var < 0.85) return {};
  // Opening removes specks of the part's grey level on the background,
  // closing fills cracks and pores of the part.
  const int k = std::max(3, (side / 100) | 1);
  const cv::Mat kernel = cv::getStructuringElement(cv::MORPH_ELLIPSE, cv::Size(k, k));
  cv::morphologyEx(part, part, cv::MORPH_OPEN, kernel);
  cv::morphologyEx(part, part, cv::MORPH_CLOSE, kernel);
  cv::Mat labels, stats, centroids;
  const int num = cv::connectedComponentsWithStats(part, labels, stats, centroids, 8, CV_32S);
  if (num < 2) return {};
  int largest = 1;
  for (int i = 2; i < num; ++i) {
    if (stats.at<int>(i, cv::CC_STAT_AREA) > stats.at<int>(largest, cv::CC_STAT_AREA)) largest = i;
  }
  part = labels == largest;
  // Holes (background regions that do not reach the image border) are part:
  // a dark blowhole or stain is on the part, not behind it.
  cv::Mat outside;
  cv::copyMakeBorder(~part, outside, 1, 1, 1, 1, cv::BORDER_CONSTANT, cv::Scalar(255));
  cv::floodFill(outside, cv::Point(0, 0), cv::Scalar(128));
  part = outside(cv::Rect(1, 1, part.cols, part.rows)) != 128;
  // Almost no background: the part fills the image.
  if (cv::countNonZero(part) >= 0.98 * n) return {};
  return part;
}

InputSource::InputSource(InputOptions options, uint64_t seed)
    : options_(std::move(options)), seed_(seed) {
  if (!options_.images.empty()) files_ = ResolveImages(options_.images);
  if (options_.roi_mask.empty()) return;
  std::error_code ec;
  if (fs::is_regular_file(options_.roi_mask, ec)) {
    roi_ = ReadBinaryMask(options_.roi_mask);
    return;
  }
  if (files_.empty()) {
    throw Error("a folder or glob of ROI masks needs photos to match them to", options_.roi_mask,
                "give one mask file for the built-in surface, or set input.images");
  }
  roi_files_ = MatchMasks(files_, ResolveImages(options_.roi_mask), options_.roi_mask);
}

// A photo smaller than this on a side is an error: a 1-pixel "photo" (an
// export gone wrong, a placeholder) would otherwise yield samples silently.
constexpr int kMinSidePx = 8;

BaseImage InputSource::Load(int64_t index) const {
  BaseImage b;
  if (files_.empty()) {
    Rng rng(seed_, static_cast<uint64_t>(index), Stream::kSurface);
    b.linear = MakeProceduralSurface(options_.builtin, rng);
    b.source = "builtin:" + options_.builtin.finish;
    b.encoding = image::ColorSpace::kSrgb;
    b.bit_depth = options_.bit_depth == 0 ? 8 : options_.bit_depth;
    AddMasks(b);
    return b;
  }
  const std::string& path = files_[static_cast<size_t>(index) % files_.size()];
  const auto encoding =
      options_.color_space == "linear" ? image::ColorSpace::kLinear : image::ColorSpace::kSrgb;
  int in_depth = 8;
  try {
    const cv::Mat raw = image::Read(path);
    if (raw.cols < kMinSidePx || raw.rows < kMinSidePx) {
      throw Error("the photo is " + std::to_string(raw.cols) + "x" + std::to_string(raw.rows) +
                      " pixels: too small to hold a defect (at least " +
                      std::to_string(kMinSidePx) + " px a side)",
                  path, "replace it with a photo of the part");
    }
    in_depth = raw.depth() == CV_8U ? 8 : 16;
    b.linear = image::RawToLinear(raw, encoding, path);
  } catch (const Error& e) {
    throw Error(e.what_text(), e.where(),
                "replace or remove the file from the input, then rerun with --resume");
  }
  b.source = path;
  b.encoding = encoding;
  b.bit_depth = options_.bit_depth == 0 ? in_depth : options_.bit_depth;
  if (!roi_files_.empty()) {
    const std::string& roi_path = roi_files_[static_cast<size_t>(index) % files_.size()];
    b.roi = ReadBinaryMask(roi_path);
    CheckRoiSize(b, roi_path);
  }
  AddMasks(b);
  return b;
}

void InputSource::AddMasks(BaseImage& b) const {
  if (b.roi.empty() && !roi_.empty()) {
    b.roi = roi_;
    CheckRoiSize(b, options_.roi_mask);
  }
  if (options_.foreground != "none") {
    b.foreground = FindForeground(b.linear, options_.foreground == "auto_dark");
  }
}

void InputSource::CheckRoiSize(const BaseImage& b, const std::string& roi_path) {
  const cv::Size size = b.linear.size();
  if (b.roi.size() == size) return;
  throw Error("the region-of-interest mask is " + std::to_string(b.roi.cols) + "x" +
                  std::to_string(b.roi.rows) + " but the image " + b.source + " is " +
                  std::to_string(size.width) + "x" + std::to_string(size.height),
              roi_path, "make the mask the same size as its image");
}

}  // namespace flawforge::photo
