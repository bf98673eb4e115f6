#include "flawforge/pipeline/info_html.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <map>
#include <opencv2/imgproc.hpp>
#include <set>
#include <sstream>

#include "flawforge/dataset/real_defects.h"
#include "flawforge/image/io.h"
#include "flawforge/metrics/defect_stats.h"
#include "flawforge/pipeline/info.h"
#include "flawforge/recipe/recipe.h"
#include "flawforge/report/defect_crops.h"
#include "flawforge/report/histogram.h"
#include "flawforge/report/report.h"
#include "flawforge/util/error.h"
#include "flawforge/util/file.h"
#include "flawforge/util/strings.h"
#include "flawforge/version.h"

namespace flawforge::pipeline {
namespace {

namespace fs = std::filesystem;
using dataset::SampleRecord;
using report::HtmlEscape;

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

std::string Lower(std::string s) {
  std::transform(s.begin(), s.end(), s.begin(), [](unsigned char c) { return std::tolower(c); });
  return s;
}

// `k` indices spread evenly over [0, n): all of them when k >= n (k = 0: all).
std::vector<size_t> Spread(size_t n, size_t k) {
  std::vector<size_t> out;
  if (k == 0 || k >= n) {
    for (size_t i = 0; i < n; ++i) out.push_back(i);
    return out;
  }
  for (size_t i = 0; i < k; ++i) out.push_back((2 * i + 1) * n / (2 * k));
  return out;
}

// Outline colours per defect type (BGR), and the same as CSS.
const cv::Scalar kTypeColours[] = {{0, 200, 255}, {255, 140, 30}, {60, 220, 60},   {220, 80, 255},
                                   {40, 70, 255}, {255, 230, 40}, {160, 160, 255}, {255, 255, 255}};
constexpr size_t kNumColours = sizeof(kTypeColours) / sizeof(kTypeColours[0]);

std::string Css(const cv::Scalar& bgr) {
  return Fmt("rgb(%d,%d,%d)", static_cast<int>(bgr[2]), static_cast<int>(bgr[1]),
             static_cast<int>(bgr[0]));
}

// How a defect looks against its surroundings and its shape, by the same
// function fit-defects compares real and synthetic defects with
// (fit/defect_stats.h). Measured on a window around the defect that holds its
// widest ring, so that a large image costs what a crop does.
struct Look {
  double contrast = kNaN, elongation = kNaN;
};

Look MeasureDefect(const cv::Mat& linear, const cv::Mat& region, const cv::Mat& exclude) {
  const metrics::DefectStatsOptions options;
  const cv::Rect box = cv::boundingRect(region);
  if (box.area() == 0) return {};
  const int pad = options.max_ring_px + options.ring_gap_px + 2;
  const cv::Rect roi =
      cv::Rect(box.x - pad, box.y - pad, box.width + 2 * pad, box.height + 2 * pad) &
      cv::Rect(0, 0, region.cols, region.rows);
  const metrics::DefectStats st =
      metrics::ComputeDefectStats(linear(roi), region(roi), options, exclude(roi));
  Look look;
  look.elongation = st.elongation;
  if (st.has_ring) look.contrast = st.contrast;
  return look;
}

// A sample's pixels as written.
struct SamplePixels {
  // The image file as decoded (8/16-bit), for display.
  cv::Mat raw;
  // One mask per defect record (0/255).
  std::vector<cv::Mat> masks;
};

SamplePixels LoadSample(const fs::path& root, const SampleRecord& r) {
  if (dataset::SampleMaskPath(r, 0).empty()) {
    throw Error("sample " + std::to_string(r.index) + " has no image file in the manifest",
                root.string(), "give a dataset written by flawforge generate");
  }
  SamplePixels p;
  const fs::path image = root / r.image_path;
  std::error_code ec;
  if (!fs::is_regular_file(image, ec)) {
    throw Error("a sample image of the dataset is missing", image.string(),
                "finish the run with flawforge generate --resume, or regenerate the dataset");
  }
  p.raw = image::Read(image.string());
  for (size_t k = 0; k < r.defects.size(); ++k) {
    const fs::path mask = root / dataset::SampleMaskPath(r, k);
    if (!fs::is_regular_file(mask, ec)) {
      throw Error("a defect mask of the dataset is missing", mask.string(),
                  "finish the run with flawforge generate --resume, or regenerate the dataset");
    }
    cv::Mat m = dataset::ReadBinaryMask(mask.string());
    if (m.size() != p.raw.size()) {
      throw Error("a defect mask is not the size of its sample image", mask.string(),
                  "regenerate the dataset");
    }
    p.masks.push_back(std::move(m));
  }
  return p;
}

// One defect measured for the histograms.
struct Measured {
  double area_px = kNaN;
  Look look;
};

// One crop shown on the page.
struct Crop {
  std::string uri, caption, title;
};

// Real defects: crops per type and measurements per connected component.
struct RealSide {
  std::string root;
  std::map<std::string, std::vector<Crop>> crops;  // type -> crops
  std::map<std::string, int64_t> photos;           // type -> photos
  std::vector<Measured> measured;
  std::vector<std::string> types, empty_masks;
};

RealSide ReadReal(const std::string& path, const InfoHtmlOptions& o,
                  const report::CropOptions& crop) {
  const dataset::RealDefectSet set = dataset::ReadRealDefects(path);
  RealSide side;
  side.root = set.root;
  side.types = set.types;
  side.empty_masks = set.empty_masks;
  for (const std::string& type : set.types) {
    const auto items = set.OfType(type);
    side.photos[type] = static_cast<int64_t>(items.size());
    std::set<size_t> shown;
    for (size_t i : Spread(items.size(), static_cast<size_t>(o.crops_per_type))) shown.insert(i);
    for (size_t i = 0; i < items.size(); ++i) {
      const dataset::RealDefect& d = *items[i];
      const dataset::RealDefectPixels px = dataset::LoadRealDefect(d);
      // A photo's mask may hold several defects: each region is one (as fit-defects splits it).
      const std::vector<cv::Mat> regions = metrics::SplitDefectRegions(px.mask, {});
      for (const cv::Mat& region : regions) {
        Measured m;
        m.area_px = cv::countNonZero(region);
        m.look = MeasureDefect(px.linear, region, px.mask);
        side.measured.push_back(m);
      }
      const size_t parts = regions.size();
      const double first_contrast = parts == 1 ? side.measured.back().look.contrast : kNaN;
      if (shown.count(i) == 0) continue;
      Crop cr;
      cr.uri = report::ImageDataUri(report::DefectCrop(px.linear, px.mask, crop), ".jpg",
                                    o.jpeg_quality);
      const std::string name = fs::path(d.image_path).filename().string();
      cr.caption = "<span class=\"path\">" + HtmlEscape(name) + "</span><br/>" +
                   std::to_string(d.defect_px) + " px · ";
      if (parts == 1) {
        cr.caption += std::isfinite(first_contrast) ? Fmt("c %+.2f", first_contrast) : "c —";
      } else {
        cr.caption += std::to_string(parts) + " parts";
      }
      cr.title = d.image_path;
      side.crops[type].push_back(std::move(cr));
    }
  }
  return side;
}

std::string Figure(const char* cls, const Crop& c) {
  return std::string("<figure class=\"") + cls + "\" title=\"" + HtmlEscape(c.title) +
         "\"><img alt=\"" + HtmlEscape(c.title) + "\" src=\"" + c.uri + "\"/><figcaption>" +
         c.caption + "</figcaption></figure>";
}

std::string Percent(int64_t n, int64_t total) {
  return total > 0 ? Fmt("%.0f %%", 100.0 * static_cast<double>(n) / static_cast<double>(total))
                   : "—";
}

// A horizontal OK / NG bar with counts.
std::string BalanceBar(int64_t ok, int64_t ng) {
  const int64_t total = ok + ng;
  if (total == 0) return "<div class=\"balance empty\">none</div>";
  const double ok_share = 100.0 * static_cast<double>(ok) / static_cast<double>(total);
  return Fmt(
      "<div class=\"balance\"><span class=\"ok\" style=\"width:%.2f%%\">%s</span>"
      "<span class=\"ng\" style=\"width:%.2f%%\">%s</span></div>",
      ok_share, ok_share >= 12 ? ("OK " + std::to_string(ok)).c_str() : "", 100.0 - ok_share,
      100.0 - ok_share >= 12 ? ("NG " + std::to_string(ng)).c_str() : "");
}

const char kInfoStyle[] = R"css(
.sheet{display:flex;flex-wrap:wrap;gap:10px}
.thumb{margin:0;font-size:11px;color:#444;max-width:230px}
.thumb img{display:block;max-width:220px;max-height:220px;background:#222;border-radius:3px}
.strip{display:flex;flex-wrap:wrap;gap:8px}
.crop{margin:0;width:128px;font-size:10.5px;color:#444;line-height:1.3}
.crop img{display:block;width:128px;height:128px;border-radius:3px;border:3px solid #1f6fb2;image-rendering:pixelated}
.crop.real img{border-color:#e8590c}
main{max-width:1240px}
.pair{display:grid;grid-template-columns:1fr;gap:4px}
.side h4{margin:4px 0 6px;font-size:13px}
.side.synthetic h4{color:#1f6fb2}.side.real h4{color:#c2410c}
.type{border-top:1px solid #e4e8ed;padding-top:8px;margin-top:10px}
.swatch{display:inline-block;width:12px;height:12px;border-radius:2px;margin:0 4px -1px 10px}
.balance{display:flex;width:260px;height:18px;border-radius:3px;overflow:hidden;font-size:11px;color:#fff;background:#eee}
.balance span{display:block;white-space:nowrap;overflow:hidden;padding-left:4px;line-height:18px}
.balance .ok{background:#1f6fb2}.balance .ng{background:#d9480f}
.balance.empty{color:#999;background:none}
.chart .bar-real{fill:#e8590c}
.chart .legend{fill:#333;font-size:12px}
.warn{color:#b45309;font-size:13px}
)css";

}  // namespace

void InfoHtmlOptions::Check() const {
  FF_CHECK_OPTION(contact_samples >= 0 && contact_samples <= 10000, "contact_samples",
                  "use 0..10000 samples on the contact sheet");
  FF_CHECK_OPTION(thumbnail_px >= 32 && thumbnail_px <= 2048, "thumbnail_px",
                  "use thumbnails of 32..2048 px");
  FF_CHECK_OPTION(crops_per_type >= 0 && crops_per_type <= 1000, "crops_per_type",
                  "use 0..1000 crops per type");
  FF_CHECK_OPTION(crop_px >= 16 && crop_px <= 1024, "crop_px", "use crops of 16..1024 px");
  FF_CHECK_OPTION(contrast_samples >= 0, "contrast_samples", "use 0 (all) or more samples");
  FF_CHECK_OPTION(histogram_bins >= 1 && histogram_bins <= 200, "histogram_bins",
                  "use 1..200 bins");
  FF_CHECK_OPTION(jpeg_quality >= 1 && jpeg_quality <= 100, "jpeg_quality", "use 1..100");
}

InfoHtmlResult WriteInfoHtml(const fs::path& root, const std::string& html_path,
                             const InfoHtmlOptions& o) {
  o.Check();
  const DatasetContents contents = ReadDatasetContents(root);
  const DatasetInfo info = SummarizeDataset(contents, root);
  const std::vector<SampleRecord>& records = contents.records;
  InfoHtmlResult result;
  result.path = html_path;

  report::CropOptions crop;
  crop.side_px = o.crop_px;

  // Read the real side first: a bad --real folder fails before any other work.
  RealSide real;
  const bool with_real = !o.real.empty();
  if (with_real) real = ReadReal(o.real, o, crop);

  std::vector<std::string> types;
  for (const auto& [type, n] : info.defects_by_type) types.push_back(type);
  std::map<std::string, cv::Scalar> colour_of;
  for (size_t i = 0; i < types.size(); ++i) colour_of[types[i]] = kTypeColours[i % kNumColours];

  // Contact sheet.
  std::ostringstream sheet;
  const std::vector<size_t> on_sheet =
      o.contact_samples == 0 ? std::vector<size_t>{}
                             : Spread(records.size(), static_cast<size_t>(o.contact_samples));
  for (size_t i : on_sheet) {
    const SampleRecord& r = records[i];
    const SamplePixels px = LoadSample(root, r);
    std::vector<cv::Scalar> colours;
    std::set<std::string> kinds;
    for (const auto& d : r.defects) {
      colours.push_back(colour_of[d.type]);
      kinds.insert(d.type);
    }
    const cv::Mat thumb = report::OutlinedThumbnail(px.raw, px.masks, colours, o.thumbnail_px);
    std::string what = r.defects.empty() ? "no defect (OK)"
                                         : std::to_string(r.defects.size()) + " defect" +
                                               (r.defects.size() > 1 ? "s" : "") + ":";
    for (const auto& k : kinds) what += " " + k;
    sheet << "<figure class=\"thumb\" title=\"" << HtmlEscape(r.image_path)
          << "\"><img alt=\"sample " << r.index << "\" src=\""
          << report::ImageDataUri(thumb, ".jpg", o.jpeg_quality) << "\"/><figcaption><b>#"
          << r.index << "</b> · " << HtmlEscape(r.split) << " · " << HtmlEscape(what)
          << "</figcaption></figure>";
    ++result.thumbnails;
  }

  // Measurements: area and depth of every defect from the records; contrast
  // from the pixels of the samples read.
  std::map<std::pair<int64_t, int>, Look> look_of;  // (sample, instance)
  std::vector<size_t> contrast_rows;
  for (size_t i : Spread(records.size(), static_cast<size_t>(o.contrast_samples))) {
    if (!records[i].defects.empty()) contrast_rows.push_back(i);
  }
  const std::string encoding_name = [&] {
    try {
      const auto recipe =
          recipe::ParseRecipe(contents.meta.recipe_text, contents.meta.recipe_name, "");
      if (recipe.root.Contains("input")) {
        return recipe.root.Child("input").GetString("color_space", "srgb");
      }
    } catch (const Error&) {
      // A recipe this build cannot read: take the common encoding.
    }
    return std::string("srgb");
  }();
  const image::ColorSpace encoding =
      encoding_name == "linear" ? image::ColorSpace::kLinear : image::ColorSpace::kSrgb;
  for (size_t i : contrast_rows) {
    const SampleRecord& r = records[i];
    const SamplePixels px = LoadSample(root, r);
    const cv::Mat linear = image::RawToLinear(px.raw, encoding, r.image_path);
    cv::Mat all = cv::Mat::zeros(px.raw.size(), CV_8UC1);
    for (const cv::Mat& m : px.masks) all |= m;
    for (size_t k = 0; k < px.masks.size(); ++k) {
      look_of[{r.index, static_cast<int>(k)}] = MeasureDefect(linear, px.masks[k], all);
    }
    ++result.contrast_samples;
  }
  std::vector<double> areas, depths, contrasts, elongations;
  for (const auto& r : records) {
    for (size_t k = 0; k < r.defects.size(); ++k) {
      areas.push_back(static_cast<double>(r.defects[k].area_px));
      depths.push_back(r.defects[k].max_depth_um);
      const auto it = look_of.find({r.index, static_cast<int>(k)});
      if (it == look_of.end()) continue;
      elongations.push_back(it->second.elongation);
      if (std::isfinite(it->second.contrast)) {
        contrasts.push_back(it->second.contrast);
        ++result.contrast_defects;
      }
    }
  }

  // Synthetic crops per type.
  std::map<std::string, std::vector<Crop>> synthetic_crops;
  for (const std::string& type : types) {
    std::vector<std::pair<size_t, size_t>> all;  // (record row, defect)
    for (size_t i = 0; i < records.size(); ++i) {
      for (size_t k = 0; k < records[i].defects.size(); ++k) {
        if (records[i].defects[k].type == type) all.emplace_back(i, k);
      }
    }
    if (o.crops_per_type == 0) continue;
    for (size_t j : Spread(all.size(), static_cast<size_t>(o.crops_per_type))) {
      const auto [row, k] = all[j];
      const SampleRecord& r = records[row];
      const dataset::DefectRecord& d = r.defects[k];
      const SamplePixels px = LoadSample(root, r);
      Crop c;
      c.uri = report::ImageDataUri(report::DefectCrop(px.raw, px.masks[k], crop), ".jpg",
                                   o.jpeg_quality);
      c.caption = Fmt("#%lld · %lld px<br/>", static_cast<long long>(r.index),
                      static_cast<long long>(d.area_px));
      if (std::isfinite(d.max_depth_um)) c.caption += Fmt("%.3g µm · ", d.max_depth_um);
      const auto it = look_of.find({r.index, static_cast<int>(k)});
      c.caption += it != look_of.end() && std::isfinite(it->second.contrast)
                       ? Fmt("c %+.2f", it->second.contrast)
                       : std::string("c —");
      c.title = r.image_path + " defect " + std::to_string(k);
      synthetic_crops[type].push_back(std::move(c));
      ++result.synthetic_crops;
    }
  }

  // Real types matched to the dataset's by name, case aside.
  std::map<std::string, std::string> real_of;  // dataset type -> real type
  if (with_real) {
    std::map<std::string, std::string> by_lower;
    for (const auto& t : types) by_lower[Lower(t)] = t;
    for (const auto& rt : real.types) {
      const auto it = by_lower.find(Lower(rt));
      if (it != by_lower.end()) {
        real_of[it->second] = rt;
      } else {
        result.real_only_types.push_back(rt);
      }
    }
    for (const auto& [type, crops] : real.crops) {
      result.real_crops += static_cast<int>(crops.size());
    }
  }

  // The page.
  std::ostringstream s;
  const std::string title = "Dataset " + fs::path(root).lexically_normal().filename().string();
  s << "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"/>"
    << "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\"/><title>"
    << HtmlEscape(title) << "</title><style>" << report::ReportStyle() << kInfoStyle
    << "</style></head><body><header><h1 id=\"title\">" << HtmlEscape(title) << "</h1><p>recipe "
    << HtmlEscape(info.recipe_name) << " · generator " << HtmlEscape(info.generator) << " · seed "
    << info.seed << " · shard " << info.shard << " · flawforge "
    << HtmlEscape(info.flawforge_version)
    << (info.complete ? "" : " · UNFINISHED run (resume it with generate --resume)")
    << "</p></header><main>";

  int64_t ok_patches = 0, ng_patches = 0, defects = 0;
  for (const auto& [label, n] : info.patches_by_label)
    (label == "NG" ? ng_patches : ok_patches) += n;
  for (const auto& [type, n] : info.defects_by_type) defects += n;
  s << "<section id=\"summary\"><h2>Summary</h2><div class=\"cards\">";
  const std::pair<std::string, std::string> cards[] = {
      {"samples (of " + std::to_string(info.count) + ")", std::to_string(info.samples)},
      {"defects", std::to_string(defects)},
      {"defect types", std::to_string(types.size())},
      {"OK patches", std::to_string(ok_patches)},
      {"NG patches", std::to_string(ng_patches)},
      {"files",
       std::to_string(info.files) + " · " + std::to_string(info.bytes / (1024 * 1024)) + " MiB"}};
  for (const auto& [k, v] : cards) {
    s << "<div class=\"card\"><div class=\"v\">" << HtmlEscape(v) << "</div><div class=\"k\">"
      << HtmlEscape(k) << "</div></div>";
  }
  s << "</div></section>";

  // Class balance.
  std::map<std::string, std::pair<int64_t, int64_t>> samples_ok_ng;  // split -> (OK, NG)
  std::map<std::string, int64_t> samples_with_type;
  for (const auto& r : records) {
    auto& c = samples_ok_ng[r.split];
    (r.defects.empty() ? c.first : c.second) += 1;
    std::set<std::string> kinds;
    for (const auto& d : r.defects) kinds.insert(d.type);
    for (const auto& k : kinds) ++samples_with_type[k];
  }
  s << "<section id=\"balance\"><h2>Class balance</h2><p class=\"note\">A sample is NG when it "
       "holds a defect. A patch is NG by the recipe's rule (<code>patches.ng_min_pixels</code> "
       "defect pixels deeper than <code>ng_min_depth_um</code>), OK when it holds no defect "
       "pixel; patches in between are skipped. A classifier trained on a lopsided split learns "
       "the majority class.</p><table id=\"balance-table\"><tr><th>split</th><th>samples</th>"
       "<th>OK / NG samples</th><th></th><th>patches</th><th>OK / NG patches</th><th></th></tr>";
  for (const auto& [split, c] : samples_ok_ng) {
    int64_t pok = 0, png = 0;
    const auto it = info.patches_by_split.find(split);
    if (it != info.patches_by_split.end()) {
      for (const auto& [label, n] : it->second) (label == "NG" ? png : pok) += n;
    }
    s << "<tr data-split=\"" << HtmlEscape(split) << "\"><td>" << HtmlEscape(split)
      << "</td><td class=\"num\">" << c.first + c.second << "</td><td class=\"num\">" << c.first
      << " / " << c.second << "</td><td>" << BalanceBar(c.first, c.second)
      << "</td><td class=\"num\">" << pok + png << "</td><td class=\"num\">" << pok << " / " << png
      << "</td><td>" << BalanceBar(pok, png) << "</td></tr>";
  }
  s << "</table><h3>Per defect type</h3><table id=\"type-table\"><tr><th>type</th>"
       "<th>defects</th><th>samples with it</th><th>NG patches (MVTec category)</th>"
       "<th>share of NG patches</th></tr>";
  for (const std::string& type : types) {
    const auto ng = info.ng_patches_by_type.find(type);
    const int64_t n_ng = ng == info.ng_patches_by_type.end() ? 0 : ng->second;
    s << "<tr data-type=\"" << HtmlEscape(type) << "\"><td><span class=\"swatch\" "
      << "style=\"background:" << Css(colour_of[type]) << "\"></span>" << HtmlEscape(type)
      << "</td><td class=\"num\">" << info.defects_by_type.at(type) << "</td><td class=\"num\">"
      << samples_with_type[type] << "</td><td class=\"num\">" << n_ng << "</td><td class=\"num\">"
      << Percent(n_ng, ng_patches) << "</td></tr>";
  }
  const auto combined = info.ng_patches_by_type.find("combined");
  if (combined != info.ng_patches_by_type.end()) {
    s << "<tr data-type=\"combined\"><td>combined (several types)</td><td></td><td></td>"
         "<td class=\"num\">"
      << combined->second << "</td><td class=\"num\">" << Percent(combined->second, ng_patches)
      << "</td></tr>";
  }
  s << "</table>";
  if (!info.ng_patches_by_depth_bin.empty() || !info.defects_by_depth_bin.empty()) {
    s << "<h3>Per depth bin (maximum depth)</h3><table id=\"depth-table\"><tr><th>bin</th>"
         "<th>defects</th><th>NG patches</th></tr>";
    std::set<int> bins;
    for (const auto& [b, n] : info.defects_by_depth_bin) bins.insert(b);
    for (const auto& [b, n] : info.ng_patches_by_depth_bin) bins.insert(b);
    for (int b : bins) {
      const auto d = info.defects_by_depth_bin.find(b);
      const auto p = info.ng_patches_by_depth_bin.find(b);
      s << "<tr><td>[" << b << "] " << HtmlEscape(b < 0 ? "no depth" : info.BinLabel(b))
        << "</td><td class=\"num\">" << (d == info.defects_by_depth_bin.end() ? 0 : d->second)
        << "</td><td class=\"num\">" << (p == info.ng_patches_by_depth_bin.end() ? 0 : p->second)
        << "</td></tr>";
    }
    s << "</table>";
  }
  s << "</section>";

  s << "<section id=\"contact-sheet\"><h2>Samples</h2><p class=\"note\">" << result.thumbnails
    << " of " << records.size()
    << " samples, spread evenly over the dataset, each defect outlined in its type's colour:";
  for (const std::string& type : types) {
    s << "<span class=\"swatch\" style=\"background:" << Css(colour_of[type]) << "\"></span>"
      << HtmlEscape(type);
  }
  s << ". A defect you cannot see here at thumbnail size will be hard to see for a classifier "
       "that shrinks the image as much.</p><div class=\"sheet\">"
    << sheet.str() << "</div></section>";

  s << "<section id=\"defects\"><h2>Defects by type</h2><p class=\"note\">Crops around single "
       "defects (the mask outlined just outside it), "
    << crop.side_px << " px, at least " << crop.min_window_px
    << " image pixels of context; captions: sample, area, maximum depth, contrast c against "
       "the ring around the defect (negative = darker).";
  if (with_real) {
    s << " Real defects from <code>" << HtmlEscape(real.root)
      << "</code> beside them (orange), matched by type name; a real photo's crop shows its "
         "whole mask.";
  }
  s << "</p>";
  auto real_side = [&](const std::string& rt) {
    std::ostringstream r;
    r << "<div class=\"side real\"><h4>real: " << real.crops[rt].size() << " of " << real.photos[rt]
      << " photos (" << HtmlEscape(rt) << ")</h4><div class=\"strip\">";
    for (const Crop& c : real.crops[rt]) r << Figure("crop real", c);
    r << "</div></div>";
    return r.str();
  };
  for (const std::string& type : types) {
    const auto& crops = synthetic_crops[type];
    const auto rt = real_of.find(type);
    s << "<div class=\"type\" id=\"type-" << HtmlEscape(type) << "\"><h3><span class=\"swatch\" "
      << "style=\"background:" << Css(colour_of[type]) << "\"></span>" << HtmlEscape(type)
      << "</h3><div class=\"pair\"><div class=\"side synthetic\"><h4>synthetic: " << crops.size()
      << " of " << info.defects_by_type.at(type) << " defects</h4><div class=\"strip\">";
    for (const Crop& c : crops) s << Figure("crop synthetic", c);
    s << "</div></div>";
    if (rt != real_of.end()) {
      s << real_side(rt->second);
    } else if (with_real) {
      s << "<div class=\"side real\"><h4>real</h4><p class=\"note\">No real type of this "
           "name.</p></div>";
    }
    s << "</div></div>";
  }
  for (const std::string& rt : result.real_only_types) {
    s << "<div class=\"type real-only\" id=\"real-type-" << HtmlEscape(rt) << "\"><h3>"
      << HtmlEscape(rt) << " <span>(real only)</span></h3><p class=\"warn\">No defect type of "
      << "this dataset is named " << HtmlEscape(rt)
      << ": the recipe makes none like these, or calls them otherwise.</p><div class=\"pair\">"
         "<div class=\"side synthetic\"><h4>synthetic</h4><p class=\"note\">none</p></div>"
      << real_side(rt) << "</div></div>";
  }
  if (types.empty() && !with_real) s << "<p class=\"note\">The dataset holds no defects.</p>";
  s << "</section>";

  // Histograms.
  std::vector<double> real_areas, real_contrasts, real_elongations;
  for (const auto& m : real.measured) {
    real_areas.push_back(m.area_px);
    real_contrasts.push_back(m.look.contrast);
    real_elongations.push_back(m.look.elongation);
  }
  auto series = [&](const std::vector<double>& synthetic, const std::vector<double>* real_values) {
    std::vector<report::HistogramSeries> out = {{"synthetic", synthetic, "bar"}};
    if (with_real && real_values != nullptr) out.push_back({"real", *real_values, "bar-real"});
    return out;
  };
  report::HistogramSpec area_spec{"hist-area", "Defect area", "defect area (pixels, log scale)",
                                  o.histogram_bins, true};
  report::HistogramSpec depth_spec{"hist-depth", "Defect depth", "maximum defect depth (µm)",
                                   o.histogram_bins, false};
  report::HistogramSpec contrast_spec{"hist-contrast", "Defect contrast",
                                      "contrast (inside − ring) / ring, linear light",
                                      o.histogram_bins, false};
  report::HistogramSpec elongation_spec{"hist-elongation", "Defect elongation",
                                        "elongation (1 = round; ~length / width), log scale",
                                        o.histogram_bins, true};
  s << "<section id=\"histograms\"><h2>Defect statistics</h2><p class=\"note\">Bars are shares "
       "of each series' own count (legend: how many). Area and depth of all "
    << areas.size() << " defects; contrast and elongation of the " << elongations.size()
    << " defects in " << result.contrast_samples << " of " << records.size()
    << " samples read (spread evenly; contrast where the ring around the defect could be "
       "measured: "
    << result.contrast_defects
    << "), as fit-defects measures them (<code>docs/fit-defects.md</code>)";
  if (with_real) {
    s << "; real: each region of a real mask is one defect (" << real.measured.size()
      << " regions: 8-connected after closing 2-px gaps, specks under 4 px left out)";
  }
  s << ".</p><div class=\"row\"><div><h3>Area</h3>"
    << report::HistogramSvg(series(areas, &real_areas), area_spec) << "</div><div><h3>Depth</h3>"
    << report::HistogramSvg(series(depths, nullptr), depth_spec) << "</div><div><h3>Contrast</h3>"
    << report::HistogramSvg(series(contrasts, &real_contrasts), contrast_spec)
    << "</div><div><h3>Elongation</h3>"
    << report::HistogramSvg(series(elongations, &real_elongations), elongation_spec)
    << "</div></div></section>";

  s << "<section id=\"provenance\"><h2>Provenance</h2><table>"
    << "<tr><th>dataset</th><td>" << HtmlEscape(info.root) << "</td></tr>"
    << "<tr><th>recipe</th><td>" << HtmlEscape(info.recipe_name) << " (sha256 "
    << HtmlEscape(info.recipe_sha256) << ")</td></tr>";
  if (with_real) {
    s << "<tr><th>real defects</th><td>" << HtmlEscape(real.root) << " (" << real.types.size()
      << " types; " << real.empty_masks.size() << " photos with an empty mask left out)</td></tr>";
  }
  s << "</table></section><footer>Generated by flawforge " << FLAWFORGE_VERSION
    << " with <code>flawforge info --html</code>. Self-contained page: no scripts, no "
       "network.</footer></main></body></html>\n";

  const std::string page = s.str();
  WriteFileAtomic(html_path, page);
  result.bytes = static_cast<int64_t>(page.size());
  return result;
}

}  // namespace flawforge::pipeline
