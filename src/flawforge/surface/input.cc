#include "flawforge/surface/input.h"

#include <glob.h>

#include <algorithm>
#include <filesystem>
#include <opencv2/imgproc.hpp>

#include "flawforge/util/error.h"

namespace flawforge::surface {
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
  builtin.Check();
}

InputOptions ParseInputOptions(const recipe::Dict& dict, const std::string& base_dir) {
  InputOptions o;
  o.images = Resolve(dict.GetString("images", o.images), base_dir);
  o.color_space = dict.GetEnum("color_space", o.color_space, {"srgb", "linear"});
  o.pixel_size_um = dict.GetDouble("pixel_size_um", o.pixel_size_um);
  o.roi_mask = Resolve(dict.GetString("roi_mask", o.roi_mask), base_dir);
  o.bit_depth = static_cast<int>(dict.GetInt("bit_depth", o.bit_depth));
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

InputSource::InputSource(InputOptions options, uint64_t seed)
    : options_(std::move(options)), seed_(seed) {
  if (!options_.images.empty()) files_ = ResolveImages(options_.images);
  if (!options_.roi_mask.empty()) {
    cv::Mat m = image::Read(options_.roi_mask);
    if (m.channels() > 1)
      cv::cvtColor(m, m, m.channels() == 4 ? cv::COLOR_BGRA2GRAY : cv::COLOR_BGR2GRAY);
    m.convertTo(m, CV_8U, m.depth() == CV_16U ? 1.0 / 257.0 : 1.0);
    roi_ = m > 127;
    if (cv::countNonZero(roi_) == 0) {
      throw Error("the region-of-interest mask is all black", options_.roi_mask,
                  "paint the regions where defects may appear white");
    }
  }
}

BaseImage InputSource::Load(int64_t index) const {
  BaseImage b;
  if (files_.empty()) {
    Rng rng(seed_, static_cast<uint64_t>(index), Stream::kSurface);
    b.linear = MakeProceduralSurface(options_.builtin, rng);
    b.source = "builtin:" + options_.builtin.finish;
    b.encoding = image::ColorSpace::kSrgb;
    b.bit_depth = options_.bit_depth == 0 ? 8 : options_.bit_depth;
    return b;
  }
  const std::string& path = files_[static_cast<size_t>(index) % files_.size()];
  const auto encoding =
      options_.color_space == "linear" ? image::ColorSpace::kLinear : image::ColorSpace::kSrgb;
  int in_depth = 8;
  try {
    const cv::Mat raw = image::Read(path);
    in_depth = raw.depth() == CV_8U ? 8 : 16;
    b.linear = image::RawToLinear(raw, encoding, path);
  } catch (const Error& e) {
    throw Error(e.what_text(), e.where(),
                "replace or remove the file from the input, then rerun with --resume");
  }
  b.source = path;
  b.encoding = encoding;
  b.bit_depth = options_.bit_depth == 0 ? in_depth : options_.bit_depth;
  return b;
}

cv::Mat InputSource::RoiMask(cv::Size size) const {
  if (roi_.empty()) return {};
  if (roi_.size() != size) {
    throw Error("the region-of-interest mask is " + std::to_string(roi_.cols) + "x" +
                    std::to_string(roi_.rows) + " but the image is " + std::to_string(size.width) +
                    "x" + std::to_string(size.height),
                options_.roi_mask, "make the mask the same size as the input images");
  }
  return roi_;
}

}  // namespace flawforge::surface
