#include "flawforge/learn/data.h"

#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <map>
#include <mutex>
#include <nlohmann/json.hpp>
#include <opencv2/imgproc.hpp>

#include "flawforge/dataset/manifest.h"
#include "flawforge/dataset/patcher.h"
#include "flawforge/dataset/record.h"
#include "flawforge/dataset/writer.h"
#include "flawforge/image/io.h"
#include "flawforge/util/error.h"
#include "flawforge/util/file.h"
#include "flawforge/util/log.h"
#include "flawforge/util/rng.h"
#include "flawforge/util/thread_pool.h"

namespace flawforge::learn {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

bool IsImageFile(const fs::path& p) {
  std::string ext = p.extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(),
                 [](unsigned char c) { return std::tolower(c); });
  const std::string name = p.filename().string();
  if (name.empty() || name[0] == '.' || IsTempFileName(name)) return false;
  return ext == ".png" || ext == ".jpg" || ext == ".jpeg" || ext == ".bmp" || ext == ".tif" ||
         ext == ".tiff" || ext == ".exr";
}

// Image files directly in `dir`, sorted by name.
std::vector<fs::path> ImagesIn(const fs::path& dir) {
  std::vector<fs::path> out;
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(dir, ec)) {
    if (e.is_regular_file() && IsImageFile(e.path())) out.push_back(e.path());
  }
  if (ec) throw Error("could not list the folder: " + ec.message(), dir.string());
  std::sort(out.begin(), out.end());
  return out;
}

// The class folder of `dir` named `label` ("OK" / "NG", any case), or empty.
fs::path ClassDir(const fs::path& dir, const std::string& label) {
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(dir, ec)) {
    if (!e.is_directory()) continue;
    std::string n = e.path().filename().string();
    std::transform(n.begin(), n.end(), n.begin(), [](unsigned char c) { return std::toupper(c); });
    if (n == label) return e.path();
  }
  return {};
}

std::string Lower(std::string s) {
  std::transform(s.begin(), s.end(), s.begin(), [](unsigned char c) { return std::tolower(c); });
  return s;
}

bool EndsWith(const std::string& s, const std::string& suffix) {
  return s.size() >= suffix.size() &&
         s.compare(s.size() - suffix.size(), suffix.size(), suffix) == 0;
}

// The images of `dir` with the masks that sit beside them: NAME_mask.png is
// the mask of NAME.*, and NAME.png is the mask of NAME.jpg (or any other
// extension) when both exist. Masks are not images.
std::vector<std::pair<fs::path, fs::path>> ImagesWithMasks(const fs::path& dir) {
  const std::vector<fs::path> files = ImagesIn(dir);
  std::map<std::string, std::vector<fs::path>> by_stem;
  for (const auto& f : files) by_stem[f.stem().string()].push_back(f);
  std::vector<std::pair<fs::path, fs::path>> out;
  for (const auto& f : files) {
    const std::string stem = f.stem().string();
    const bool png = Lower(f.extension().string()) == ".png";
    if (png && EndsWith(stem, "_mask") && by_stem.count(stem.substr(0, stem.size() - 5))) {
      continue;  // the mask of another image
    }
    if (png && by_stem.at(stem).size() > 1) continue;  // NAME.png beside NAME.jpg: a mask
    fs::path mask;
    for (const auto& cand : by_stem[stem + "_mask"]) {
      if (Lower(cand.extension().string()) == ".png") mask = cand;
    }
    if (mask.empty() && !png) {
      for (const auto& cand : by_stem.at(stem)) {
        if (Lower(cand.extension().string()) == ".png") mask = cand;
      }
    }
    out.emplace_back(f, mask);
  }
  return out;
}

// Subfolders of `dir`, sorted by name.
std::vector<fs::path> SubdirsOf(const fs::path& dir) {
  std::vector<fs::path> dirs;
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(dir, ec)) {
    if (e.is_directory() && e.path().filename().string()[0] != '.') dirs.push_back(e.path());
  }
  std::sort(dirs.begin(), dirs.end());
  return dirs;
}

void AddFolder(const fs::path& root, const fs::path& dir, int label, const std::string& split,
               const std::string& type, std::vector<Item>* items) {
  for (const auto& [p, mask] : ImagesWithMasks(dir)) {
    Item it;
    it.path = p.string();
    it.label = label;
    it.split = split;
    // Lexically: fs::relative resolves symbolic links, and an image linked
    // from elsewhere would get a name (and so a validation split) that
    // depends on where its target lies.
    it.name = p.lexically_relative(root).generic_string();
    if (label == 1 && !type.empty()) it.types = {type};
    if (!mask.empty()) it.mask_paths = {mask.string()};
    items->push_back(std::move(it));
  }
}

// root/OK + root/NG; both folders must exist.
void AddImageFolder(const fs::path& root, const fs::path& dir, const std::string& split,
                    std::vector<Item>* items) {
  const fs::path ok = ClassDir(dir, "OK"), ng = ClassDir(dir, "NG");
  if (ok.empty() || ng.empty()) {
    throw Error(
        std::string("the ImageFolder lacks its ") + (ok.empty() ? "OK" : "NG") + " class folder",
        dir.string(), "put defect-free images in OK/ and defective ones in NG/");
  }
  AddFolder(root, ok, 0, split, "", items);
  // NG/<type>/: the defect type, for metrics per type.
  AddFolder(root, ng, 1, split, "", items);
  for (const auto& sub : SubdirsOf(ng)) {
    AddFolder(root, sub, 1, split, sub.filename().string(), items);
  }
}

bool IsDir(const fs::path& p) {
  std::error_code ec;
  return fs::is_directory(p, ec);
}

std::vector<double> DepthEdgesFromRecipe(const std::string& recipe_text) {
  std::vector<double> inner = {10, 25, 50, 75, 100};  // the patcher's default
  try {
    const YAML::Node root = YAML::Load(recipe_text);
    if (root["patches"] && root["patches"]["depth_bins_um"]) {
      inner = root["patches"]["depth_bins_um"].as<std::vector<double>>();
    }
  } catch (const YAML::Exception& e) {
    // The manifest's recipe was valid when generated: a recipe that does
    // not parse now is a damaged or hand-edited manifest.
    FF_LOG(Warning) << "the dataset's recipe (in its manifest) does not parse (" << e.what()
                    << "); depth bins are the patcher's defaults";
  }
  std::vector<double> edges = {0.0};
  for (const double e : inner) {
    if (e > edges.back()) edges.push_back(e);
  }
  edges.push_back(kInf);
  return edges;
}

// The sorted, distinct defect types of a sample.
std::vector<std::string> TypesOf(const std::vector<dataset::DefectRecord>& defects) {
  std::vector<std::string> types;
  types.reserve(defects.size());
  for (const auto& d : defects) types.push_back(d.type);
  std::sort(types.begin(), types.end());
  types.erase(std::unique(types.begin(), types.end()), types.end());
  return types;
}

Dataset OpenManifest(const fs::path& manifest, bool whole_images) {
  Dataset ds;
  const fs::path root = manifest.parent_path().empty() ? fs::path(".") : manifest.parent_path();
  ds.root = root.string();
  ds.layout = "manifest";
  std::vector<dataset::SampleRecord> records;
  std::string generator;
  if (manifest.extension() == ".jsonl") {
    std::ifstream in(manifest);
    if (!in) throw Error("could not read the manifest", manifest.string());
    std::string line;
    int line_no = 0;
    while (std::getline(in, line)) {
      ++line_no;
      if (line.empty()) continue;
      try {
        records.push_back(dataset::SampleRecordFromJson(nlohmann::json::parse(line)));
      } catch (const nlohmann::json::exception& e) {
        throw Error(std::string("bad manifest line: ") + e.what(),
                    manifest.string() + ":" + std::to_string(line_no),
                    "regenerate the dataset with flawforge generate");
      } catch (const Error& e) {
        throw Error("bad manifest line: " + e.what_text(),
                    manifest.string() + ":" + std::to_string(line_no),
                    "regenerate the dataset with flawforge generate");
      }
    }
    ds.depth_edges_um = DepthEdgesFromRecipe("");
  } else {
    const dataset::DatasetMeta meta = dataset::ReadManifestMeta(manifest);
    generator = meta.generator;
    records = dataset::ReadManifestRecords(manifest);
    ds.depth_edges_um = DepthEdgesFromRecipe(meta.recipe_text);
  }
  bool any_optical = generator == "optical";
  for (const auto& r : records) {
    if (r.params.is_object() && r.params.value("generator", std::string()) == "optical")
      any_optical = true;
    std::map<std::string, std::string> files;  // file name -> relative path
    for (const auto& f : r.files) files[fs::path(f.path).filename().string()] = f.path;
    auto file_for = [&](const std::string& stem) -> std::string {
      const auto it = files.find(stem + ".png");
      return it == files.end() ? std::string() : it->second;
    };
    if (r.patches.empty() || (whole_images && !r.image_path.empty())) {
      Item it;
      it.path = (root / r.image_path).string();
      it.label = r.defects.empty() ? 0 : 1;
      if (it.label == 1) {
        double d = -kInf;
        for (const auto& def : r.defects) d = std::max(d, def.max_depth_um);
        it.depth_um = std::isfinite(d) ? d : std::numeric_limits<double>::quiet_NaN();
        it.types = TypesOf(r.defects);
      }
      it.split = r.split;
      it.name = r.image_path;
      // The instance masks the generator wrote beside the image (stem_mask_KK.png).
      const std::string mask_prefix = dataset::SampleStem(r.index) + "_mask_";
      for (const auto& f : r.files) {
        if (fs::path(f.path).filename().string().rfind(mask_prefix, 0) == 0) {
          it.mask_paths.push_back((root / f.path).string());
        }
      }
      ds.items.push_back(std::move(it));
      continue;
    }
    for (const auto& p : r.patches) {
      Item it;
      const std::string stem = dataset::PatchStem(r.index, p.index);
      const std::string rel = file_for(stem);
      if (!rel.empty()) {
        it.path = (root / rel).string();
        it.name = rel;
      } else {
        // No writer saved the patch: crop it from the full image.
        it.path = (root / r.image_path).string();
        it.crop = p.rect;
        it.name = r.image_path + "#p" + std::to_string(p.index);
      }
      it.label = p.label == "NG" ? 1 : 0;
      if (it.label == 1 && std::isfinite(p.max_depth_um)) it.depth_um = p.max_depth_um;
      if (it.label == 1) it.types = p.types;
      it.split = r.split;
      ds.items.push_back(std::move(it));
    }
  }
  ds.normal_map = any_optical;
  return ds;
}

uint64_t Fnv1a(const std::string& s) {
  uint64_t h = 1469598103934665603ull;
  for (const unsigned char c : s) {
    h ^= c;
    h *= 1099511628211ull;
  }
  return h;
}

}  // namespace

Dataset OpenDataset(const std::string& path_text, bool whole_images) {
  const fs::path path(path_text);
  std::error_code ec;
  if (!fs::exists(path, ec)) {
    throw Error("the dataset does not exist", path_text,
                "give a folder with OK/ and NG/, an MVTec AD folder, or a flawforge dataset");
  }
  Dataset ds;
  if (fs::is_regular_file(path, ec)) {
    const std::string ext = path.extension().string();
    if (ext != ".sqlite" && ext != ".jsonl") {
      throw Error("a dataset file must be a flawforge manifest (.sqlite or .jsonl)", path_text,
                  "give the dataset folder, or its manifest.sqlite");
    }
    ds = OpenManifest(path, whole_images);
  } else if (fs::exists(dataset::ManifestPath(path), ec)) {
    ds = OpenManifest(dataset::ManifestPath(path), whole_images);
  } else if (fs::exists(path / "manifest.jsonl", ec)) {
    ds = OpenManifest(path / "manifest.jsonl", whole_images);
  } else if (IsDir(path / "imagefolder")) {
    return OpenDataset((path / "imagefolder").string(), whole_images);
  } else if (!ClassDir(path, "OK").empty() || !ClassDir(path, "NG").empty()) {
    ds.root = path.string();
    ds.layout = "imagefolder";
    AddImageFolder(path, path, "", &ds.items);
  } else if (IsDir(path / "train/good") || IsDir(path / "test/good")) {
    ds.root = path.string();
    ds.layout = "mvtec";
    if (IsDir(path / "train/good")) {
      AddFolder(path, path / "train/good", 0, "train", "", &ds.items);
    }
    if (IsDir(path / "test")) {
      for (const auto& d : SubdirsOf(path / "test")) {
        const std::string type = d.filename().string();
        const size_t first = ds.items.size();
        AddFolder(path, d, type == "good" ? 0 : 1, "test", type, &ds.items);
        // MVTec's masks: ground_truth/<type>/NAME_mask.png.
        for (size_t i = first; i < ds.items.size(); ++i) {
          Item& it = ds.items[i];
          const fs::path gt =
              path / "ground_truth" / type / (fs::path(it.path).stem().string() + "_mask.png");
          if (it.label == 1 && it.mask_paths.empty() && fs::exists(gt, ec)) {
            it.mask_paths = {gt.string()};
          }
        }
      }
    }
  } else if (IsDir(path / "mvtec")) {
    return OpenDataset((path / "mvtec").string(), whole_images);
  } else {
    bool any = false;
    ds.root = path.string();
    ds.layout = "imagefolder_splits";
    for (const char* split : {"train", "val", "test"}) {
      if (!IsDir(path / split)) continue;
      any = true;
      AddImageFolder(path, path / split, split, &ds.items);
    }
    if (!any) {
      throw Error("the folder is no dataset flawforge knows", path_text,
                  "give a folder with OK/ and NG/ (or train|val|test/OK|NG), an MVTec AD folder "
                  "(train/good, test/<defect>), or a flawforge dataset (manifest.sqlite)");
    }
  }
  if (ds.items.empty()) {
    throw Error("the dataset holds no images", path_text,
                "add .png/.jpg/.tif images to its class folders");
  }
  return ds;
}

std::array<int64_t, 2> ClassCounts(const std::vector<Item>& items) {
  std::array<int64_t, 2> n = {0, 0};
  for (const auto& it : items) ++n[it.label == 1 ? 1 : 0];
  return n;
}

TrainValSplit SplitTrainVal(const Dataset& ds, uint64_t seed, double val_fraction) {
  TrainValSplit s;
  std::vector<Item> train, val;
  for (const auto& it : ds.items) {
    if (it.split == "train") train.push_back(it);
    if (it.split == "val") val.push_back(it);
  }
  auto both = [](const std::vector<Item>& v) {
    const auto n = ClassCounts(v);
    return n[0] > 0 && n[1] > 0;
  };
  if (both(train) && both(val)) {
    s.train = std::move(train);
    s.val = std::move(val);
    s.how = "the dataset's train and val splits";
    return s;
  }
  std::vector<Item> pool;
  if (both(train)) {
    pool = std::move(train);
    s.how = "the train split, with a validation set held out from it";
  } else {
    pool = ds.items;
    s.how = ds.layout == "imagefolder" ? "every item, with a validation set held out"
                                       : "every item (the train split lacks a class), with a "
                                         "validation set held out";
  }
  if (!both(pool)) {
    const auto n = ClassCounts(pool);
    throw Error("training needs both OK and NG images; the dataset has " + std::to_string(n[0]) +
                    " OK and " + std::to_string(n[1]) + " NG",
                ds.root, "add images of the missing class");
  }
  // Stratified hold-out keyed by name and seed: independent of listing order.
  for (int label = 0; label < 2; ++label) {
    std::vector<std::pair<uint64_t, const Item*>> keyed;
    for (const auto& it : pool) {
      if (it.label != label) continue;
      Rng rng(seed, Fnv1a(it.name), Stream::kSplit);
      keyed.emplace_back(rng.NextU64(), &it);
    }
    std::sort(keyed.begin(), keyed.end(), [](const auto& a, const auto& b) {
      return a.first != b.first ? a.first < b.first : a.second->name < b.second->name;
    });
    const auto n = static_cast<int64_t>(keyed.size());
    int64_t n_val = n >= 2 ? std::max<int64_t>(1, std::llround(val_fraction * n)) : 0;
    n_val = std::min(n_val, n - 1);
    for (int64_t i = 0; i < n; ++i) (i < n_val ? s.val : s.train).push_back(*keyed[i].second);
    if (n_val == 0) {
      throw Error(std::string("too few ") + (label ? "NG" : "OK") +
                      " images to hold out a validation set (" + std::to_string(n) + ")",
                  ds.root, "give at least 2 images of each class, or a val split");
    }
  }
  auto by_name = [](const Item& a, const Item& b) { return a.name < b.name; };
  std::sort(s.train.begin(), s.train.end(), by_name);
  std::sort(s.val.begin(), s.val.end(), by_name);
  return s;
}

std::vector<Item> TestItems(const Dataset& ds) {
  std::vector<Item> test;
  for (const auto& it : ds.items) {
    if (it.split == "test") test.push_back(it);
  }
  return test.empty() ? ds.items : test;
}

void TileOptions::Check() const {
  FF_CHECK_OPTION(size == 0 || (size >= 8 && size <= 8192), "tiles",
                  "give a tile side of 8..8192 pixels (or none)");
  FF_CHECK_OPTION(stride >= 0 && stride <= size, "tiles",
                  "give a stride of 1..SIZE pixels (SIZE:STRIDE; tiles must not leave gaps)");
  FF_CHECK_OPTION(ng_min_pixels >= 1, "tiles.ng_min_pixels", "use at least one defect pixel");
}

TileOptions ParseTiles(const std::string& text) {
  TileOptions t;
  if (text == "none" || text == "0") return t;
  const auto colon = text.find(':');
  auto parse = [&](const std::string& v) {
    char* end = nullptr;
    const long n = std::strtol(v.c_str(), &end, 10);
    if (v.empty() || end == nullptr || *end != '\0' || n <= 0 || n > 8192) {
      throw Error("bad tile size '" + text + "'", "--tiles",
                  "give SIZE or SIZE:STRIDE in pixels, e.g. --tiles 128 or --tiles 128:64, or "
                  "none");
    }
    return static_cast<int>(n);
  };
  t.size = parse(text.substr(0, colon));
  if (colon != std::string::npos) t.stride = parse(text.substr(colon + 1));
  t.Check();
  return t;
}

std::string TilesText(const TileOptions& t) {
  if (!t.enabled()) return "none";
  return std::to_string(t.size) + ":" + std::to_string(t.step());
}

std::vector<cv::Rect> TileRects(int width, int height, const TileOptions& t) {
  FF_CHECK(t.enabled() && width > 0 && height > 0);
  auto origins = [&](int extent) {
    if (extent <= t.size) return std::vector<int>{0};
    return dataset::PatchOrigins(extent, t.size, t.step(), /*cover_edges=*/true);
  };
  std::vector<cv::Rect> rects;
  for (const int y : origins(height)) {
    for (const int x : origins(width)) rects.emplace_back(x, y, t.size, t.size);
  }
  return rects;
}

namespace {

// The region of `item` that is tiled: its crop, or the whole image.
cv::Rect TiledRegion(const Item& item, const cv::Mat& image) {
  if (item.crop.empty()) return {0, 0, image.cols, image.rows};
  return item.crop;
}

Item TileOf(const Item& image, const cv::Rect& region, const cv::Rect& tile, int index) {
  Item t = image;
  t.crop = tile + region.tl();
  t.pad = tile.x + tile.width > region.width || tile.y + tile.height > region.height;
  char suffix[16];
  std::snprintf(suffix, sizeof(suffix), "#t%03d", index);
  t.name = image.name + suffix;
  t.group = image.name;
  t.mask_paths.clear();
  return t;
}

}  // namespace

std::vector<Item> TileItems(const std::vector<Item>& images, const TileOptions& tiles) {
  std::vector<Item> out;
  for (const auto& image : images) {
    const cv::Mat raw = image::Read(image.path);
    const cv::Rect region = TiledRegion(image, raw);
    const auto rects = TileRects(region.width, region.height, tiles);
    for (size_t k = 0; k < rects.size(); ++k) {
      out.push_back(TileOf(image, region, rects[k], static_cast<int>(k)));
    }
  }
  return out;
}

std::vector<Item> LabelledTiles(const std::vector<Item>& images, const TileOptions& tiles,
                                int64_t* unlabelled_ng, int max_shift) {
  FF_CHECK(max_shift >= 0);
  std::vector<Item> out;
  for (const auto& image : images) {
    if (image.label == 1 && image.mask_paths.empty()) {
      if (unlabelled_ng != nullptr) ++*unlabelled_ng;
      continue;
    }
    const cv::Mat raw = image::Read(image.path);
    const cv::Rect region = TiledRegion(image, raw);
    cv::Mat mask = cv::Mat::zeros(raw.rows, raw.cols, CV_8U);
    for (const auto& mp : image.mask_paths) {
      cv::Mat m = image::Read(mp);
      if (m.rows != raw.rows || m.cols != raw.cols) {
        throw Error("the defect mask is " + std::to_string(m.cols) + "x" + std::to_string(m.rows) +
                        " but its image " + image.path + " is " + std::to_string(raw.cols) + "x" +
                        std::to_string(raw.rows),
                    mp, "give each image a mask of its own size");
      }
      if (m.channels() > 1) cv::extractChannel(m, m, 0);
      mask.setTo(255, m != 0);
    }
    mask = mask(region & cv::Rect(0, 0, raw.cols, raw.rows));
    const int64_t total = image.label == 1 ? cv::countNonZero(mask) : 0;
    const int64_t need = std::min<int64_t>(tiles.ng_min_pixels, std::max<int64_t>(total, 1));
    // Defect pixels in a tile by the summed-area table, for its shifts.
    cv::Mat sums;
    if (total > 0) cv::integral(mask != 0, sums, CV_32S);
    const cv::Rect inside(0, 0, mask.cols, mask.rows);
    auto defect_pixels = [&](const cv::Rect& r) -> int64_t {
      if (total == 0) return 0;
      const cv::Rect c = r & inside;
      if (c.empty()) return 0;
      return (sums.at<int>(c.y + c.height, c.x + c.width) - sums.at<int>(c.y, c.x + c.width) -
              sums.at<int>(c.y + c.height, c.x) + sums.at<int>(c.y, c.x)) /
             255;
    };
    // 0 OK, 1 NG, -1 neither (a sliver of a defect: neither clearly OK nor NG).
    auto label_of = [&](const cv::Rect& r) {
      const int64_t defect = defect_pixels(r);
      return defect == 0 ? 0 : defect >= need ? 1 : -1;
    };
    const int step = std::max(1, max_shift / 4);
    const auto rects = TileRects(region.width, region.height, tiles);
    for (size_t k = 0; k < rects.size(); ++k) {
      Item t = TileOf(image, region, rects[k], static_cast<int>(k));
      const int label = label_of(rects[k]);
      if (label < 0) continue;
      t.label = label;
      if (label == 0) {
        t.depth_um = std::numeric_limits<double>::quiet_NaN();
        t.types.clear();
      }
      if (max_shift > 0 && !t.pad) {
        for (int dy = -max_shift; dy <= max_shift; dy += step) {
          for (int dx = -max_shift; dx <= max_shift; dx += step) {
            const cv::Rect moved = rects[k] + cv::Point(dx, dy);
            if ((moved & inside) != moved || label_of(moved) != label) continue;
            t.shifts.emplace_back(dx, dy);
          }
        }
      }
      out.push_back(std::move(t));
    }
  }
  return out;
}

std::vector<double> MaxOverTiles(const std::vector<Item>& images, const std::vector<Item>& tiles,
                                 const std::vector<double>& tile_scores) {
  FF_CHECK(tiles.size() == tile_scores.size());
  std::map<std::string, size_t> index;
  for (size_t k = 0; k < images.size(); ++k) index[images[k].name] = k;
  std::vector<double> out(images.size(), -kInf);
  for (size_t i = 0; i < tiles.size(); ++i) {
    const auto it = index.find(tiles[i].group);
    FF_CHECK_MSG(it != index.end(), "a tile of an image not in the set");
    out[it->second] = std::max(out[it->second], tile_scores[i]);
  }
  for (const double v : out) FF_CHECK_MSG(std::isfinite(v), "an image without tiles");
  return out;
}

InputSpec MakeInputSpec(int size, int channels, bool normal_map, bool per_image) {
  InputSpec s;
  s.size = size;
  s.channels = channels;
  s.normal_map = normal_map;
  s.per_image = per_image && !normal_map;
  if (s.per_image) {
    s.mean = {0.5f, 0.5f, 0.5f};
    s.std = {kImageNormScale, kImageNormScale, kImageNormScale};
  } else if (normal_map) {
    s.mean = {0.5f, 0.5f, 0.5f};
    s.std = {0.5f, 0.5f, 0.5f};
  } else if (channels == 1) {
    s.mean = {0.449f, 0.449f, 0.449f};
    s.std = {0.226f, 0.226f, 0.226f};
  }
  return s;
}

cv::Mat NormalisePerImage(const cv::Mat& image, const cv::Scalar& mean, const cv::Scalar& sd) {
  FF_CHECK(image.depth() == CV_32F && image.channels() <= 4);
  std::vector<cv::Mat> planes;
  cv::split(image, planes);
  for (size_t k = 0; k < planes.size(); ++k) {
    const auto c = static_cast<int>(k);
    const double a = kImageNormScale / (sd[c] + kImageStdFloor);
    planes[k].convertTo(planes[k], CV_32F, a, 0.5 - a * mean[c]);
  }
  cv::Mat out;
  cv::merge(planes, out);
  return out;
}

cv::Mat LoadInput(const Item& item, const InputSpec& spec) {
  cv::Mat raw = image::Read(item.path);
  // Per-image statistics, of the whole image in its own units (before the crop).
  cv::Scalar image_mean, image_std;
  if (spec.per_image) cv::meanStdDev(raw, image_mean, image_std);
  if (!item.crop.empty()) {
    const cv::Rect inside = item.crop & cv::Rect(0, 0, raw.cols, raw.rows);
    if (inside == item.crop) {
      raw = raw(item.crop);
    } else if (item.pad && !inside.empty()) {
      // A tile of an image smaller than the tile: mirrored, so that the
      // network sees no artificial edge, at the image's own scale.
      const bool thin = inside.width < 2 || inside.height < 2;
      cv::Mat padded;
      cv::copyMakeBorder(raw(inside), padded, inside.y - item.crop.y,
                         item.crop.br().y - inside.br().y, inside.x - item.crop.x,
                         item.crop.br().x - inside.br().x,
                         thin ? cv::BORDER_REPLICATE : cv::BORDER_REFLECT_101);
      raw = padded;
    } else {
      throw Error("the patch lies outside its image", item.path,
                  "the manifest does not match the images; regenerate the dataset");
    }
  }
  const int depth = raw.depth();
  double scale = 1.0;
  if (depth == CV_8U) {
    scale = 1.0 / 255.0;
  } else if (depth == CV_16U) {
    scale = 1.0 / 65535.0;
  } else if (depth != CV_32F && depth != CV_64F) {
    throw Error("unsupported pixel type (use 8/16-bit or float images)", item.path);
  }
  cv::Mat f;
  raw.convertTo(f, CV_32F, scale);
  if (spec.per_image) f = NormalisePerImage(f, image_mean * scale, image_std * scale);
  const int c = f.channels();
  cv::Mat rgb;
  if (c == 1) {
    rgb = f;
  } else if (c == 3) {
    cv::cvtColor(f, rgb, cv::COLOR_BGR2RGB);
  } else if (c == 4) {
    cv::cvtColor(f, rgb, cv::COLOR_BGRA2RGB);
  } else {
    throw Error("unsupported number of channels: " + std::to_string(c), item.path);
  }
  if (spec.channels == 1 && rgb.channels() == 3) {
    throw Error("a colour image given to a 1-channel model", item.path,
                "train the model with --channels 3, or convert the images to grey");
  }
  if (spec.channels == 3 && rgb.channels() == 1) cv::cvtColor(rgb, rgb, cv::COLOR_GRAY2RGB);
  if (rgb.cols != spec.size || rgb.rows != spec.size) {
    const bool shrink = rgb.cols > spec.size && rgb.rows > spec.size;
    cv::Mat resized;
    cv::resize(rgb, resized, cv::Size(spec.size, spec.size), 0, 0,
               shrink ? cv::INTER_AREA : cv::INTER_LINEAR);
    rgb = resized;
  }
  return rgb;
}

Augment DrawAugment(Rng& rng, const std::string& mode, bool shift, double jitter) {
  Augment a;
  if (mode != "none") {
    const uint32_t bits = rng.NextU32();
    a.hflip = (bits & 1u) != 0;
    a.vflip = (bits & 2u) != 0;
    if (mode == "flip_rot") a.rot90 = static_cast<int>((bits >> 2) & 3u);
  }
  if (shift) a.shift = rng.Uniform();
  if (jitter > 0.0) {
    a.gain = std::exp((2.0 * rng.Uniform() - 1.0) * std::log1p(jitter));
    a.offset = (rng.Uniform() - 0.5) * jitter;
  }
  return a;
}

cv::Mat ApplyAugment(const cv::Mat& image, const Augment& aug, bool normal_map) {
  cv::Mat out = image.clone();
  if (aug.hflip) cv::flip(out, out, 1);
  if (aug.vflip) cv::flip(out, out, 0);
  for (int k = 0; k < aug.rot90; ++k) cv::rotate(out, out, cv::ROTATE_90_COUNTERCLOCKWISE);
  if (!normal_map || out.channels() != 3) return out;
  // Turn the vectors with the image. Encoded e = (n + 1) / 2, so -n is 1 - e.
  const int turns = aug.rot90 & 3;
  for (int y = 0; y < out.rows; ++y) {
    auto* p = out.ptr<cv::Vec3f>(y);
    for (int x = 0; x < out.cols; ++x) {
      float nx = 2.0f * p[x][0] - 1.0f, ny = 2.0f * p[x][1] - 1.0f;
      if (aug.hflip) nx = -nx;
      if (aug.vflip) ny = -ny;
      for (int k = 0; k < turns; ++k) {
        const float t = nx;
        nx = -ny;
        ny = t;
      }
      p[x][0] = (nx + 1.0f) * 0.5f;
      p[x][1] = (ny + 1.0f) * 0.5f;
    }
  }
  return out;
}

void ToChw(const cv::Mat& image, const InputSpec& spec, float* dst) {
  FF_CHECK(image.type() == CV_32FC(spec.channels) && image.rows == spec.size &&
           image.cols == spec.size);
  const int64_t plane = static_cast<int64_t>(spec.size) * spec.size;
  const int c = spec.channels;
  for (int y = 0; y < image.rows; ++y) {
    const float* row = image.ptr<float>(y);
    for (int x = 0; x < image.cols; ++x) {
      for (int k = 0; k < c; ++k) {
        dst[k * plane + static_cast<int64_t>(y) * spec.size + x] =
            (row[x * c + k] - spec.mean[k]) / spec.std[k];
      }
    }
  }
}

struct BatchLoader::State {
  std::unique_ptr<ThreadPool> pool;
  std::mutex mu;
  std::vector<cv::Mat> cache;
  int64_t cache_left = 0;
};

BatchLoader::BatchLoader(std::vector<Item> items, InputSpec spec, int threads, int64_t cache_bytes)
    : items_(std::move(items)), spec_(spec), state_(std::make_unique<State>()) {
  state_->pool = std::make_unique<ThreadPool>(threads);
  state_->cache.resize(items_.size());
  state_->cache_left = cache_bytes;
}

BatchLoader::~BatchLoader() = default;

int64_t BatchLoader::item_floats() const {
  return static_cast<int64_t>(spec_.channels) * spec_.size * spec_.size;
}

void BatchLoader::Fill(const std::vector<int64_t>& indices, const std::vector<Augment>& augments,
                       float* dst) {
  FF_CHECK(augments.empty() || augments.size() == indices.size());
  const int64_t stride = item_floats();
  ParallelFor(*state_->pool, 0, static_cast<int64_t>(indices.size()), [&](int64_t i) {
    const int64_t idx = indices[static_cast<size_t>(i)];
    FF_CHECK(idx >= 0 && idx < static_cast<int64_t>(items_.size()));
    const Item& item = items_[static_cast<size_t>(idx)];
    const Augment* aug = augments.empty() ? nullptr : &augments[static_cast<size_t>(i)];
    cv::Mat input;
    if (aug != nullptr && aug->shift >= 0.0 && !item.shifts.empty()) {
      // A moved tile: decoded afresh (its crop differs from the cached one).
      const auto n = static_cast<double>(item.shifts.size());
      const auto pick = std::min(item.shifts.size() - 1, static_cast<size_t>(aug->shift * n));
      Item moved = item;
      moved.crop += item.shifts[pick];
      input = LoadInput(moved, spec_);
    }
    if (input.empty()) {
      std::lock_guard<std::mutex> lock(state_->mu);
      input = state_->cache[static_cast<size_t>(idx)];
    }
    if (input.empty()) {
      std::lock_guard<std::mutex> lock(state_->mu);
      input = state_->cache[static_cast<size_t>(idx)];
    }
    if (input.empty()) {
      input = LoadInput(item, spec_);
      const int64_t bytes = static_cast<int64_t>(input.total() * input.elemSize());
      std::lock_guard<std::mutex> lock(state_->mu);
      if (state_->cache[static_cast<size_t>(idx)].empty() && state_->cache_left >= bytes) {
        state_->cache[static_cast<size_t>(idx)] = input;
        state_->cache_left -= bytes;
      }
    }
    if (aug != nullptr) {
      if (aug->hflip || aug->vflip || aug->rot90 != 0) {
        input = ApplyAugment(input, *aug, spec_.normal_map);
      }
      if (aug->photometric() && !spec_.normal_map) {
        cv::Mat changed;
        input.convertTo(changed, CV_32F, aug->gain, 0.5 - 0.5 * aug->gain + aug->offset);
        input = cv::min(cv::max(changed, 0.0), 1.0);
      }
    }
    ToChw(input, spec_, dst + i * stride);
  });
}

cv::Mat GalleryImage(const Item& item, int max_side) {
  cv::Mat raw = image::Read(item.path);
  if (!item.crop.empty()) raw = raw(item.crop).clone();
  cv::Mat out;
  if (raw.depth() == CV_16U) {
    raw.convertTo(out, CV_8U, 1.0 / 257.0);
  } else if (raw.depth() == CV_32F || raw.depth() == CV_64F) {
    raw.convertTo(out, CV_8U, 255.0);
  } else {
    out = raw;
  }
  if (out.channels() == 4) cv::cvtColor(out, out, cv::COLOR_BGRA2BGR);
  const int side = std::max(out.cols, out.rows);
  if (side > max_side) {
    const double s = static_cast<double>(max_side) / side;
    cv::resize(out, out, cv::Size(), s, s, cv::INTER_AREA);
  }
  return out;
}

}  // namespace flawforge::learn
