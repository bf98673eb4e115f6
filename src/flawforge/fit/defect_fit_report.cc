#include "flawforge/fit/defect_fit_report.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <sstream>

#include "flawforge/report/report.h"
#include "flawforge/util/error.h"

namespace flawforge::fit {
namespace {

using report::HtmlEscape;

std::string Num(double v) {
  if (!std::isfinite(v)) return "–";
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.3g", v);
  return buf;
}

std::vector<double> Column(const std::vector<std::vector<double>>& rows, size_t j) {
  std::vector<double> v;
  for (const auto& r : rows) {
    if (j < r.size() && std::isfinite(r[j])) v.push_back(r[j]);
  }
  std::sort(v.begin(), v.end());
  return v;
}

double Quantile(const std::vector<double>& sorted, double q) {
  if (sorted.empty()) return std::nan("");
  const double pos = q * static_cast<double>(sorted.size() - 1);
  const auto i = static_cast<size_t>(pos);
  const size_t k = std::min(i + 1, sorted.size() - 1);
  return sorted[i] + (pos - static_cast<double>(i)) * (sorted[k] - sorted[i]);
}

// "median [q25, q75]".
std::string Summary(const std::vector<double>& sorted) {
  if (sorted.empty()) return "–";
  return Num(Quantile(sorted, 0.5)) + " [" + Num(Quantile(sorted, 0.25)) + ", " +
         Num(Quantile(sorted, 0.75)) + "]";
}

// Three step histograms (real, before, after) on one axis, log-scaled for
// positive statistics that span decades.
std::string Histogram(const std::string& name, const std::vector<double>& real,
                      const std::vector<double>& before, const std::vector<double>& after) {
  constexpr int kW = 220, kH = 70, kBins = 16;
  std::vector<double> all = real;
  all.insert(all.end(), before.begin(), before.end());
  all.insert(all.end(), after.begin(), after.end());
  if (all.empty()) return "";
  const bool log = all.front() > 0 && Quantile(all, 1.0) / std::max(all.front(), 1e-12) > 20;
  auto tr = [log](double v) { return log ? std::log10(std::max(v, 1e-12)) : v; };
  double lo = tr(Quantile(all, 0.0)), hi = tr(Quantile(all, 1.0));
  if (hi - lo < 1e-9) {
    lo -= 0.5;
    hi += 0.5;
  }
  auto hist = [&](const std::vector<double>& v) {
    std::vector<double> h(kBins, 0.0);
    for (double x : v) {
      const int b = std::clamp(static_cast<int>((tr(x) - lo) / (hi - lo) * kBins), 0, kBins - 1);
      h[static_cast<size_t>(b)] += 1.0 / static_cast<double>(v.size());
    }
    return h;
  };
  const std::vector<std::vector<double>> hs = {hist(real), hist(before), hist(after)};
  double top = 1e-9;
  for (const auto& h : hs) top = std::max(top, *std::max_element(h.begin(), h.end()));
  const char* colours[] = {"#222", "#c33", "#27c"};
  std::ostringstream s;
  s << "<figure class=\"hist\"><svg width=\"" << kW << "\" height=\"" << kH + 14
    << "\" viewBox=\"0 0 " << kW << " " << kH + 14 << "\">";
  for (size_t k = 0; k < hs.size(); ++k) {
    if ((k == 0 ? real : k == 1 ? before : after).empty()) continue;
    s << "<polyline fill=\"none\" stroke=\"" << colours[k] << "\" stroke-width=\""
      << (k == 0 ? 2 : 1.5) << "\" points=\"";
    for (int b = 0; b < kBins; ++b) {
      const double y = kH - hs[k][static_cast<size_t>(b)] / top * (kH - 4);
      s << b * kW / kBins << "," << y << " " << (b + 1) * kW / kBins << "," << y << " ";
    }
    s << "\"/>";
  }
  s << "<text x=\"0\" y=\"" << kH + 12 << "\" font-size=\"10\">"
    << Num(log ? std::pow(10.0, lo) : lo) << "</text><text x=\"" << kW << "\" y=\"" << kH + 12
    << "\" font-size=\"10\" text-anchor=\"end\">" << Num(log ? std::pow(10.0, hi) : hi)
    << "</text></svg><figcaption>" << HtmlEscape(name) << (log ? " (log)" : "")
    << "</figcaption></figure>";
  return s.str();
}

std::string Crops(const std::vector<cv::Mat>& crops, const char* label) {
  std::ostringstream s;
  s << "<div class=\"crops\"><span class=\"label\">" << label << "</span>";
  if (crops.empty()) s << "<em>none</em>";
  for (const cv::Mat& c : crops) {
    s << "<img alt=\"" << label << " crop\" src=\"" << report::PngDataUri(c) << "\">";
  }
  s << "</div>";
  return s.str();
}

}  // namespace

std::string RenderFitReportHtml(const FitReportInput& in) {
  FF_CHECK(in.result != nullptr);
  const FitDefectsResult& r = *in.result;
  std::ostringstream h;
  h << "<!DOCTYPE html><html><head><meta charset=\"utf-8\"><title>fit-defects: "
    << HtmlEscape(in.recipe_name) << "</title><style>" << report::ReportStyle()
    << ".crops img{width:96px;height:96px;margin:2px;image-rendering:pixelated}"
       ".crops{margin:4px 0}.label{display:inline-block;width:9em;font-weight:bold;"
       "vertical-align:top}.hist{display:inline-block;margin:4px 10px 4px 0}"
       ".hist figcaption{font-size:11px}.warn{color:#a40}.key span{padding:0 6px}"
       "</style></head><body>";
  h << "<h1>fit-defects: " << HtmlEscape(in.recipe_name) << " to " << HtmlEscape(in.real_name)
    << "</h1>";
  h << "<p>Distance between the real and synthetic defect statistics (sum over types of the "
       "weighted, spread-normalised 1-D Wasserstein distances; 0 = the same distributions): "
    << "<b>" << Num(r.distance_before) << "</b> before, <b>" << Num(r.distance_after)
    << "</b> after (" << r.evaluations << " evaluations, " << Num(r.seconds) << " s).</p>";
  if (!r.unmodelled.empty()) {
    h << "<p class=\"warn\" id=\"unmodelled\">Real types no defect type models (left out of the "
         "fit and of the type mix): ";
    for (size_t i = 0; i < r.unmodelled.size(); ++i) {
      h << (i ? ", " : "") << "<b>" << HtmlEscape(r.unmodelled[i]) << "</b>";
    }
    h << ". Map them with <code>--map REAL=TYPE</code> once a type models them.</p>";
  }
  h << "<p class=\"key\">Histograms: <span style=\"color:#222\">━ real</span>"
       "<span style=\"color:#c33\">━ synthetic before</span>"
       "<span style=\"color:#27c\">━ synthetic after</span></p>";
  const auto& names = metrics::DefectStatNames();
  for (size_t t = 0; t < r.types.size(); ++t) {
    const TypeComparison& c = r.types[t];
    h << "<section class=\"type\"><h2>" << HtmlEscape(c.real_type) << " → "
      << HtmlEscape(c.model_type) << " (surface.defects[" << c.entry << "])</h2>";
    h << "<p>" << c.num_photos << " real photos (" << Num(100 * c.share) << " % of the real "
      << "defects), " << c.real.size() << " real regions; distance " << Num(c.distance_before)
      << " → <b>" << Num(c.distance_after) << "</b></p>";
    if (t < in.real_crops.size()) h << Crops(in.real_crops[t], "real");
    if (t < in.before_crops.size()) h << Crops(in.before_crops[t], "before");
    if (t < in.after_crops.size()) h << Crops(in.after_crops[t], "after");
    h << "<div>";
    for (const std::string& name : r.objective_stats) {
      const auto j =
          static_cast<size_t>(std::find(names.begin(), names.end(), name) - names.begin());
      h << Histogram(name, Column(c.real, j), Column(c.before, j), Column(c.after, j));
    }
    h << "</div><table><tr><th>statistic</th><th>real: median [IQR]</th><th>before</th>"
         "<th>after</th><th>distance before → after</th></tr>";
    for (size_t j = 0; j < names.size(); ++j) {
      const auto o = std::find(r.objective_stats.begin(), r.objective_stats.end(), names[j]);
      std::string dist = "(not in the objective)";
      if (o != r.objective_stats.end()) {
        const auto k = static_cast<size_t>(o - r.objective_stats.begin());
        if (k < c.stat_distance_before.size() && k < c.stat_distance_after.size()) {
          dist = Num(c.stat_distance_before[k]) + " → " + Num(c.stat_distance_after[k]);
        }
      }
      h << "<tr><td>" << HtmlEscape(names[j]) << "</td><td>" << Summary(Column(c.real, j))
        << "</td><td>" << Summary(Column(c.before, j)) << "</td><td>" << Summary(Column(c.after, j))
        << "</td><td>" << dist << "</td></tr>";
    }
    h << "</table></section>";
  }
  h << "<h2>Fitted values</h2><table id=\"fitted\"><tr><th>key</th><th>before</th>"
       "<th>after</th><th>fitted to</th></tr>";
  for (const FittedValue& f : r.fitted) {
    h << "<tr><td><code>" << HtmlEscape(f.key) << "</code></td><td><code>" << HtmlEscape(f.before)
      << "</code></td><td><code>" << HtmlEscape(f.after) << "</code></td><td>" << HtmlEscape(f.why)
      << "</td></tr>";
  }
  h << "</table></body></html>\n";
  return h.str();
}

}  // namespace flawforge::fit
