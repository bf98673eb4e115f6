#include "flawforge/report/histogram.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <sstream>

#include "flawforge/report/report.h"
#include "flawforge/util/error.h"
#include "flawforge/util/strings.h"

namespace flawforge::report {
namespace {

// The value as binned: itself or its log10; NaN when it is left out.
double Binned(double v, bool log_x) {
  if (!std::isfinite(v)) return std::numeric_limits<double>::quiet_NaN();
  if (!log_x) return v;
  return v > 0 ? std::log10(v) : std::numeric_limits<double>::quiet_NaN();
}

// A tick label: 3 significant digits of the value (10^edge on a log axis).
std::string Tick(double edge, bool log_x) {
  const double v = log_x ? std::pow(10.0, edge) : edge;
  if (v != 0 && (std::fabs(v) >= 1e5 || std::fabs(v) < 1e-3)) return Fmt("%.1e", v);
  if (std::fabs(v) >= 100) return Fmt("%.0f", v);
  return Fmt("%.3g", v);
}

}  // namespace

HistogramBins BinSeries(const std::vector<HistogramSeries>& series, const HistogramSpec& spec) {
  FF_CHECK(spec.bins >= 1);
  HistogramBins out;
  double lo = std::numeric_limits<double>::infinity(), hi = -lo;
  for (const auto& s : series) {
    for (double v : s.values) {
      const double b = Binned(v, spec.log_x);
      if (std::isnan(b)) continue;
      lo = std::min(lo, b);
      hi = std::max(hi, b);
    }
  }
  if (!(lo <= hi)) return out;
  int bins = spec.bins;
  if (hi - lo < 1e-12 * std::max(1.0, std::fabs(lo))) {
    // One distinct value: one bin of width 1 (log: a factor of 10) around it.
    bins = 1;
    lo -= 0.5;
    hi += 0.5;
  }
  out.edges.resize(static_cast<size_t>(bins) + 1);
  for (int i = 0; i <= bins; ++i) out.edges[static_cast<size_t>(i)] = lo + (hi - lo) * i / bins;
  for (const auto& s : series) {
    std::vector<int64_t> counts(static_cast<size_t>(bins), 0);
    for (double v : s.values) {
      const double b = Binned(v, spec.log_x);
      if (std::isnan(b)) continue;
      const int k =
          std::clamp(static_cast<int>(std::floor((b - lo) / (hi - lo) * bins)), 0, bins - 1);
      ++counts[static_cast<size_t>(k)];
    }
    out.counts.push_back(std::move(counts));
  }
  return out;
}

std::string HistogramSvg(const std::vector<HistogramSeries>& series, const HistogramSpec& spec) {
  const HistogramBins h = BinSeries(series, spec);
  const double width = 520, height = 300, left = 56, right = 30, top = 34, bottom = 58;
  const double plot_w = width - left - right, plot_h = height - top - bottom;
  std::ostringstream s;
  s << Fmt("<svg id=\"%s\" class=\"chart histogram\" xmlns=\"http://www.w3.org/2000/svg\" "
           "viewBox=\"0 0 %.0f %.0f\" width=\"%.0f\" height=\"%.0f\" role=\"img\">",
           HtmlEscape(spec.id).c_str(), width, height, width, height)
    << "<title>" << HtmlEscape(spec.title) << "</title>";
  std::vector<int64_t> totals;
  for (const auto& c : h.counts) {
    int64_t t = 0;
    for (int64_t n : c) t += n;
    totals.push_back(t);
  }
  double max_share = 0;
  for (size_t k = 0; k < h.counts.size(); ++k) {
    for (int64_t n : h.counts[k]) {
      if (totals[k] > 0) max_share = std::max(max_share, static_cast<double>(n) / totals[k]);
    }
  }
  // The y axis in shares of each series' total, up to a round step above the highest bar.
  const double y_step = max_share <= 0.25 ? 0.05 : max_share <= 0.5 ? 0.1 : 0.2;
  const int y_ticks = std::max(1, static_cast<int>(std::ceil(max_share / y_step - 1e-9)));
  const double y_max = y_step * y_ticks;
  auto Y = [&](double share) { return top + plot_h * (1.0 - share / y_max); };
  for (int t = 0; t <= y_ticks; ++t) {
    const double v = y_step * t;
    s << Fmt("<line class=\"grid\" x1=\"%.1f\" y1=\"%.1f\" x2=\"%.1f\" y2=\"%.1f\"/>", left, Y(v),
             left + plot_w, Y(v))
      << Fmt("<text class=\"tick\" x=\"%.1f\" y=\"%.1f\" text-anchor=\"end\">%.0f %%</text>",
             left - 6, Y(v) + 4, 100.0 * v);
  }
  if (h.edges.empty()) {
    s << Fmt(
        "<text class=\"empty\" x=\"%.1f\" y=\"%.1f\" text-anchor=\"middle\">no "
        "values</text>",
        left + plot_w / 2, top + plot_h / 2);
  } else {
    const size_t bins = h.edges.size() - 1;
    const double slot = plot_w / static_cast<double>(bins);
    const double bar_w = slot * 0.84 / static_cast<double>(std::max<size_t>(1, h.counts.size()));
    for (size_t b = 0; b < bins; ++b) {
      for (size_t k = 0; k < h.counts.size(); ++k) {
        const int64_t n = h.counts[k][b];
        const double share = totals[k] > 0 ? static_cast<double>(n) / totals[k] : 0.0;
        const double x =
            left + slot * static_cast<double>(b) + slot * 0.08 + bar_w * static_cast<double>(k);
        s << Fmt("<rect class=\"%s\" data-n=\"%lld\" x=\"%.2f\" y=\"%.2f\" width=\"%.2f\" "
                 "height=\"%.2f\">",
                 HtmlEscape(series[k].css_class).c_str(), static_cast<long long>(n), x, Y(share),
                 bar_w, Y(0) - Y(share))
          << "<title>" << HtmlEscape(series[k].name) << ": " << n << " in ["
          << Tick(h.edges[b], spec.log_x) << ", " << Tick(h.edges[b + 1], spec.log_x)
          << ")</title></rect>";
      }
    }
    // Round ticks (as binned values): 1-2-5 steps on a linear axis; on a log
    // axis 1, 2, 5 x 10^k over less than two decades, else the decades.
    const double lo = h.edges.front(), hi = h.edges.back();
    std::vector<double> ticks;
    if (spec.log_x) {
      const bool fine = hi - lo < 2;
      for (int k = static_cast<int>(std::floor(lo)) - 1; k <= static_cast<int>(std::ceil(hi));
           ++k) {
        for (double m : {1.0, 2.0, 5.0}) {
          if (m != 1.0 && !fine) continue;
          const double t = k + std::log10(m);
          if (t >= lo - 1e-9 && t <= hi + 1e-9) ticks.push_back(t);
        }
      }
    } else {
      const double raw = (hi - lo) / 5.0;
      const double decade = std::pow(10.0, std::floor(std::log10(raw)));
      const double step = raw / decade < 1.5   ? decade
                          : raw / decade < 3.5 ? 2 * decade
                                               : 5 * decade;
      for (double v = std::ceil(lo / step - 1e-9) * step; v <= hi + 1e-9 * step; v += step) {
        ticks.push_back(std::fabs(v) < 1e-9 * step ? 0.0 : v);
      }
    }
    for (double v : ticks) {
      const double x = left + plot_w * (v - lo) / (hi - lo);
      s << Fmt("<line class=\"axis-line\" x1=\"%.1f\" y1=\"%.1f\" x2=\"%.1f\" y2=\"%.1f\"/>", x,
               Y(0), x, Y(0) + 4)
        << Fmt("<text class=\"tick\" x=\"%.1f\" y=\"%.1f\" text-anchor=\"middle\">%s</text>", x,
               Y(0) + 17, Tick(v, spec.log_x).c_str());
    }
  }
  s << Fmt("<line class=\"axis-line\" x1=\"%.1f\" y1=\"%.1f\" x2=\"%.1f\" y2=\"%.1f\"/>", left,
           Y(0), left + plot_w, Y(0))
    << Fmt("<text class=\"label\" x=\"%.1f\" y=\"%.1f\" text-anchor=\"middle\">%s</text>",
           left + plot_w / 2, height - 12, HtmlEscape(spec.x_label).c_str())
    << Fmt("<text class=\"label\" transform=\"translate(%.1f %.1f) rotate(-90)\" "
           "text-anchor=\"middle\">share of defects</text>",
           14.0, top + plot_h / 2);
  // Legend: a swatch and "name (N)" per series, top right.
  double lx = left + 8;
  for (size_t k = 0; k < series.size(); ++k) {
    const long long n = k < totals.size() ? static_cast<long long>(totals[k]) : 0;
    const std::string text = series[k].name + " (" + std::to_string(n) + ")";
    s << Fmt("<rect class=\"%s\" x=\"%.1f\" y=\"%.1f\" width=\"12\" height=\"12\"/>",
             HtmlEscape(series[k].css_class).c_str(), lx, 10.0)
      << Fmt("<text class=\"legend\" x=\"%.1f\" y=\"%.1f\">%s</text>", lx + 17, 20.5,
             HtmlEscape(text).c_str());
    lx += 30 + 7.0 * static_cast<double>(text.size());
  }
  s << "</svg>";
  return s.str();
}

}  // namespace flawforge::report
