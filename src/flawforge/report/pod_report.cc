#include "flawforge/report/pod_report.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <sstream>

#include "flawforge/report/report.h"
#include "flawforge/util/file.h"
#include "flawforge/util/strings.h"
#include "flawforge/version.h"

namespace flawforge::report {
namespace {

std::string Value(double v) { return std::isfinite(v) ? Fmt("%.4g", v) : "—"; }

// Plot box of a POD chart; x is log10 of the size.
struct PodFrame {
  double width = 640, height = 380;
  double left = 62, right = 24, top = 24, bottom = 56;
  double lx0 = 0.0, lx1 = 1.0;
  double X(double size) const {
    return left + (std::log10(size) - lx0) / (lx1 - lx0) * (width - left - right);
  }
  double Y(double pod) const { return height - bottom - pod * (height - top - bottom); }
};

const char kPodStyle[] = R"css(
.chart .hit{fill:#1f6fb2;fill-opacity:.55}
.chart .miss{fill:#d9480f;fill-opacity:.55}
.chart .bound{fill:none;stroke:#1f6fb2;stroke-width:1.6;stroke-dasharray:6 4}
.chart .mark{stroke:#555;stroke-width:1;stroke-dasharray:3 3}
.chart .mark-label{fill:#333;font-size:11px}
.status-bad{color:#c2410c;font-weight:600}
)css";

}  // namespace

std::string PodChartSvg(const PodSection& section, const std::string& size_label) {
  const metrics::PodFit& fit = section.fit;
  PodFrame f;
  double lo = HUGE_VAL, hi = 0.0;
  for (const auto& h : section.data) {
    lo = std::min(lo, h.size);
    hi = std::max(hi, h.size);
  }
  if (std::isfinite(fit.a90_95)) hi = std::max(hi, fit.a90_95);
  if (!(lo > 0.0) || !(hi > 0.0)) {
    lo = 1.0;
    hi = 10.0;
  }
  if (hi <= lo * 1.01) hi = lo * 2.0;
  f.lx0 = std::floor(std::log10(lo) * 10.0) / 10.0;
  f.lx1 = std::ceil(std::log10(hi * 1.05) * 10.0) / 10.0;
  std::ostringstream s;
  // Grid: POD every 0.1, sizes at 1, 2, 5 x 10^k.
  for (int t = 0; t <= 10; ++t) {
    const double v = t / 10.0;
    s << Fmt("<line class=\"grid\" x1=\"%.1f\" y1=\"%.1f\" x2=\"%.1f\" y2=\"%.1f\"/>", f.left,
             f.Y(v), f.width - f.right, f.Y(v));
    if (t % 2 == 0) {
      s << Fmt("<text class=\"tick\" x=\"%.1f\" y=\"%.1f\" text-anchor=\"end\">%.1f</text>",
               f.left - 8, f.Y(v) + 4, v);
    }
  }
  for (int k = static_cast<int>(std::floor(f.lx0)); k <= static_cast<int>(std::ceil(f.lx1)); ++k) {
    for (const double m : {1.0, 2.0, 5.0}) {
      const double v = m * std::pow(10.0, k);
      const double lv = std::log10(v);
      if (lv < f.lx0 || lv > f.lx1) continue;
      s << Fmt("<line class=\"grid\" x1=\"%.1f\" y1=\"%.1f\" x2=\"%.1f\" y2=\"%.1f\"/>", f.X(v),
               f.Y(0), f.X(v), f.Y(1))
        << Fmt("<text class=\"tick\" x=\"%.1f\" y=\"%.1f\" text-anchor=\"middle\">%g</text>",
               f.X(v), f.Y(0) + 18, v);
    }
  }
  s << Fmt("<rect class=\"axis\" x=\"%.1f\" y=\"%.1f\" width=\"%.1f\" height=\"%.1f\"/>", f.left,
           f.Y(1), f.width - f.right - f.left, f.Y(0) - f.Y(1))
    << Fmt("<text class=\"label\" x=\"%.1f\" y=\"%.1f\" text-anchor=\"middle\">%s (log "
           "scale)</text>",
           (f.left + f.width - f.right) / 2, f.height - 14, HtmlEscape(size_label).c_str())
    << Fmt("<text class=\"label\" transform=\"translate(18 %.1f) rotate(-90)\" "
           "text-anchor=\"middle\">probability of detection</text>",
           (f.Y(0) + f.Y(1)) / 2);
  // Points: hits at 1, misses at 0, spread a little vertically so that
  // points of one size stay apart (a fixed pattern: the page is deterministic).
  for (size_t i = 0; i < section.data.size(); ++i) {
    const auto& h = section.data[i];
    const double jitter = 0.012 * static_cast<double>(static_cast<int>(i % 5) - 2);
    s << Fmt(
        "<circle class=\"%s\" cx=\"%.1f\" cy=\"%.1f\" r=\"3.5\"><title>%g: %s</title></circle>",
        h.hit ? "hit" : "miss", f.X(h.size), f.Y((h.hit ? 1.0 : 0.0) - jitter), h.size,
        h.hit ? "hit" : "miss");
  }
  if (fit.ok()) {
    std::string curve, bound;
    const int steps = 80;
    for (int k = 0; k <= steps; ++k) {
      const double a = std::pow(10.0, f.lx0 + (f.lx1 - f.lx0) * k / steps);
      curve += Fmt("%.1f,%.1f ", f.X(a), f.Y(metrics::PodAt(fit, a)));
      const double b = metrics::PodLowerBoundAt(section.data, fit, a);
      if (std::isfinite(b)) bound += Fmt("%.1f,%.1f ", f.X(a), f.Y(b));
    }
    s << "<polyline class=\"curve\" points=\"" << curve << "\"/>";
    s << "<polyline class=\"bound\" points=\"" << bound << "\"/>";
    const std::pair<const char*, double> marks[] = {
        {"a50", fit.a50}, {"a90", fit.a90}, {"a90/95", fit.a90_95}};
    int row = 0;
    for (const auto& [name, v] : marks) {
      if (!std::isfinite(v)) continue;
      const double level = std::string(name) == "a50" ? 0.5 : 0.9;
      s << Fmt("<line class=\"mark\" x1=\"%.1f\" y1=\"%.1f\" x2=\"%.1f\" y2=\"%.1f\"/>", f.X(v),
               f.Y(0), f.X(v), f.Y(level))
        << Fmt("<text class=\"mark-label\" x=\"%.1f\" y=\"%.1f\">%s = %s</text>", f.X(v) + 4,
               f.Y(0.1 + 0.07 * row), name, Value(v).c_str());
      ++row;
    }
  } else {
    s << Fmt(
        "<text class=\"empty\" x=\"%.1f\" y=\"%.1f\" text-anchor=\"middle\">no curve: "
        "%s</text>",
        (f.left + f.width - f.right) / 2, f.Y(0.5), metrics::PodStatusName(fit.status));
  }
  std::string id = "pod-";
  for (const char c : section.type) id += std::isalnum(static_cast<unsigned char>(c)) ? c : '_';
  return Fmt("<svg id=\"%s\" class=\"chart\" xmlns=\"http://www.w3.org/2000/svg\" "
             "viewBox=\"0 0 %.0f %.0f\" width=\"%.0f\" height=\"%.0f\" role=\"img\">",
             id.c_str(), f.width, f.height, f.width, f.height) +
         "<title>POD of " + HtmlEscape(section.type) + "</title>" + s.str() + "</svg>";
}

std::string RenderPodReportHtml(const PodReportInput& input) {
  const std::string unit = input.size_unit.empty() ? "" : " (" + input.size_unit + ")";
  std::ostringstream s;
  s << "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"/>"
    << "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\"/>"
    << "<title>" << HtmlEscape(input.title) << "</title><style>" << ReportStyle() << kPodStyle
    << "</style></head><body><header><h1 id=\"title\">" << HtmlEscape(input.title)
    << "</h1><p>flawforge " << FLAWFORGE_VERSION
    << " · probability of detection from hit/miss data (MIL-HDBK-1823A): a defect is a hit "
       "when its image's score ≥ the model's threshold</p></header><main>";
  if (!input.warnings.empty()) {
    s << "<section id=\"warnings\" class=\"warning\"><h2>Warning</h2>";
    for (const auto& w : input.warnings) {
      s << "<p class=\"warning-text\">" << HtmlEscape(w) << "</p>";
    }
    s << "</section>";
  }
  s << "<section id=\"summary\"><h2>Summary per defect type</h2><p class=\"note\">POD(a) = "
       "F((ln a − μ) / σ); a90/95: the size found with probability 0.9 at 95 % confidence "
       "(one-sided upper bound on a90 by the likelihood ratio). Sizes: "
    << HtmlEscape(input.size_name + unit)
    << ".</p><table><tr><th>type</th><th>status</th><th>points</th><th>hits</th>"
       "<th>a50</th><th>a90</th><th>a90/95</th><th>μ</th><th>σ</th></tr>";
  for (const auto& sec : input.sections) {
    const auto& f = sec.fit;
    s << "<tr><td>" << HtmlEscape(sec.type) << "</td><td"
      << (f.ok() && f.a90_bounded ? ">" : " class=\"status-bad\">")
      << metrics::PodStatusName(f.status) << (f.ok() && !f.a90_bounded ? " (unbounded)" : "")
      << "</td><td class=\"num\">" << f.points << "</td><td class=\"num\">" << f.hits
      << "</td><td class=\"num\">" << Value(f.a50) << "</td><td class=\"num\">" << Value(f.a90)
      << "</td><td class=\"num\">" << Value(f.a90_95) << (f.a90_95_extrapolated ? " *" : "")
      << "</td><td class=\"num\">" << Value(f.mu) << "</td><td class=\"num\">" << Value(f.sigma)
      << "</td></tr>";
  }
  s << "</table><p class=\"note\">* beyond the largest size tested (an extrapolation).</p>"
    << "</section>";
  for (const auto& sec : input.sections) {
    s << "<section class=\"pod-type\" id=\"type-" << HtmlEscape(sec.type) << "\"><h2>"
      << HtmlEscape(sec.type) << "</h2>";
    if (!sec.fit.message.empty()) {
      s << "<p class=\"note status-bad\">" << HtmlEscape(sec.fit.message) << "</p>";
    }
    s << "<p class=\"note\">Dots: hits (top) and misses (bottom). Line: the fitted POD ("
      << metrics::PodLinkName(sec.fit.link) << " link). Dashed: its lower "
      << Value(100.0 * sec.fit.confidence) << " % bound.</p>"
      << PodChartSvg(sec, input.size_name + unit) << "</section>";
  }
  s << "<section id=\"provenance\"><h2>Provenance</h2><table>";
  for (const auto& [k, v] : input.provenance) {
    s << "<tr><th>" << HtmlEscape(k) << "</th><td>" << HtmlEscape(v) << "</td></tr>";
  }
  s << "</table></section></main><footer>flawforge " << FLAWFORGE_VERSION
    << "</footer></body></html>\n";
  return s.str();
}

void WritePodReportHtml(const PodReportInput& input, const std::string& path) {
  WriteFileAtomic(path, RenderPodReportHtml(input));
}

}  // namespace flawforge::report
