#include "flawforge/report/report.h"

#include <gtest/gtest.h>

#include <opencv2/imgproc.hpp>

#include "flawforge/testing/chromium.h"
#include "flawforge/testing/test_util.h"
#include "flawforge/util/error.h"
#include "flawforge/util/file.h"

namespace flawforge::report {
namespace {

namespace fs = std::filesystem;

// A report on 200 synthetic items: NG scores drift up with depth.
ReportInput SyntheticInput() {
  std::vector<metrics::ScoredItem> items;
  for (int i = 0; i < 200; ++i) {
    metrics::ScoredItem it;
    it.label = i % 5 == 0 ? 1 : 0;
    const double u = static_cast<double>((i * 37) % 101) / 100.0;
    if (it.label == 1) {
      it.depth_um = 2.0 + 0.25 * i;
      it.score = std::min(1.0, 0.25 + 0.5 * u + 0.01 * it.depth_um);
    } else {
      it.score = 0.6 * u;
    }
    it.path = "real/patch_" + std::to_string(i) + ".png";
    if (it.label == 1) it.types = {i % 10 == 0 ? "blow<hole>" : "crack"};
    items.push_back(it);
  }
  const double inf = std::numeric_limits<double>::infinity();
  ReportInput in;
  in.title = "TSTR: synthetic <blade> patches → real photos";
  in.classification = metrics::EvaluateScores(items, 0.5, {0, 10, 20, 30, 40, inf});
  in.classification.threshold_rule = "max_f1 on synthetic val";
  in.provenance = {{"model", "runs/mobilenet_v2"},
                   {"feature extractor", "inception.pt (sha256 ab12)"}};
  in.extra_metrics = {{"SSIM (mean)", "0.7961"}, {"FID", "41.2"}};
  in.warnings = {"the judge cannot see the defects"};
  const char* outcomes[] = {"TP", "FP", "FN", "TN"};
  for (int k = 0; k < 8; ++k) {
    GalleryItem g;
    g.outcome = outcomes[k % 4];
    g.image = cv::Mat(64, 64, CV_8UC3, cv::Scalar(40 + 20 * k, 90, 160));
    cv::circle(g.image, {32, 32}, 6 + k, cv::Scalar(20, 20, 20), -1);
    g.score = 0.1 * k;
    g.path = "real/g" + std::to_string(k) + ".png";
    g.depth_um = k % 4 < 2 ? 12.5 : std::numeric_limits<double>::quiet_NaN();
    in.gallery.push_back(g);
  }
  return in;
}

void ExpectParts(const std::string& html) {
  for (const char* part : {"id=\"confusion-matrix\"",
                           "id=\"roc-curve\"",
                           "id=\"pr-curve\"",
                           "id=\"tpr-by-depth\"",
                           "id=\"metric-table\"",
                           "id=\"gallery\"",
                           "id=\"provenance\"",
                           "class=\"operating-point\"",
                           "outcome-TP",
                           "outcome-FP",
                           "outcome-FN",
                           "outcome-TN",
                           "data:image/png;base64,",
                           "False positive rate",
                           "Maximum defect depth (µm)",
                           "SSIM (mean)",
                           "inception.pt",
                           "id=\"per-type-table\"",
                           "blow&lt;hole&gt;",
                           "crack",
                           "id=\"warnings\"",
                           "the judge cannot see the defects"}) {
    EXPECT_NE(html.find(part), std::string::npos) << part;
  }
}

TEST(Report, HasEveryPartAndEscapes) {
  const ReportInput in = SyntheticInput();
  const std::string html = RenderReportHtml(in);
  ExpectParts(html);
  EXPECT_NE(html.find("synthetic &lt;blade&gt; patches"), std::string::npos);
  EXPECT_EQ(html.find("<blade>"), std::string::npos);
  // Self-contained: nothing fetched, nothing scripted.
  EXPECT_EQ(html.find("<script"), std::string::npos);
  EXPECT_EQ(html.find("src=\"http"), std::string::npos);
  EXPECT_EQ(html.find("href=\"http"), std::string::npos);
  // Two operating points (ROC and PR), one bar per depth bin with NG.
  size_t n = 0;
  for (size_t p = 0; (p = html.find("class=\"operating-point\"", p)) != std::string::npos; ++p) ++n;
  EXPECT_EQ(n, 2u);
  size_t bars = 0;
  for (size_t p = 0; (p = html.find("class=\"bar\"", p)) != std::string::npos; ++p) ++bars;
  size_t bins_with_ng = 0;
  for (const auto& b : in.classification.depth_bins) bins_with_ng += b.ng > 0;
  EXPECT_EQ(bars, bins_with_ng);
  EXPECT_GT(bars, 2u);
  // The counts appear in the table.
  const auto& c = in.classification.confusion;
  EXPECT_NE(html.find(std::to_string(c.tp) + " / " + std::to_string(c.fn) + " / " +
                      std::to_string(c.fp) + " / " + std::to_string(c.tn)),
            std::string::npos);
}

TEST(Report, OneClassStillRenders) {
  ReportInput in;
  in.title = "only OK";
  metrics::ScoredItem it;
  it.score = 0.2;
  in.classification = metrics::EvaluateScores({it, it}, 0.5, {});
  const std::string html = RenderReportHtml(in);
  EXPECT_NE(html.find("undefined"), std::string::npos);
  EXPECT_NE(html.find("No depth bins"), std::string::npos);
  EXPECT_EQ(html.find("nan"), std::string::npos);
  // No types, no warnings: neither section.
  EXPECT_EQ(html.find("id=\"per-type\""), std::string::npos);
  EXPECT_EQ(html.find("id=\"warnings\""), std::string::npos);
}

TEST(Report, WriteFailsOnBadPath) {
  testing::ScratchDir dir;
  WriteFileAtomic(dir / "file", "x");
  EXPECT_THROW(WriteReportHtml(SyntheticInput(), (dir / "file" / "report.html").string()), Error);
}

// Chromium must be there (scripts/setup installs it): a missing one fails.
TEST(Report, RendersInHeadlessChromium) {
  testing::ScratchDir dir;
  const fs::path html = dir / "report.html";
  WriteReportHtml(SyntheticInput(), html.string());
  testing::ChromiumPage page;
  ASSERT_TRUE(testing::LoadInChromium(html, dir.path(), 1200, 2000, &page));
  ExpectParts(page.dom);
}

}  // namespace
}  // namespace flawforge::report
