// report.html: one self-contained page (inline SVG and inline images, no
// network) that a quality engineer can read: the confusion matrix, ROC and PR
// curves, the TPR-by-depth bar chart, TPR and AUROC per defect type, a metric
// table, warnings, and a gallery of TP / FP / FN / TN patches.
#pragma once

#include <opencv2/core.hpp>
#include <string>
#include <utility>
#include <vector>

#include "flawforge/metrics/classification.h"

namespace flawforge::report {

// One patch shown in the gallery.
struct GalleryItem {
  // The patch as shown (8-bit BGR or grey; encoded inline as PNG).
  cv::Mat image;
  // "TP", "FP", "FN" or "TN".
  std::string outcome;
  double score = 0.0;
  // Source path and, for NG, the defect depth (NaN if unknown).
  std::string path;
  double depth_um = 0.0;
};

// Everything on the page.
struct ReportInput {
  // Page title, e.g. "TSTR: synthetic blade patches → real photos".
  std::string title;
  // Free-form provenance lines (model, datasets, protocol, feature extractor).
  std::vector<std::pair<std::string, std::string>> provenance;
  metrics::ClassificationReport classification;
  // Extra rows of the metric table (name, formatted value), e.g. SSIM, FID.
  std::vector<std::pair<std::string, std::string>> extra_metrics;
  // At most a few per outcome; chosen by the caller.
  std::vector<GalleryItem> gallery;
  // Warnings shown at the top of the page (e.g. the judge could not see the
  // defects of its own validation set).
  std::vector<std::string> warnings;
};

// The page as a string.
std::string RenderReportHtml(const ReportInput& input);

// Building blocks for other self-contained pages (compare-optics): text
// escaped for HTML, bytes as base64, the report's style sheet (CSS), and an
// image as an inline `data:image/png;base64,...` URI (8-bit BGR or grey).
std::string HtmlEscape(const std::string& s);
std::string Base64(const std::string& data);
const char* ReportStyle();
std::string PngDataUri(const cv::Mat& image);
// Writes the page atomically to `path`; throws flawforge::Error on failure.
void WriteReportHtml(const ReportInput& input, const std::string& path);

}  // namespace flawforge::report
