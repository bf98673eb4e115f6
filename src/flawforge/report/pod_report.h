// The POD page of `flawforge pod`: per defect type a chart of the hit/miss
// points, the fitted POD curve, its lower 95 % bound and the sizes a50, a90
// and a90/95 marked, with a table of the figures; self-contained (inline SVG).
#pragma once

#include <string>
#include <utility>
#include <vector>

#include "flawforge/metrics/pod.h"

namespace flawforge::report {

// One defect type's section.
struct PodSection {
  std::string type;
  std::vector<metrics::HitMiss> data;
  metrics::PodFit fit;
};

struct PodReportInput {
  std::string title;
  // The size measure and its unit, for the axis ("max depth", "µm").
  std::string size_name, size_unit;
  std::vector<std::pair<std::string, std::string>> provenance;
  std::vector<std::string> warnings;
  std::vector<PodSection> sections;
};

// The chart of one section as `<svg id="pod-TYPE">`: x = size on a log
// axis, y = POD; hits at 1 and misses at 0 (class hit / miss), the fit
// (class curve), the bound (class bound) and the marked sizes (class mark).
std::string PodChartSvg(const PodSection& section, const std::string& size_label);

// The page as a string, and written atomically to `path` (flawforge::Error on failure).
std::string RenderPodReportHtml(const PodReportInput& input);
void WritePodReportHtml(const PodReportInput& input, const std::string& path);

}  // namespace flawforge::report
