#include "flawforge/ps/capture.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <numbers>
#include <sstream>

#include "flawforge/image/io.h"
#include "flawforge/ps/material_solver.h"
#include "flawforge/recipe/dict.h"
#include "flawforge/util/error.h"
#include "flawforge/util/file.h"

namespace flawforge::ps {
namespace {

// One non-blank, non-comment line of a text file and its 1-based number.
struct Line {
  int number;
  std::string text;
};

std::vector<Line> ReadLines(const fs::path& path) {
  std::istringstream in(ReadFile(path));
  std::vector<Line> lines;
  std::string text;
  for (int n = 1; std::getline(in, text); ++n) {
    if (!text.empty() && text.back() == '\r') text.pop_back();
    const auto first = text.find_first_not_of(" \t");
    if (first == std::string::npos || text[first] == '#') continue;
    const auto last = text.find_last_not_of(" \t");
    lines.push_back({n, text.substr(first, last - first + 1)});
  }
  return lines;
}

std::string Where(const fs::path& path, int line) {
  return path.string() + ":" + std::to_string(line);
}

// Parses exactly three finite numbers separated by spaces, tabs or commas.
cv::Vec3d ParseTriple(const fs::path& path, const Line& line, const std::string& format) {
  std::string text = line.text;
  std::replace(text.begin(), text.end(), ',', ' ');
  std::istringstream in(text);
  cv::Vec3d v;
  std::string rest;
  if (!(in >> v[0] >> v[1] >> v[2]) || (in >> rest) || !std::isfinite(v[0] + v[1] + v[2])) {
    throw Error("expected three numbers '" + format + "', got '" + line.text + "'",
                Where(path, line.number),
                "write one '" + format + "' per line, numbers separated by spaces");
  }
  return v;
}

cv::Vec3d UnitDirection(const cv::Vec3d& d, const std::string& where, const std::string& fix) {
  const double len = cv::norm(d);
  if (!(len > 1e-9)) throw Error("a light direction is the zero vector", where, fix);
  return d / len;
}

cv::Mat ReadMask(const fs::path& path, cv::Size size) {
  const cv::Mat raw = image::Read(path.string());
  cv::Mat grey;
  if (raw.channels() == 1) {
    grey = raw;
  } else {
    std::vector<cv::Mat> ch;
    cv::split(raw, ch);
    grey = ch[0];
    for (size_t i = 1; i < std::min<size_t>(ch.size(), 3); ++i) cv::max(grey, ch[i], grey);
  }
  if (grey.size() != size) {
    throw Error("the mask is " + std::to_string(grey.cols) + "x" + std::to_string(grey.rows) +
                    " but the images are " + std::to_string(size.width) + "x" +
                    std::to_string(size.height),
                path.string(), "give a mask of the images' size");
  }
  cv::Mat mask = grey > 0;
  return mask;
}

// Reads the images. When every one is a 16-bit grey or colour image (16-bit
// PNGs, as DiLiGenT's), they are kept as their codes with image_scale
// 1 / 65535, so the solvers read them without a float copy; otherwise each is
// converted to linear float (8-bit / 65535, float as it is).
void ReadImages(const std::vector<fs::path>& paths, Capture& capture) {
  std::vector<cv::Mat> raw;
  bool all_16 = true;
  for (const auto& p : paths) {
    capture.image_paths.push_back(p.string());
    raw.push_back(image::Read(p.string()));
    const cv::Mat& r = raw.back();
    all_16 = all_16 && r.depth() == CV_16U && (r.channels() == 1 || r.channels() == 3);
  }
  if (all_16 && !raw.empty()) {
    capture.images = std::move(raw);
    capture.image_scale = 1.0 / 65535.0;
    return;
  }
  for (size_t i = 0; i < raw.size(); ++i) {
    capture.images.push_back(
        image::RawToLinear(std::move(raw[i]), image::ColorSpace::kLinear, paths[i].string()));
  }
  capture.image_scale = 1.0;
}

}  // namespace

Capture ReadDiligentCapture(const std::string& dir_text) {
  const fs::path dir(dir_text);
  const fs::path dirs_path = dir / "light_directions.txt";
  std::error_code ec;
  if (!fs::is_regular_file(dirs_path, ec)) {
    throw Error("the capture folder has no light_directions.txt", dir.string(),
                "add light_directions.txt (one 'x y z' per line) or a rig.yaml");
  }
  Capture capture;
  for (const Line& line : ReadLines(dirs_path)) {
    capture.light_directions.push_back(
        UnitDirection(ParseTriple(dirs_path, line, "x y z"), Where(dirs_path, line.number),
                      "give the direction toward the light, e.g. '0 0 1'"));
  }
  const size_t m = capture.light_directions.size();
  if (m == 0) {
    throw Error("light_directions.txt lists no light", dirs_path.string(),
                "write one 'x y z' line per image");
  }
  const fs::path ints_path = dir / "light_intensities.txt";
  if (fs::is_regular_file(ints_path, ec)) {
    for (const Line& line : ReadLines(ints_path)) {
      const cv::Vec3d e = ParseTriple(ints_path, line, "r g b");
      if (!(e[0] > 0 && e[1] > 0 && e[2] > 0)) {
        throw Error("light intensities must be positive, got '" + line.text + "'",
                    Where(ints_path, line.number), "write positive 'r g b' values");
      }
      capture.light_intensities.push_back(e);
    }
    if (capture.light_intensities.size() != m) {
      throw Error("light_intensities.txt has " + std::to_string(capture.light_intensities.size()) +
                      " lines but light_directions.txt has " + std::to_string(m),
                  ints_path.string(), "give one 'r g b' line per light direction");
    }
  } else {
    capture.light_intensities.assign(m, cv::Vec3d(1, 1, 1));
  }

  std::vector<fs::path> images;
  const fs::path names_path = dir / "filenames.txt";
  if (fs::is_regular_file(names_path, ec)) {
    for (const Line& line : ReadLines(names_path)) {
      const fs::path p = dir / line.text;
      if (!fs::is_regular_file(p, ec)) {
        throw Error("image '" + line.text + "' does not exist", Where(names_path, line.number),
                    "fix the name or add the image to " + dir.string());
      }
      images.push_back(p);
    }
  } else {
    for (const auto& e : fs::directory_iterator(dir)) {
      std::string ext = e.path().extension().string();
      std::transform(ext.begin(), ext.end(), ext.begin(),
                     [](unsigned char c) { return std::tolower(c); });
      const std::string stem = e.path().stem().string();
      if (!e.is_regular_file() || ext != ".png" || stem == "mask" || stem.starts_with("Normal")) {
        continue;
      }
      images.push_back(e.path());
    }
    std::sort(images.begin(), images.end());
  }
  if (images.size() != m) {
    throw Error("found " + std::to_string(images.size()) + " images but " + std::to_string(m) +
                    " light directions",
                fs::is_regular_file(names_path, ec) ? names_path.string() : dir.string(),
                "give exactly one image per line of light_directions.txt (list them in "
                "filenames.txt, in the same order)");
  }
  ReadImages(images, capture);
  const fs::path mask_path = dir / "mask.png";
  if (fs::is_regular_file(mask_path, ec)) {
    capture.mask = ReadMask(mask_path, capture.images[0].size());
  }
  CheckCapture(capture);
  return capture;
}

Capture ReadRigCapture(const std::string& rig_path) {
  const recipe::Dict rig = recipe::Dict::Load(rig_path);
  const fs::path base = fs::path(rig_path).parent_path();
  Capture capture;
  const std::vector<recipe::Dict> lights = rig.ChildList("lights");
  const std::string dir_fix = "give 'direction: [x, y, z]' or 'azimuth_deg' and 'elevation_deg'";
  for (const recipe::Dict& light : lights) {
    const bool has_dir = light.Has("direction");
    const bool has_az = light.Has("azimuth_deg"), has_el = light.Has("elevation_deg");
    cv::Vec3d d;
    if (has_dir) {
      if (has_az || has_el) {
        light.Fail("direction", "give either a direction or azimuth/elevation, not both", dir_fix);
      }
      const std::vector<double> v = light.GetDoubles("direction", {});
      if (v.size() != 3)
        light.Fail("direction", "must have 3 numbers", "write direction: [x, y, z]");
      d = UnitDirection({v[0], v[1], v[2]}, light.LocationOf("direction"), dir_fix);
    } else {
      if (!has_az || !has_el) {
        light.Fail(has_az ? "elevation_deg" : "azimuth_deg", "is missing", dir_fix);
      }
      const double az = light.GetDouble("azimuth_deg", 0) * std::numbers::pi / 180.0;
      const double el = light.GetDouble("elevation_deg", 0) * std::numbers::pi / 180.0;
      if (!(el > 0.0 && el <= std::numbers::pi / 2 + 1e-12)) {
        light.Fail("elevation_deg", "must be in (0, 90] degrees (lights in front of the part)",
                   "give the angle above the image plane, e.g. elevation_deg: 45");
      }
      d = {std::cos(el) * std::cos(az), std::cos(el) * std::sin(az), std::sin(el)};
    }
    cv::Vec3d e(1, 1, 1);
    if (light.Has("intensity")) {
      std::vector<double> v;
      try {
        v = light.GetDoubles("intensity", {});
      } catch (const Error&) {
        try {
          v.assign(3, light.GetDouble("intensity", 1.0));
        } catch (const Error&) {
          light.Fail("intensity", "must be a number or [r, g, b]", "write intensity: 1.0");
        }
      }
      if (v.size() != 3)
        light.Fail("intensity", "must have 3 numbers", "write intensity: [r, g, b]");
      e = {v[0], v[1], v[2]};
      if (!(e[0] > 0 && e[1] > 0 && e[2] > 0)) {
        light.Fail("intensity", "must be positive", "write positive values");
      }
    }
    capture.light_directions.push_back(d);
    capture.light_intensities.push_back(e);
  }
  if (lights.empty()) {
    rig.Fail("lights", "is missing or empty", "list one '- {direction: [x, y, z]}' per image");
  }
  const std::vector<std::string> names = rig.GetStrings("images", {});
  const std::string mask_name = rig.GetString("mask", "");
  if (rig.Has("material")) {
    capture.material =
        std::make_shared<const render::Material>(ParsePsMaterial(rig.Child("material")));
  }
  // The camera only matters to the material solver (its view directions).
  const recipe::Dict camera = rig.Child("camera");
  const std::string camera_type = camera.GetEnum("type", "telecentric", {"telecentric", "pinhole"});
  const bool pinhole = camera_type == "pinhole";
  double fx = 0.0, fy = 0.0, cx = -1.0, cy = -1.0;
  if (pinhole) {
    if (!camera.Has("fx_px")) {
      camera.Fail("fx_px", "a pinhole camera needs its focal length in pixels",
                  "add fx_px (and fy_px, cx_px, cy_px if they differ from the defaults)");
    }
    fx = camera.GetDouble("fx_px", 0.0);
    fy = camera.GetDouble("fy_px", fx);
    cx = camera.GetDouble("cx_px", -1.0);
    cy = camera.GetDouble("cy_px", -1.0);
    if (!(fx > 0.0 && fy > 0.0 && std::isfinite(fx + fy))) {
      camera.Fail(fx > 0.0 ? "fy_px" : "fx_px", "must be a positive focal length in pixels",
                  "give e.g. fx_px: 2000");
    }
  }
  rig.ReportUnused();
  if (names.size() != lights.size()) {
    rig.Fail("images",
             "lists " + std::to_string(names.size()) + " images but 'lights' has " +
                 std::to_string(lights.size()),
             "give exactly one image per light, in the same order");
  }
  std::vector<fs::path> paths;
  std::error_code ec;
  for (const auto& n : names) {
    const fs::path p = base / n;
    if (!fs::is_regular_file(p, ec)) {
      rig.Fail("images", "image '" + n + "' does not exist (" + p.string() + ")",
               "fix the name; paths are relative to the rig file");
    }
    paths.push_back(p);
  }
  ReadImages(paths, capture);
  if (!mask_name.empty()) {
    const fs::path p = base / mask_name;
    if (!fs::is_regular_file(p, ec)) {
      rig.Fail("mask", "mask '" + mask_name + "' does not exist",
               "fix the name or remove 'mask' to use every pixel");
    }
    capture.mask = ReadMask(p, capture.images[0].size());
  }
  if (pinhole) {
    // Unit directions toward the camera centre; pixel centres at integers, image y down.
    const cv::Size size = capture.images[0].size();
    if (cx < 0.0) cx = (size.width - 1) / 2.0;
    if (cy < 0.0) cy = (size.height - 1) / 2.0;
    capture.view_directions.create(size, CV_32FC3);
    for (int r = 0; r < size.height; ++r) {
      auto* v = capture.view_directions.ptr<cv::Vec3f>(r);
      for (int c = 0; c < size.width; ++c) {
        const cv::Vec3d d(-(c - cx) / fx, (r - cy) / fy, 1.0);
        v[c] = cv::Vec3f(d / cv::norm(d));
      }
    }
  }
  CheckCapture(capture);
  return capture;
}

Capture ReadCapture(const std::string& path) {
  std::error_code ec;
  const fs::path p(path);
  if (fs::is_regular_file(p, ec)) {
    const std::string ext = p.extension().string();
    if (ext == ".yaml" || ext == ".yml") return ReadRigCapture(path);
    throw Error("a capture is a folder or a rig .yaml file", path,
                "give the folder with light_directions.txt, or the rig file");
  }
  if (!fs::is_directory(p, ec)) {
    throw Error("capture folder does not exist", path, "check the INPUT_DIR path");
  }
  if (fs::is_regular_file(p / "light_directions.txt", ec)) return ReadDiligentCapture(path);
  if (fs::is_regular_file(p / "rig.yaml", ec)) return ReadRigCapture((p / "rig.yaml").string());
  throw Error("the folder holds neither light_directions.txt (DiLiGenT layout) nor rig.yaml", path,
              "add light_directions.txt and light_intensities.txt, or a rig.yaml");
}

}  // namespace flawforge::ps
