#include "flawforge/dataset/real_defects.h"

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <map>
#include <opencv2/imgproc.hpp>
#include <set>
#include <tuple>

#include "flawforge/image/io.h"
#include "flawforge/util/error.h"

namespace flawforge::dataset {
namespace fs = std::filesystem;

namespace {

std::string Lower(std::string s) {
  std::transform(s.begin(), s.end(), s.begin(), [](unsigned char c) { return std::tolower(c); });
  return s;
}

bool IsImageFile(const fs::path& p) {
  static const std::set<std::string> kExts = {".png", ".jpg",  ".jpeg", ".bmp",
                                              ".tif", ".tiff", ".exr"};
  std::error_code ec;
  return kExts.count(Lower(p.extension().string())) != 0 && fs::is_regular_file(p, ec);
}

bool IsMaskStem(const std::string& stem) {
  const std::string s = Lower(stem);
  return s.size() > 5 && s.compare(s.size() - 5, 5, "_mask") == 0;
}

bool IsDir(const fs::path& p) {
  std::error_code ec;
  return fs::is_directory(p, ec);
}

// Image files of a folder, sorted by name.
std::vector<fs::path> ImageFiles(const fs::path& dir) {
  std::vector<fs::path> files;
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(dir, ec)) {
    if (IsImageFile(e.path())) files.push_back(e.path());
  }
  if (ec) throw Error("could not list folder: " + ec.message(), dir.string(), "check permissions");
  std::sort(files.begin(), files.end());
  return files;
}

// The mask of `image` in `mask_dir`: STEM_mask.* first, then STEM.png beside a
// non-PNG image. Empty when there is none.
fs::path FindMask(const fs::path& image, const fs::path& mask_dir) {
  const std::string stem = image.stem().string();
  for (const char* ext : {".png", ".bmp", ".tif", ".tiff", ".jpg"}) {
    fs::path m = mask_dir / (stem + "_mask" + ext);
    if (IsImageFile(m)) return m;
  }
  fs::path png = mask_dir / (stem + ".png");
  if (png != image && IsImageFile(png)) return png;
  return {};
}

RealDefect Check(const std::string& type, const fs::path& image, const fs::path& mask) {
  RealDefect d;
  d.type = type;
  d.image_path = image.string();
  d.mask_path = mask.string();
  const cv::Mat img = image::Read(d.image_path);
  const cv::Mat m = ReadBinaryMask(d.mask_path);
  if (img.empty() || img.cols < 2 || img.rows < 2) {
    throw Error("the defect photo has fewer than 2x2 pixels", d.image_path,
                "replace it or remove it from the folder");
  }
  if (m.size() != img.size()) {
    throw Error("the mask is " + std::to_string(m.cols) + "x" + std::to_string(m.rows) +
                    " but its photo is " + std::to_string(img.cols) + "x" +
                    std::to_string(img.rows),
                d.mask_path, "give each photo a mask of the same size (white = defect)");
  }
  d.width = img.cols;
  d.height = img.rows;
  d.defect_px = cv::countNonZero(m);
  return d;
}

// The photos of one type folder; masks in `mask_dir` (the same folder unless MVTec).
void ReadTypeFolder(const std::string& type, const fs::path& dir, const fs::path& mask_dir,
                    RealDefectSet* set) {
  const std::vector<fs::path> files = ImageFiles(dir);
  std::vector<fs::path> images;
  // A file is a mask when its stem ends in _mask, or when it is a PNG whose
  // stem is also a non-PNG image's (NAME.jpg + NAME.png).
  std::set<std::string> non_png_stems;
  for (const fs::path& f : files) {
    if (Lower(f.extension().string()) != ".png") non_png_stems.insert(f.stem().string());
  }
  for (const fs::path& f : files) {
    const bool is_mask = IsMaskStem(f.stem().string()) ||
                         (mask_dir == dir && Lower(f.extension().string()) == ".png" &&
                          non_png_stems.count(f.stem().string()) != 0);
    if (!is_mask) images.push_back(f);
  }
  if (images.empty()) {
    throw Error("the type folder holds no defect photos", dir.string(),
                "put NAME.jpg + NAME.png (mask) or NAME.png + NAME_mask.png pairs in it");
  }
  std::vector<fs::path> masks_of(images.size());
  size_t with_mask = 0;
  for (size_t i = 0; i < images.size(); ++i) {
    masks_of[i] = FindMask(images[i], mask_dir);
    if (!masks_of[i].empty()) ++with_mask;
  }
  if (with_mask == 0) {
    throw Error(
        "no photo of this type folder has a mask (" + std::to_string(images.size()) + " photo(s))",
        dir.string(),
        "add a mask per photo in " + mask_dir.string() +
            ": NAME_mask.png, or NAME.png beside NAME.jpg (white = defect, same size)");
  }
  for (size_t i = 0; i < images.size(); ++i) {
    if (masks_of[i].empty()) {
      throw Error("the defect photo has no mask", images[i].string(),
                  "add " + images[i].stem().string() + "_mask.png (white = defect, same size) in " +
                      mask_dir.string() + ", or remove the photo");
    }
    RealDefect d = Check(type, images[i], masks_of[i]);
    if (d.defect_px == 0) {
      set->empty_masks.push_back(d.image_path);
    } else {
      set->items.push_back(std::move(d));
    }
  }
}

RealDefectSet ReadList(const fs::path& list) {
  RealDefectSet set;
  set.root = list.string();
  set.layout = "list";
  std::ifstream in(list);
  if (!in) throw Error("cannot read the list of defect photos", list.string(), "check the path");
  std::string line;
  int line_no = 0;
  const fs::path base = list.parent_path();
  while (std::getline(in, line)) {
    ++line_no;
    while (!line.empty() && (line.back() == '\r' || line.back() == ' ')) line.pop_back();
    if (line.empty() || line[0] == '#') continue;
    const fs::path img = fs::path(line).is_absolute() ? fs::path(line) : base / line;
    const std::string where = list.string() + ":" + std::to_string(line_no);
    if (!IsImageFile(img)) {
      throw Error("the listed defect photo does not exist or is not an image", where,
                  "fix the path (relative to the list's folder)");
    }
    const std::string type = img.parent_path().filename().string();
    const fs::path mask = FindMask(img, img.parent_path());
    if (mask.empty()) {
      throw Error("the listed defect photo has no mask", where,
                  "add " + img.stem().string() + "_mask.png beside it");
    }
    RealDefect d = Check(type, img, mask);
    if (d.defect_px == 0) {
      set.empty_masks.push_back(d.image_path);
    } else {
      set.items.push_back(std::move(d));
    }
  }
  if (set.items.empty()) {
    throw Error("the list names no defect photo with a non-empty mask", list.string(),
                "list image paths, one per line, relative to the list's folder");
  }
  return set;
}

}  // namespace

std::vector<const RealDefect*> RealDefectSet::OfType(const std::string& type) const {
  std::vector<const RealDefect*> out;
  for (const RealDefect& d : items) {
    if (d.type == type) out.push_back(&d);
  }
  return out;
}

cv::Mat ReadBinaryMask(const std::string& path) {
  cv::Mat m = image::Read(path);
  if (m.channels() > 1) {
    std::vector<cv::Mat> ch;
    cv::split(m, ch);
    m = ch[0];
  }
  if (m.depth() == CV_16U) m.convertTo(m, CV_8U, 1.0 / 257.0);
  if (m.depth() == CV_32F) m.convertTo(m, CV_8U, 255.0);
  if (m.depth() != CV_8U) {
    throw Error("the mask is not an 8/16-bit or float image", path, "save it as an 8-bit PNG");
  }
  return m > 127;
}

RealDefectSet ReadRealDefects(const std::string& path) {
  const fs::path root(path);
  std::error_code ec;
  if (fs::is_regular_file(root, ec) && Lower(root.extension().string()) == ".txt") {
    RealDefectSet set = ReadList(root);
    std::sort(set.items.begin(), set.items.end(), [](const RealDefect& a, const RealDefect& b) {
      return std::tie(a.type, a.image_path) < std::tie(b.type, b.image_path);
    });
    for (const RealDefect& d : set.items) {
      if (set.types.empty() || set.types.back() != d.type) set.types.push_back(d.type);
    }
    return set;
  }
  if (!IsDir(root)) {
    throw Error("the folder of real defects does not exist", path,
                "give a folder of <type>/ folders with photos and masks, an MVTec AD category "
                "folder, or a .txt list of photos");
  }
  RealDefectSet set;
  set.root = path;
  if (IsDir(root / "test") && IsDir(root / "ground_truth")) {
    set.layout = "mvtec";
    for (const auto& e : fs::directory_iterator(root / "test", ec)) {
      const std::string type = e.path().filename().string();
      if (!IsDir(e.path()) || type == "good") continue;
      ReadTypeFolder(type, e.path(), root / "ground_truth" / type, &set);
    }
  } else {
    set.layout = "folders";
    for (const auto& e : fs::directory_iterator(root, ec)) {
      if (!IsDir(e.path())) continue;
      ReadTypeFolder(e.path().filename().string(), e.path(), e.path(), &set);
    }
  }
  if (set.items.empty()) {
    throw Error(set.empty_masks.empty() ? "the folder holds no type folders with defect photos"
                                        : "every mask in the folder is empty",
                path,
                "lay it out as <type>/NAME.jpg + <type>/NAME.png (mask, white = defect), or as "
                "an MVTec AD category (test/<type>/ + ground_truth/<type>/)");
  }
  std::sort(set.items.begin(), set.items.end(), [](const RealDefect& a, const RealDefect& b) {
    return std::tie(a.type, a.image_path) < std::tie(b.type, b.image_path);
  });
  for (const RealDefect& d : set.items) {
    if (set.types.empty() || set.types.back() != d.type) set.types.push_back(d.type);
  }
  return set;
}

RealDefectPixels LoadRealDefect(const RealDefect& defect) {
  RealDefectPixels p;
  p.linear = image::ReadLinear(defect.image_path, image::ColorSpace::kSrgb);
  p.mask = ReadBinaryMask(defect.mask_path);
  if (p.mask.size() != p.linear.size()) {
    throw Error("the mask is not the size of its photo", defect.mask_path,
                "give each photo a mask of the same size");
  }
  return p;
}

}  // namespace flawforge::dataset
