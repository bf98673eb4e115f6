#include "flawforge/report/report.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <opencv2/imgproc.hpp>
#include <sstream>

#include "flawforge/image/io.h"
#include "flawforge/util/error.h"
#include "flawforge/util/file.h"
#include "flawforge/util/strings.h"
#include "flawforge/version.h"

namespace flawforge::report {
namespace {

using metrics::ClassificationReport;
using metrics::Confusion;
using metrics::Curve;

std::string Escape(const std::string& s) {
  std::string out;
  out.reserve(s.size());
  for (char c : s) {
    switch (c) {
      case '&':
        out += "&amp;";
        break;
      case '<':
        out += "&lt;";
        break;
      case '>':
        out += "&gt;";
        break;
      case '"':
        out += "&quot;";
        break;
      case '\'':
        out += "&#39;";
        break;
      default:
        out += c;
    }
  }
  return out;
}

std::string Base64Text(const std::string& data) {
  static const char kTable[] = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  std::string out;
  out.reserve((data.size() + 2) / 3 * 4);
  size_t i = 0;
  for (; i + 2 < data.size(); i += 3) {
    const uint32_t v = (static_cast<uint32_t>(static_cast<uint8_t>(data[i])) << 16) |
                       (static_cast<uint32_t>(static_cast<uint8_t>(data[i + 1])) << 8) |
                       static_cast<uint8_t>(data[i + 2]);
    out += kTable[(v >> 18) & 63];
    out += kTable[(v >> 12) & 63];
    out += kTable[(v >> 6) & 63];
    out += kTable[v & 63];
  }
  if (i < data.size()) {
    uint32_t v = static_cast<uint32_t>(static_cast<uint8_t>(data[i])) << 16;
    if (i + 1 < data.size()) v |= static_cast<uint32_t>(static_cast<uint8_t>(data[i + 1])) << 8;
    out += kTable[(v >> 18) & 63];
    out += kTable[(v >> 12) & 63];
    out += i + 1 < data.size() ? kTable[(v >> 6) & 63] : '=';
    out += '=';
  }
  return out;
}

// printf into a std::string.
std::string Percent(double v) { return std::isfinite(v) ? Fmt("%.1f %%", 100.0 * v) : "—"; }
std::string Number(double v, int digits = 3) {
  return std::isfinite(v) ? Fmt("%.*f", digits, v) : "—";
}
std::string Count(int64_t v) { return std::to_string(v); }

// Plot frame shared by the ROC and PR charts: unit square data, pixel box.
struct Frame {
  double width = 420, height = 380;
  double left = 62, right = 18, top = 20, bottom = 56;
  double X(double x) const { return left + x * (width - left - right); }
  double Y(double y) const { return height - bottom - y * (height - top - bottom); }
};

// Axes, grid and tick labels of a [0, 1] x [0, 1] chart.
std::string Axes(const Frame& f, const std::string& x_label, const std::string& y_label) {
  std::ostringstream s;
  for (int t = 0; t <= 5; ++t) {
    const double v = t / 5.0;
    s << Fmt("<line class=\"grid\" x1=\"%.1f\" y1=\"%.1f\" x2=\"%.1f\" y2=\"%.1f\"/>", f.X(v),
             f.Y(0), f.X(v), f.Y(1))
      << Fmt("<line class=\"grid\" x1=\"%.1f\" y1=\"%.1f\" x2=\"%.1f\" y2=\"%.1f\"/>", f.X(0),
             f.Y(v), f.X(1), f.Y(v))
      << Fmt("<text class=\"tick\" x=\"%.1f\" y=\"%.1f\" text-anchor=\"middle\">%.1f</text>",
             f.X(v), f.Y(0) + 18, v)
      << Fmt("<text class=\"tick\" x=\"%.1f\" y=\"%.1f\" text-anchor=\"end\">%.1f</text>",
             f.X(0) - 8, f.Y(v) + 4, v);
  }
  s << Fmt("<rect class=\"axis\" x=\"%.1f\" y=\"%.1f\" width=\"%.1f\" height=\"%.1f\"/>", f.X(0),
           f.Y(1), f.X(1) - f.X(0), f.Y(0) - f.Y(1))
    << Fmt("<text class=\"label\" x=\"%.1f\" y=\"%.1f\" text-anchor=\"middle\">%s</text>",
           (f.X(0) + f.X(1)) / 2, f.height - 14, Escape(x_label).c_str())
    << Fmt("<text class=\"label\" transform=\"translate(%.1f %.1f) rotate(-90)\" "
           "text-anchor=\"middle\">%s</text>",
           18.0, (f.Y(0) + f.Y(1)) / 2, Escape(y_label).c_str());
  return s.str();
}

std::string Svg(const Frame& f, const std::string& id, const std::string& title,
                const std::string& body) {
  return Fmt("<svg id=\"%s\" class=\"chart\" xmlns=\"http://www.w3.org/2000/svg\" "
             "viewBox=\"0 0 %.0f %.0f\" width=\"%.0f\" height=\"%.0f\" role=\"img\">",
             id.c_str(), f.width, f.height, f.width, f.height) +
         "<title>" + Escape(title) + "</title>" + body + "</svg>";
}

// The operating point and its label.
std::string Marker(const Frame& f, double x, double y, double threshold) {
  if (!std::isfinite(x) || !std::isfinite(y)) return {};
  const double px = f.X(x), py = f.Y(y);
  const bool left_side = x > 0.6;
  return Fmt("<circle class=\"operating-point\" cx=\"%.1f\" cy=\"%.1f\" r=\"6\"/>", px, py) +
         Fmt("<text class=\"op-label\" x=\"%.1f\" y=\"%.1f\" text-anchor=\"%s\">threshold "
             "%.3g</text>",
             left_side ? px - 10 : px + 10, y > 0.9 ? py + 18 : py - 10,
             left_side ? "end" : "start", threshold);
}

std::string RocChart(const ClassificationReport& r) {
  Frame f;
  std::ostringstream s;
  s << Axes(f, "False positive rate (OK flagged NG)", "True positive rate (NG caught)");
  s << Fmt("<line class=\"chance\" x1=\"%.1f\" y1=\"%.1f\" x2=\"%.1f\" y2=\"%.1f\"/>", f.X(0),
           f.Y(0), f.X(1), f.Y(1));
  if (r.roc.x.empty()) {
    s << Fmt(
        "<text class=\"empty\" x=\"%.1f\" y=\"%.1f\" text-anchor=\"middle\">undefined: the "
        "test set lacks NG or OK items</text>",
        f.X(0.5), f.Y(0.5));
  } else {
    s << "<polyline class=\"curve\" points=\"";
    for (size_t i = 0; i < r.roc.x.size(); ++i) {
      s << Fmt("%.1f,%.1f ", f.X(r.roc.x[i]), f.Y(r.roc.y[i]));
    }
    s << "\"/>";
    s << Fmt("<text class=\"area\" x=\"%.1f\" y=\"%.1f\" text-anchor=\"end\">AUROC %s</text>",
             f.X(1) - 10, f.Y(0) - 12, Number(r.auroc).c_str());
  }
  s << Marker(f, r.confusion.fpr(), r.confusion.tpr(), r.threshold);
  return Svg(f, "roc-curve", "ROC curve", s.str());
}

std::string PrChart(const ClassificationReport& r) {
  Frame f;
  std::ostringstream s;
  s << Axes(f, "Recall = TPR (NG caught)", "Precision (flagged items that are NG)");
  if (r.pr.x.empty()) {
    s << Fmt(
        "<text class=\"empty\" x=\"%.1f\" y=\"%.1f\" text-anchor=\"middle\">undefined: the "
        "test set has no NG item</text>",
        f.X(0.5), f.Y(0.5));
  } else {
    // Steps as average precision integrates them: precision P_i over (R_{i-1}, R_i].
    s << "<path class=\"curve\" d=\"";
    s << Fmt("M%.1f,%.1f", f.X(r.pr.x[0]), f.Y(r.pr.y.size() > 1 ? r.pr.y[1] : r.pr.y[0]));
    for (size_t i = 1; i < r.pr.x.size(); ++i) {
      s << Fmt(" V%.1f H%.1f", f.Y(r.pr.y[i]), f.X(r.pr.x[i]));
    }
    s << "\"/>";
    const double prevalence =
        static_cast<double>(r.confusion.tp + r.confusion.fn) /
        static_cast<double>(std::max<int64_t>(
            1, r.confusion.tp + r.confusion.fn + r.confusion.fp + r.confusion.tn));
    s << Fmt("<line class=\"chance\" x1=\"%.1f\" y1=\"%.1f\" x2=\"%.1f\" y2=\"%.1f\"/>", f.X(0),
             f.Y(prevalence), f.X(1), f.Y(prevalence));
    s << Fmt("<text class=\"area\" x=\"%.1f\" y=\"%.1f\" text-anchor=\"start\">AP %s</text>",
             f.X(0) + 10, f.Y(0) - 12, Number(r.average_precision).c_str());
  }
  s << Marker(f, r.confusion.tpr(), r.confusion.precision(), r.threshold);
  return Svg(f, "pr-curve", "Precision-recall curve", s.str());
}

std::string Um(double v) {
  return std::isfinite(v) ? Fmt("%g", v) : std::string(v > 0 ? "∞" : "−∞");
}

std::string DepthChart(const ClassificationReport& r) {
  Frame f;
  const size_t n = r.depth_bins.size();
  f.width = std::max(420.0, 120.0 + 90.0 * static_cast<double>(n));
  f.bottom = 74;
  std::ostringstream s;
  for (int t = 0; t <= 5; ++t) {
    const double v = t / 5.0;
    s << Fmt("<line class=\"grid\" x1=\"%.1f\" y1=\"%.1f\" x2=\"%.1f\" y2=\"%.1f\"/>", f.X(0),
             f.Y(v), f.X(1), f.Y(v))
      << Fmt("<text class=\"tick\" x=\"%.1f\" y=\"%.1f\" text-anchor=\"end\">%d %%</text>",
             f.X(0) - 8, f.Y(v) + 4, t * 20);
  }
  const double slot = (f.X(1) - f.X(0)) / static_cast<double>(std::max<size_t>(n, 1));
  for (size_t i = 0; i < n; ++i) {
    const auto& b = r.depth_bins[i];
    const double cx = f.X(0) + slot * (static_cast<double>(i) + 0.5);
    const double w = std::min(60.0, slot * 0.7);
    const std::string range =
        std::isfinite(b.hi_um) ? Um(b.lo_um) + "–" + Um(b.hi_um) : "≥ " + Um(b.lo_um);
    if (b.ng > 0) {
      const double tpr = b.tpr();
      s << Fmt("<rect class=\"bar\" x=\"%.1f\" y=\"%.1f\" width=\"%.1f\" height=\"%.1f\">",
               cx - w / 2, f.Y(tpr), w, f.Y(0) - f.Y(tpr))
        << "<title>" << Escape(range) << " µm: " << b.detected << " of " << b.ng
        << " detected</title></rect>"
        << Fmt("<text class=\"bar-value\" x=\"%.1f\" y=\"%.1f\" text-anchor=\"middle\">%.0f "
               "%%</text>",
               cx, f.Y(tpr) - 6, 100.0 * tpr);
    } else {
      s << Fmt("<text class=\"empty\" x=\"%.1f\" y=\"%.1f\" text-anchor=\"middle\">no NG</text>",
               cx, f.Y(0) - 8);
    }
    s << Fmt("<text class=\"tick\" x=\"%.1f\" y=\"%.1f\" text-anchor=\"middle\">%s</text>", cx,
             f.Y(0) + 18, Escape(range).c_str())
      << Fmt("<text class=\"tick small\" x=\"%.1f\" y=\"%.1f\" "
             "text-anchor=\"middle\">%lld/%lld</text>",
             cx, f.Y(0) + 34, static_cast<long long>(b.detected), static_cast<long long>(b.ng));
  }
  s << Fmt("<line class=\"axis-line\" x1=\"%.1f\" y1=\"%.1f\" x2=\"%.1f\" y2=\"%.1f\"/>", f.X(0),
           f.Y(0), f.X(1), f.Y(0))
    << Fmt("<text class=\"label\" x=\"%.1f\" y=\"%.1f\" text-anchor=\"middle\">Maximum defect "
           "depth (µm); detected / NG items below</text>",
           (f.X(0) + f.X(1)) / 2, f.height - 12)
    << Fmt("<text class=\"label\" transform=\"translate(%.1f %.1f) rotate(-90)\" "
           "text-anchor=\"middle\">TPR (NG caught)</text>",
           18.0, (f.Y(0) + f.Y(1)) / 2);
  return Svg(f, "tpr-by-depth", "TPR by defect depth", s.str());
}

std::string ConfusionChart(const Confusion& c) {
  Frame f;
  f.width = 420;
  f.height = 330;
  const double x0 = 130, y0 = 70, cell = 130;
  std::ostringstream s;
  const int64_t ng = c.tp + c.fn, ok = c.fp + c.tn;
  struct Cell {
    int row, col;
    int64_t n, row_total;
    const char* name;
    bool correct;
  };
  const Cell cells[] = {{0, 0, c.tp, ng, "TP", true},
                        {0, 1, c.fn, ng, "FN", false},
                        {1, 0, c.fp, ok, "FP", false},
                        {1, 1, c.tn, ok, "TN", true}};
  for (const auto& e : cells) {
    const double frac =
        e.row_total > 0 ? static_cast<double>(e.n) / static_cast<double>(e.row_total) : 0.0;
    const double x = x0 + e.col * cell, y = y0 + e.row * cell;
    // Shade by the share of the row: dark = most items of that ground truth.
    s << Fmt("<rect class=\"cm-cell %s\" x=\"%.1f\" y=\"%.1f\" width=\"%.1f\" height=\"%.1f\" "
             "fill-opacity=\"%.3f\"/>",
             e.correct ? "cm-correct" : "cm-wrong", x, y, cell, cell, 0.12 + 0.78 * frac)
      << Fmt("<rect class=\"cm-border\" x=\"%.1f\" y=\"%.1f\" width=\"%.1f\" height=\"%.1f\"/>", x,
             y, cell, cell)
      << Fmt("<text class=\"cm-count%s\" x=\"%.1f\" y=\"%.1f\" "
             "text-anchor=\"middle\">%lld</text>",
             frac > 0.55 ? " light" : "", x + cell / 2, y + cell / 2 + 4,
             static_cast<long long>(e.n))
      << Fmt("<text class=\"cm-sub%s\" x=\"%.1f\" y=\"%.1f\" text-anchor=\"middle\">%s · %s of "
             "row</text>",
             frac > 0.55 ? " light" : "", x + cell / 2, y + cell / 2 + 28, e.name,
             e.row_total > 0 ? Percent(frac).c_str() : "—");
  }
  s << Fmt("<text class=\"label\" x=\"%.1f\" y=\"%.1f\" text-anchor=\"middle\">Predicted</text>",
           x0 + cell, 24.0)
    << Fmt("<text class=\"tick\" x=\"%.1f\" y=\"%.1f\" text-anchor=\"middle\">NG "
           "(defective)</text>",
           x0 + cell / 2, 52.0)
    << Fmt("<text class=\"tick\" x=\"%.1f\" y=\"%.1f\" text-anchor=\"middle\">OK (good)</text>",
           x0 + 1.5 * cell, 52.0)
    << Fmt("<text class=\"label\" transform=\"translate(%.1f %.1f) rotate(-90)\" "
           "text-anchor=\"middle\">Ground truth</text>",
           22.0, y0 + cell)
    << Fmt("<text class=\"tick\" x=\"%.1f\" y=\"%.1f\" text-anchor=\"end\">NG (%lld)</text>",
           x0 - 10, y0 + cell / 2 + 4, static_cast<long long>(ng))
    << Fmt("<text class=\"tick\" x=\"%.1f\" y=\"%.1f\" text-anchor=\"end\">OK (%lld)</text>",
           x0 - 10, y0 + 1.5 * cell + 4, static_cast<long long>(ok));
  return Svg(f, "confusion-matrix", "Confusion matrix", s.str());
}

// 8-bit version of a gallery patch for PNG.
cv::Mat To8Bit(const cv::Mat& m) {
  cv::Mat out;
  switch (m.depth()) {
    case CV_8U:
      return m;
    case CV_16U:
      m.convertTo(out, CV_8U, 1.0 / 257.0);
      return out;
    default:
      m.convertTo(out, CV_8U, 255.0);  // float in [0, 1], saturated
      return out;
  }
}

const char* OutcomeText(const std::string& outcome) {
  if (outcome == "TP") return "True positives: NG parts the classifier flagged (correct).";
  if (outcome == "FN")
    return "False negatives: NG parts it passed as OK (escapes; the costly error).";
  if (outcome == "FP")
    return "False positives: OK parts it flagged NG (false alarms, re-inspection).";
  if (outcome == "TN") return "True negatives: OK parts it passed (correct).";
  return "";
}

std::string Gallery(const std::vector<GalleryItem>& items) {
  std::ostringstream s;
  s << "<section id=\"gallery\"><h2>Example patches</h2>"
       "<p class=\"note\">A few test patches per outcome at the operating threshold, with the "
       "classifier's NG score (0 = surely OK, 1 = surely NG).</p>";
  if (items.empty()) s << "<p class=\"note\">No patches were supplied.</p>";
  s << "<div class=\"outcomes\">";
  for (const char* outcome : {"TP", "FN", "FP", "TN"}) {
    std::ostringstream row;
    int n = 0;
    for (const auto& it : items) {
      if (it.outcome != outcome || it.image.empty()) continue;
      ++n;
      const std::string png = image::Encode(To8Bit(it.image), ".png");
      const std::string name = std::filesystem::path(it.path).filename().string();
      row << "<figure class=\"gallery-item\" title=\"" << Escape(it.path) << "\">"
          << "<img alt=\"" << outcome << " patch " << Escape(name)
          << "\" src=\"data:image/png;base64," << Base64Text(png) << "\"/>"
          << "<figcaption><b>score " << Number(it.score) << "</b>";
      if (std::isfinite(it.depth_um)) row << "<br/>depth " << Fmt("%.3g", it.depth_um) << " µm";
      row << "<br/><span class=\"path\">" << Escape(name) << "</span></figcaption></figure>";
    }
    if (n == 0) continue;
    s << "<div class=\"outcome outcome-" << outcome << "\"><h3>" << outcome << " <span>"
      << OutcomeText(outcome) << "</span></h3><div class=\"strip\">" << row.str() << "</div></div>";
  }
  s << "</div></section>";
  return s.str();
}

const char kStyle[] = R"css(
body{font-family:"DejaVu Sans",Helvetica,Arial,sans-serif;color:#1d2733;background:#f4f6f8;margin:0}
main{max-width:1120px;margin:0 auto;padding:24px 32px 48px}
header{background:#1f3a5a;color:#fff;padding:22px 32px}
header h1{margin:0;font-size:24px;font-weight:600}
header p{margin:6px 0 0;color:#c9d6e4;font-size:13px}
h2{font-size:18px;margin:0 0 6px;color:#1f3a5a}
h3{font-size:14px;margin:14px 0 6px}
h3 span{font-weight:normal;color:#555}
section{background:#fff;border:1px solid #dde3ea;border-radius:6px;padding:18px 20px;margin:18px 0}
.note{color:#555;font-size:13px;margin:4px 0 12px;line-height:1.45}
.cards{display:flex;flex-wrap:wrap;gap:12px}
.card{flex:1 1 120px;border:1px solid #dde3ea;border-radius:6px;padding:10px 12px;background:#fafbfc}
.card .v{font-size:22px;font-weight:600;color:#1f3a5a}
.card .k{font-size:12px;color:#555}
.row{display:flex;flex-wrap:wrap;gap:18px}
.row>div{flex:1 1 420px}
table{border-collapse:collapse;font-size:13px;width:100%}
th,td{border-bottom:1px solid #e4e8ed;padding:6px 8px;text-align:left;vertical-align:top}
th{background:#f0f3f6;font-weight:600}
td.num{text-align:right;font-variant-numeric:tabular-nums}
.chart{max-width:100%;height:auto;font-size:12px}
.chart .grid{stroke:#e6e9ee;stroke-width:1}
.chart .axis{fill:none;stroke:#888;stroke-width:1}
.chart .axis-line{stroke:#888}
.chart .tick{fill:#444;font-size:11px}
.chart .small{fill:#777;font-size:10px}
.chart .label{fill:#222;font-size:12px;font-weight:600}
.chart .curve{fill:none;stroke:#1f6fb2;stroke-width:2.2}
.chart .chance{stroke:#aaa;stroke-dasharray:5 4}
.chart .operating-point{fill:#e8590c;stroke:#fff;stroke-width:2}
.chart .op-label{fill:#c2410c;font-size:12px;font-weight:600}
.chart .area{fill:#1f6fb2;font-size:14px;font-weight:600}
.chart .empty{fill:#999;font-size:12px}
.chart .bar{fill:#1f6fb2}
.chart .bar-value{fill:#1d2733;font-size:12px;font-weight:600}
.cm-correct{fill:#1f6fb2}.cm-wrong{fill:#d9480f}
.cm-border{fill:none;stroke:#fff;stroke-width:3}
.cm-count{fill:#1d2733;font-size:26px;font-weight:600}
.cm-sub{fill:#1d2733;font-size:11px}
.cm-count.light,.cm-sub.light{fill:#fff}
.outcomes{display:grid;grid-template-columns:repeat(auto-fit,minmax(480px,1fr));gap:4px 24px}
.strip{display:flex;flex-wrap:wrap;gap:10px}
.gallery-item{margin:0;width:150px;font-size:11px;color:#444}
.gallery-item img{width:150px;height:150px;object-fit:contain;background:#222;border-radius:4px;image-rendering:pixelated;border:3px solid #ccc}
.outcome-TP img,.outcome-TN img{border-color:#1f6fb2}
.outcome-FP img,.outcome-FN img{border-color:#d9480f}
.path{color:#777;word-break:break-all}
.warning{background:#fff4e6;border-color:#f08c00;color:#5c3200}
.warning h2{color:#c2410c}
footer{color:#888;font-size:11px;text-align:center;margin-top:24px}
)css";

}  // namespace

std::string HtmlEscape(const std::string& s) { return Escape(s); }
std::string Base64(const std::string& data) { return Base64Text(data); }
const char* ReportStyle() { return kStyle; }
std::string PngDataUri(const cv::Mat& image) {
  return "data:image/png;base64," + Base64Text(image::Encode(image, ".png"));
}

std::string RenderReportHtml(const ReportInput& input) {
  const ClassificationReport& r = input.classification;
  const Confusion& c = r.confusion;
  std::ostringstream s;
  s << "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"/>"
    << "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\"/>"
    << "<title>" << Escape(input.title) << "</title><style>" << kStyle << "</style></head><body>"
    << "<header><h1 id=\"title\">" << Escape(input.title) << "</h1><p>flawforge "
    << FLAWFORGE_VERSION
    << " · binary inspection: NG = defective (positive class), OK = good · an item is flagged "
       "NG when its score ≥ the threshold</p></header><main>";

  if (!input.warnings.empty()) {
    s << "<section id=\"warnings\" class=\"warning\"><h2>Warning</h2>";
    for (const auto& w : input.warnings) s << "<p class=\"warning-text\">" << Escape(w) << "</p>";
    s << "</section>";
  }

  // Headline figures.
  s << "<section id=\"summary\"><h2>Summary at the operating threshold</h2><p class=\"note\">"
    << "Threshold " << Number(r.threshold, 4);
  if (!r.threshold_rule.empty()) s << " (" << Escape(r.threshold_rule) << ")";
  s << ". TPR is the share of defective parts caught; FPR the share of good parts falsely "
       "flagged; precision the share of flagged parts that really are defective.</p>"
       "<div class=\"cards\">";
  const std::pair<const char*, std::string> cards[] = {
      {"TPR (detection rate)", Percent(c.tpr())},
      {"FPR (false-alarm rate)", Percent(c.fpr())},
      {"Precision", Percent(c.precision())},
      {"F1", Number(c.f1())},
      {"AUROC", Number(r.auroc)},
      {"Average precision", Number(r.average_precision)}};
  for (const auto& [k, v] : cards) {
    s << "<div class=\"card\"><div class=\"v\">" << v << "</div><div class=\"k\">" << k
      << "</div></div>";
  }
  s << "</div></section>";

  // Confusion matrix and metric table side by side.
  s << "<section id=\"confusion\"><div class=\"row\"><div><h2>Confusion matrix</h2><p "
       "class=\"note\">Rows: what the part really is; columns: what the classifier said. Blue "
       "cells are correct, orange cells are errors; shading is the share of the row.</p>"
    << ConfusionChart(c) << "</div><div><h2>Metrics</h2><table id=\"metric-table\">"
    << "<tr><th>Metric</th><th>Value</th><th>Definition</th></tr>";
  auto row = [&](const std::string& k, const std::string& v, const std::string& d) {
    s << "<tr><td>" << Escape(k) << "</td><td class=\"num\">" << Escape(v) << "</td><td>"
      << Escape(d) << "</td></tr>";
  };
  row("TP / FN / FP / TN",
      Count(c.tp) + " / " + Count(c.fn) + " / " + Count(c.fp) + " / " + Count(c.tn),
      "counts at the threshold");
  row("TPR", Percent(c.tpr()), "TP / (TP + FN)");
  row("FPR", Percent(c.fpr()), "FP / (FP + TN)");
  row("Precision", Percent(c.precision()), "TP / (TP + FP)");
  row("F1", Number(c.f1()), "2 TP / (2 TP + FP + FN)");
  row("AUROC", Number(r.auroc), "area under the ROC curve, threshold-free; 0.5 = chance");
  row("Average precision", Number(r.average_precision),
      "area under the PR curve (step-wise), threshold-free");
  row("Threshold", Number(r.threshold, 4), r.threshold_rule);
  for (const auto& [k, v] : input.extra_metrics) row(k, v, "");
  s << "</table></div></div></section>";

  s << "<section id=\"curves\"><div class=\"row\"><div><h2>ROC curve</h2><p class=\"note\">"
       "Every possible threshold, from strict (bottom left) to lenient (top right). The dot is "
       "the threshold in use; the dashed line is a random classifier.</p>"
    << RocChart(r)
    << "</div><div><h2>Precision-recall curve</h2><p class=\"note\">How many flagged parts are "
       "really defective as the detection rate rises. With few defects, this shows false alarms "
       "more honestly than ROC; the dashed line is the defect rate of the test set.</p>"
    << PrChart(r) << "</div></div></section>";

  s << "<section id=\"depth\"><h2>Detection rate by defect depth</h2><p class=\"note\">TPR of "
       "the NG items in each maximum-depth bin at the operating threshold. Shallow defects are "
       "the hardest; check the bins that your inspection specification must catch.</p>";
  if (r.depth_bins.empty()) {
    s << "<p class=\"note\">No depth bins were given.</p>";
  } else {
    s << DepthChart(r);
  }
  s << "</section>";

  if (!r.by_type.empty()) {
    s << "<section id=\"per-type\"><h2>Detection by defect type</h2><p class=\"note\">Each "
         "type's NG items against every OK item: TPR at the operating threshold, and AUROC as if "
         "the test set held only that type of defect (an item of several types counts for "
         "each).</p><table id=\"per-type-table\"><tr><th>Defect type</th><th>NG items</th>"
         "<th>Detected</th><th>TPR</th><th>AUROC (vs. "
      << Count(r.by_type.front().ok) << " OK)</th></tr>";
    for (const auto& t : r.by_type) {
      s << "<tr><td>" << Escape(t.type) << "</td><td class=\"num\">" << Count(t.ng)
        << "</td><td class=\"num\">" << Count(t.detected) << "</td><td class=\"num\">"
        << Percent(t.tpr()) << "</td><td class=\"num\">" << Number(t.auroc) << "</td></tr>";
    }
    s << "</table></section>";
  }

  s << Gallery(input.gallery);

  if (!input.provenance.empty()) {
    s << "<section id=\"provenance\"><h2>Provenance</h2><p class=\"note\">What produced these "
         "figures. Distribution metrics (FID, KID, ...) are only comparable between reports "
         "that name the same feature extractor.</p><table>";
    for (const auto& [k, v] : input.provenance) {
      s << "<tr><th>" << Escape(k) << "</th><td>" << Escape(v) << "</td></tr>";
    }
    s << "</table></section>";
  }
  s << "<footer>Generated by flawforge " << FLAWFORGE_VERSION
    << ". Self-contained page: no scripts, no network.</footer></main></body></html>\n";
  return s.str();
}

void WriteReportHtml(const ReportInput& input, const std::string& path) {
  WriteFileAtomic(path, RenderReportHtml(input));
}

}  // namespace flawforge::report
