// Histograms as inline SVG for the self-contained pages (info --html, fit
// reports): one or more series (synthetic, real) over shared bins, drawn side
// by side in each bin as the share of their own count, so that 40 real
// defects and 4000 synthetic ones compare.
#pragma once

#include <string>
#include <vector>

namespace flawforge::report {

// One set of values to count.
struct HistogramSeries {
  // Legend name ("synthetic", "real").
  std::string name;
  // The values; non-finite ones are left out (and not counted).
  std::vector<double> values;
  // CSS class of its bars ("bar" blue, "bar-real" orange; see ReportStyle()).
  std::string css_class = "bar";
};

// How the histogram is binned and labelled.
struct HistogramSpec {
  // SVG element id.
  std::string id;
  // Tooltip title and x-axis label.
  std::string title, x_label;
  // Number of bins over [min, max] of all series' finite values.
  int bins = 20;
  // Bin on log10 of the values (areas that span decades); values <= 0 are left out.
  bool log_x = false;
};

// Bin edges (bins + 1, increasing) and per-series counts.
struct HistogramBins {
  std::vector<double> edges;
  std::vector<std::vector<int64_t>> counts;
};

// Counts `series` over bins shared by all of them. A value on the last edge
// falls in the last bin. With no finite value, edges and counts are empty;
// with a single distinct value, one bin around it.
HistogramBins BinSeries(const std::vector<HistogramSeries>& series, const HistogramSpec& spec);

// The histogram as `<svg id=...>`: bars per bin and series (class
// `css_class`, attribute `data-n` = the count), a legend with each series'
// total, tick labels at the bin edges. "no values" is written when there are none.
std::string HistogramSvg(const std::vector<HistogramSeries>& series, const HistogramSpec& spec);

}  // namespace flawforge::report
