#include "flawforge/pipeline/info_html.h"

#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <map>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "flawforge/pipeline/generate.h"
#include "flawforge/pipeline/info.h"
#include "flawforge/testing/chromium.h"
#include "flawforge/testing/cli_runner.h"
#include "flawforge/testing/test_util.h"
#include "flawforge/util/error.h"
#include "flawforge/util/file.h"

namespace flawforge::pipeline {
namespace {

namespace fs = std::filesystem;
using testing::ScratchDir;

// Two defect types (pits, scratches) on small built-in surfaces.
const char* kRecipe =
    "version: 1\n"
    "seed: 5\n"
    "count: 12\n"
    "input:\n"
    "  builtin: {finish: brushed, width: 160, height: 128}\n"
    "  pixel_size_um: 40\n"
    "generator: surface\n"
    "surface:\n"
    "  lights: [{azimuth_deg: 30, elevation_deg: 25, intensity: 1.0}]\n"
    "  defects:\n"
    "    - {type: pit, count: {choice: [1, 2]}, depth_um: {uniform: [40, 150]},\n"
    "       radius_mm: {uniform: [0.2, 0.4]}}\n"
    "    - {type: scratch, count: {choice: [0, 1]}, width_mm: 0.2,\n"
    "       length_mm: {uniform: [2, 4]}, depth_um: 30, angle_deg: {uniform: [0, 180]}}\n"
    "patches: {size: 64, stride: 64, ng_min_pixels: 10, ng_min_depth_um: 5}\n"
    "split: {val_fraction: 0.25, test_fraction: 0.25}\n"
    "writers: {imagefolder: {unit: patch}}\n";

// Generates the test dataset into `dir`/data and returns its folder.
fs::path MakeDataset(const ScratchDir& dir) {
  const fs::path recipe = dir / "r.yaml";
  std::ofstream(recipe) << kRecipe;
  GenerateOptions g;
  g.recipe_path = recipe.string();
  g.output_dir = (dir / "data").string();
  g.threads = 1;
  g.progress = false;
  RunGenerate(g);
  return dir / "data";
}

size_t CountOf(const std::string& text, const std::string& what) {
  size_t n = 0;
  for (size_t p = 0; (p = text.find(what, p)) != std::string::npos; p += what.size()) ++n;
  return n;
}

// Nothing fetched (the only URLs are SVG's namespace), nothing scripted,
// every picture inline.
void ExpectSelfContained(const std::string& html) {
  EXPECT_EQ(CountOf(html, "http"), CountOf(html, "xmlns=\"http://www.w3.org/2000/svg\""));
  EXPECT_EQ(html.find("url("), std::string::npos);
  EXPECT_EQ(html.find("<script"), std::string::npos);
  EXPECT_EQ(html.find("<link"), std::string::npos);
  EXPECT_GT(CountOf(html, "<img "), 0u);
  EXPECT_EQ(CountOf(html, "<img "), CountOf(html, "src=\"data:image/jpeg;base64,"));
}

// The sum of the data-n counts of the bars of the SVG with `id`.
int64_t HistogramTotal(const std::string& html, const std::string& id) {
  const size_t begin = html.find("<svg id=\"" + id + "\"");
  EXPECT_NE(begin, std::string::npos) << id;
  if (begin == std::string::npos) return -1;
  const size_t end = html.find("</svg>", begin);
  int64_t sum = 0;
  for (size_t p = html.find("data-n=\"", begin); p < end; p = html.find("data-n=\"", p + 1)) {
    sum += std::stoll(html.substr(p + 8));
  }
  return sum;
}

// A real-defect folder: <type>/NAME.png + NAME_mask.png, a dark blob each
// (`blobs` connected parts per photo).
void WriteRealType(const fs::path& dir, const std::string& type, int photos, int blobs) {
  fs::create_directories(dir / type);
  for (int i = 0; i < photos; ++i) {
    cv::Mat image(90, 120, CV_8UC1, cv::Scalar(170));
    cv::Mat mask = cv::Mat::zeros(image.size(), CV_8UC1);
    for (int b = 0; b < blobs; ++b) {
      cv::circle(mask, {20 + 40 * b, 30 + 5 * i}, 6 + i, cv::Scalar(255), cv::FILLED);
    }
    image.setTo(60, mask);
    const std::string stem = (dir / type / ("p" + std::to_string(i))).string();
    cv::imwrite(stem + ".png", image);
    cv::imwrite(stem + "_mask.png", mask);
  }
}

TEST(InfoHtml, SelfContainedPageWithTheDatasetsCounts) {
  ScratchDir dir;
  const fs::path data = MakeDataset(dir);
  const DatasetContents contents = ReadDatasetContents(data);
  InfoHtmlOptions o;
  o.contact_samples = 5;
  o.crops_per_type = 3;
  o.contrast_samples = 0;  // all
  const InfoHtmlResult r = WriteInfoHtml(data, (data / "info.html").string(), o);
  const std::string html = ReadFile(data / "info.html");
  EXPECT_EQ(r.bytes, static_cast<int64_t>(html.size()));
  // Self-contained: every picture inline, nothing fetched or scripted.
  ExpectSelfContained(html);

  EXPECT_EQ(r.thumbnails, 5);
  EXPECT_EQ(CountOf(html, "class=\"thumb\""), 5u);
  std::map<std::string, int64_t> defects_of;
  int64_t defects = 0, with_depth = 0, ng_samples = 0;
  std::map<std::string, std::pair<int64_t, int64_t>> ok_ng;  // split -> samples OK / NG
  for (const auto& s : contents.records) {
    (s.defects.empty() ? ok_ng[s.split].first : ok_ng[s.split].second) += 1;
    ng_samples += s.defects.empty() ? 0 : 1;
    for (const auto& d : s.defects) {
      ++defects_of[d.type];
      ++defects;
      with_depth += std::isfinite(d.max_depth_um) ? 1 : 0;
    }
  }
  ASSERT_EQ(defects_of.size(), 2u) << "the recipe makes pits and scratches";
  size_t expected_crops = 0;
  for (const auto& [type, n] : defects_of) {
    expected_crops += static_cast<size_t>(std::min<int64_t>(n, 3));
    EXPECT_NE(html.find("id=\"type-" + type + "\""), std::string::npos) << type;
  }
  EXPECT_EQ(static_cast<size_t>(r.synthetic_crops), expected_crops);
  EXPECT_EQ(CountOf(html, "class=\"crop synthetic\""), expected_crops);
  EXPECT_EQ(CountOf(html, "class=\"crop real\""), 0u);

  // Histograms count the dataset's defects: area and depth all of them,
  // contrast those it could measure (all, on these flat surfaces).
  EXPECT_EQ(HistogramTotal(html, "hist-area"), defects);
  EXPECT_EQ(HistogramTotal(html, "hist-depth"), with_depth);
  EXPECT_EQ(r.contrast_samples, ng_samples);
  EXPECT_EQ(r.contrast_defects, defects);
  EXPECT_EQ(HistogramTotal(html, "hist-contrast"), defects);
  EXPECT_EQ(HistogramTotal(html, "hist-elongation"), defects);
  EXPECT_NE(html.find("synthetic (" + std::to_string(defects) + ")"), std::string::npos);

  // Class balance: samples OK / NG per split, and patches.
  const DatasetInfo info = SummarizeDataset(contents, data);
  for (const auto& [split, c] : ok_ng) {
    const size_t row = html.find("<tr data-split=\"" + split + "\">");
    ASSERT_NE(row, std::string::npos) << split;
    const std::string tr = html.substr(row, html.find("</tr>", row) - row);
    EXPECT_NE(tr.find(">" + std::to_string(c.first) + " / " + std::to_string(c.second) + "<"),
              std::string::npos)
        << tr;
    const auto& labels = info.patches_by_split.at(split);
    const int64_t pok = labels.count("OK") ? labels.at("OK") : 0;
    const int64_t png = labels.count("NG") ? labels.at("NG") : 0;
    EXPECT_NE(tr.find(">" + std::to_string(pok) + " / " + std::to_string(png) + "<"),
              std::string::npos)
        << tr;
  }
  for (const auto& [type, n] : defects_of) {
    const size_t row = html.find("<tr data-type=\"" + type + "\">");
    ASSERT_NE(row, std::string::npos);
    EXPECT_NE(html.substr(row, 400).find("<td class=\"num\">" + std::to_string(n) + "</td>"),
              std::string::npos);
  }
}

TEST(InfoHtml, RealDefectsBesideTheirTypeAndRealOnlyTypesNamed) {
  ScratchDir dir;
  const fs::path data = MakeDataset(dir);
  WriteRealType(dir / "real", "Pit", 4, 1);       // matches "pit", case aside
  WriteRealType(dir / "real", "Blowhole", 2, 2);  // no such synthetic type
  InfoHtmlOptions o;
  o.contact_samples = 2;
  o.crops_per_type = 3;
  o.real = (dir / "real").string();
  const InfoHtmlResult r = WriteInfoHtml(data, (dir / "page.html").string(), o);
  const std::string html = ReadFile(dir / "page.html");
  EXPECT_EQ(r.real_crops, 3 + 2);
  EXPECT_EQ(CountOf(html, "class=\"crop real\""), 5u);
  EXPECT_EQ(r.real_only_types, std::vector<std::string>{"Blowhole"});
  EXPECT_NE(html.find("id=\"real-type-Blowhole\""), std::string::npos);
  // The real crops of Pit sit in the pit type's block.
  const size_t pit = html.find("id=\"type-pit\"");
  ASSERT_NE(pit, std::string::npos);
  const size_t next = html.find("<div class=\"type", pit + 1);
  EXPECT_EQ(CountOf(html.substr(pit, next - pit), "class=\"crop real\""), 3u);
  // Real parts (4 photos x 1 + 2 photos x 2) beside the synthetic defects.
  EXPECT_NE(html.find("real (8)"), std::string::npos);
  EXPECT_EQ(HistogramTotal(html, "hist-area") - HistogramTotal(html, "hist-depth"), 8);
  ExpectSelfContained(html);
}

TEST(InfoHtml, BadInputsNameTheFileAndTheFix) {
  ScratchDir dir;
  fs::create_directories(dir / "empty");
  try {
    WriteInfoHtml(dir / "empty", (dir / "x.html").string(), {});
    ADD_FAILURE() << "a folder that is not a dataset was accepted";
  } catch (const Error& e) {
    EXPECT_EQ(e.where(), (dir / "empty").string());
    EXPECT_FALSE(e.fix().empty());
  }
  const fs::path data = MakeDataset(dir);
  // A type folder whose photos have no masks.
  fs::create_directories(dir / "nomask" / "crack");
  cv::imwrite((dir / "nomask" / "crack" / "a.jpg").string(), cv::Mat(20, 20, CV_8UC1, 90));
  InfoHtmlOptions o;
  o.real = (dir / "nomask").string();
  try {
    WriteInfoHtml(data, (dir / "x.html").string(), o);
    ADD_FAILURE() << "a real folder without masks was accepted";
  } catch (const Error& e) {
    EXPECT_NE(e.where().find("crack"), std::string::npos) << e.Format();
    EXPECT_NE(e.fix().find("mask"), std::string::npos) << e.Format();
  }
  EXPECT_FALSE(fs::exists(dir / "x.html"));
  // A sample's mask gone from the dataset.
  const DatasetContents c = ReadDatasetContents(data);
  fs::path gone;
  for (const auto& s : c.records) {
    if (!s.defects.empty()) {
      gone = data / (s.image_path.substr(0, s.image_path.size() - 10) + "_mask_00.png");
      break;
    }
  }
  ASSERT_TRUE(fs::remove(gone));
  try {
    InfoHtmlOptions all;
    all.contact_samples = 100;
    WriteInfoHtml(data, (dir / "x.html").string(), all);
    ADD_FAILURE() << "a missing mask was not noticed";
  } catch (const Error& e) {
    EXPECT_EQ(e.where(), gone.string());
    EXPECT_NE(e.fix().find("--resume"), std::string::npos);
  }
  InfoHtmlOptions bad;
  bad.crop_px = 2;
  EXPECT_THROW(WriteInfoHtml(data, (dir / "x.html").string(), bad), Error);
}

// The command line: `info OUT --html` writes OUT/info.html; a bad --real
// folder exits 2 with the file and the fix.
TEST(InfoHtml, CommandLine) {
  ScratchDir dir;
  const fs::path data = MakeDataset(dir);
  auto r = testing::RunCli({"info", data.string(), "--html", "--samples", "3"}, dir.path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find("wrote " + (data / "info.html").string()), std::string::npos) << r.out;
  EXPECT_EQ(CountOf(ReadFile(data / "info.html"), "class=\"thumb\""), 3u);
  fs::create_directories(dir / "nomask" / "crack");
  cv::imwrite((dir / "nomask" / "crack" / "a.jpg").string(), cv::Mat(20, 20, CV_8UC1, 90));
  r = testing::RunCli({"info", data.string(), "--real", (dir / "nomask").string()}, dir.path());
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find((dir / "nomask" / "crack").string()), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("fix:"), std::string::npos) << r.err;
}

// Chromium must be there (scripts/setup installs it): a missing one fails.
TEST(InfoHtml, RendersInHeadlessChromium) {
  ScratchDir dir;
  const fs::path data = MakeDataset(dir);
  WriteRealType(dir / "real", "scratch", 2, 1);
  InfoHtmlOptions o;
  o.contact_samples = 6;
  o.crops_per_type = 4;
  o.real = (dir / "real").string();
  const fs::path html = dir / "info.html";
  const InfoHtmlResult r = WriteInfoHtml(data, html.string(), o);
  testing::ChromiumPage page;
  ASSERT_TRUE(testing::LoadInChromium(html, dir.path(), 1200, 2200, &page));
  for (const char* part :
       {"id=\"summary\"", "id=\"balance\"", "id=\"contact-sheet\"", "id=\"defects\"",
        "id=\"hist-area\"", "id=\"hist-depth\"", "id=\"hist-contrast\"", "id=\"hist-elongation\"",
        "id=\"type-pit\"", "id=\"type-scratch\""}) {
    EXPECT_NE(page.dom.find(part), std::string::npos) << part;
  }
  EXPECT_EQ(CountOf(page.dom, "class=\"thumb\""), 6u);
  EXPECT_EQ(CountOf(page.dom, "class=\"crop synthetic\""), static_cast<size_t>(r.synthetic_crops));
  EXPECT_EQ(CountOf(page.dom, "class=\"crop real\""), 2u);
  // The thumbnails decode: the top of the contact sheet is not page background.
  cv::Scalar mean, stddev;
  cv::meanStdDev(page.screenshot, mean, stddev);
  EXPECT_GT(stddev[0], 20.0);
}

}  // namespace
}  // namespace flawforge::pipeline
