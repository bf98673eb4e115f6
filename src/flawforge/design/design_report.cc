#include "flawforge/design/design_report.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

#include "flawforge/report/defect_crops.h"
#include "flawforge/report/report.h"

namespace flawforge::design {
namespace {

using report::HtmlEscape;

std::string Num(double v, const char* format = "%.3g") {
  if (std::isnan(v)) return "–";
  char buf[32];
  std::snprintf(buf, sizeof(buf), format, v);
  return buf;
}

// A point of a scatter chart.
struct Point {
  double x = 0.0, y = 0.0;
  // Drawn larger, in the accent colour.
  bool highlight = false;
};

// An inline SVG scatter chart; `x_labels` (if any) name the integer x
// positions of a categorical axis; `baseline` (if finite) is a dashed line.
std::string ScatterSvg(const std::vector<Point>& points, const std::string& x_title,
                       const std::string& y_title, const std::vector<std::string>& x_labels,
                       double baseline) {
  constexpr double kW = 360, kH = 220, kL = 48, kR = 12, kT = 12, kB = 40;
  double x0 = 0, x1 = 1, y0 = 0, y1 = 1;
  if (!points.empty()) {
    x0 = x1 = points[0].x;
    y1 = points[0].y;
    for (const Point& p : points) {
      x0 = std::min(x0, p.x);
      x1 = std::max(x1, p.x);
      y1 = std::max(y1, p.y);
    }
  }
  if (std::isfinite(baseline)) y1 = std::max(y1, baseline);
  if (!x_labels.empty()) {
    x0 = 0;
    x1 = static_cast<double>(x_labels.size() - 1);
  }
  if (x1 <= x0) {
    x0 -= 0.5;
    x1 += 0.5;
  }
  x0 -= 0.05 * (x1 - x0);
  x1 += 0.05 * (x1 - x0);
  y1 = y1 > 0 ? y1 * 1.08 : 1.0;
  const auto sx = [&](double x) { return kL + (x - x0) / (x1 - x0) * (kW - kL - kR); };
  const auto sy = [&](double y) { return kH - kB - (y - y0) / (y1 - y0) * (kH - kT - kB); };
  std::string s = "<svg xmlns='http://www.w3.org/2000/svg' width='" + Num(kW, "%.0f") +
                  "' height='" + Num(kH, "%.0f") + "' font-size='11'>";
  s += "<rect x='" + Num(kL, "%.0f") + "' y='" + Num(kT, "%.0f") + "' width='" +
       Num(kW - kL - kR, "%.0f") + "' height='" + Num(kH - kT - kB, "%.0f") +
       "' fill='#fafafa' stroke='#999'/>";
  for (int i = 0; i <= 4; ++i) {
    const double y = y0 + (y1 - y0) * i / 4.0;
    s += "<text x='" + Num(kL - 4, "%.1f") + "' y='" + Num(sy(y) + 4, "%.1f") +
         "' text-anchor='end'>" + Num(y) + "</text>";
  }
  if (x_labels.empty()) {
    for (int i = 0; i <= 4; ++i) {
      const double x = x0 + (x1 - x0) * i / 4.0;
      s += "<text x='" + Num(sx(x), "%.1f") + "' y='" + Num(kH - kB + 14, "%.1f") +
           "' text-anchor='middle'>" + Num(x) + "</text>";
    }
  } else {
    for (size_t i = 0; i < x_labels.size(); ++i) {
      s += "<text x='" + Num(sx(static_cast<double>(i)), "%.1f") + "' y='" +
           Num(kH - kB + 14, "%.1f") + "' text-anchor='middle'>" + HtmlEscape(x_labels[i]) +
           "</text>";
    }
  }
  if (std::isfinite(baseline)) {
    s += "<line x1='" + Num(kL, "%.1f") + "' x2='" + Num(kW - kR, "%.1f") + "' y1='" +
         Num(sy(baseline), "%.1f") + "' y2='" + Num(sy(baseline), "%.1f") +
         "' stroke='#888' stroke-dasharray='4 3'><title>baseline</title></line>";
  }
  for (const Point& p : points) {
    s += "<circle cx='" + Num(sx(p.x), "%.1f") + "' cy='" + Num(sy(p.y), "%.1f") + "' r='" +
         (p.highlight ? "5' fill='#d9480f'" : "3' fill='#1c7ed6' fill-opacity='0.6'") + "/>";
  }
  s += "<text x='" + Num((kL + kW - kR) / 2, "%.1f") + "' y='" + Num(kH - 6, "%.1f") +
       "' text-anchor='middle'>" + HtmlEscape(x_title) + "</text>";
  s += "<text transform='translate(12," + Num((kT + kH - kB) / 2, "%.1f") +
       ") rotate(-90)' text-anchor='middle'>" + HtmlEscape(y_title) + "</text></svg>";
  return s;
}

std::string ImageTag(const cv::Mat& image, const cv::Mat& mask, int side,
                     const std::string& title) {
  if (image.empty()) return "<p>(no image)</p>";
  const cv::Mat thumb = report::OutlinedThumbnail(
      image, mask.empty() ? std::vector<cv::Mat>{} : std::vector<cv::Mat>{mask},
      {cv::Scalar(0, 200, 255)}, side);
  return "<figure style='display:inline-block;margin:4px'><img src='" + report::PngDataUri(thumb) +
         "' alt='" + HtmlEscape(title) + "'><figcaption>" + HtmlEscape(title) +
         "</figcaption></figure>";
}

std::string RigText(const DesignSpace& space, const DesignRow& row) {
  if (row.rig.empty()) return "the scene's own rig";
  std::string s;
  for (size_t i = 0; i < row.rig.size(); ++i) {
    if (!s.empty()) s += ", ";
    s += space.parameters[i].name + " = " + space.parameters[i].Format(row.rig[i]);
  }
  return s;
}

std::string ImagesSection(const std::string& name, const RigImages& images,
                          const std::string& processing) {
  std::string s = "<h3>" + HtmlEscape(name) + "</h3><div>";
  s += ImageTag(images.map, images.defect_mask, 256,
                processing == "raw" ? "best capture" : processing + " map");
  for (size_t k = 0; k < images.captures.size(); ++k) {
    s += ImageTag(images.captures[k], images.defect_mask, 128, "capture " + std::to_string(k));
  }
  return s + "</div>";
}

}  // namespace

std::string DesignReportHtml(const DesignReportInput& in) {
  const DesignSpace& space = *in.space;
  const std::vector<DesignRow>& rows = *in.rows;
  const DesignRow& base = rows[0];
  const DesignRow& best = rows[in.best];
  std::string h = "<!DOCTYPE html><html><head><meta charset='utf-8'><title>design-optics: " +
                  HtmlEscape(in.scene_path) + "</title><style>" + report::ReportStyle() +
                  "</style></head><body>";
  h += "<h1>Optical-system design: " + HtmlEscape(in.scene_path) + "</h1>";
  h += "<p>" + std::to_string(rows.size() - 1) + " rig(s) searched (" + HtmlEscape(space.search) +
       "), " + std::to_string(space.samples) + " defect sample(s) each, processing <b>" +
       HtmlEscape(space.processing) + "</b>; a defect is visible at CNR ≥ " +
       Num(space.cnr_threshold) +
       ". CNR = sqrt(max(0, S² − σ²)) / σ, σ² the plane-detrended variance of a ring of intact "
       "surface around the defect, S² the defect's mean square deviation from that plane" +
       (space.processing == "raw" ? " (the best capture of the rig)" : std::string()) + ".</p>";
  h += "<table><tr><th></th><th>rig</th><th>mean CNR</th><th>median CNR</th><th>visible</th>"
       "<th>smallest visible depth, µm</th><th>depth at threshold, µm</th></tr>";
  for (const auto& [label, row] :
       {std::pair<const char*, const DesignRow*>{"best", &best}, {"baseline", &base}}) {
    const RigScore& s = row->score;
    h += std::string("<tr><td>") + label + "</td><td>" + HtmlEscape(RigText(space, *row)) +
         "</td><td>" + Num(s.mean_cnr) + "</td><td>" + Num(s.median_cnr) + "</td><td>" +
         Num(100.0 * s.visible_fraction, "%.0f") + " %</td><td>" + Num(s.min_visible_depth_um) +
         "</td><td>" + Num(s.threshold_depth_um) + "</td></tr>";
  }
  h += "</table>";

  h += "<h2>Score against each parameter</h2><div>";
  for (size_t i = 0; i < space.parameters.size(); ++i) {
    const DesignParameter& p = space.parameters[i];
    std::vector<Point> points;
    for (size_t r = 1; r < rows.size(); ++r) {
      points.push_back({rows[r].rig[i], rows[r].score.mean_cnr, r == in.best});
    }
    h += ScatterSvg(points, p.name, "mean CNR", p.labels, base.score.mean_cnr);
  }
  h += "</div><h2>CNR against defect depth</h2><div>";
  for (const auto& [label, row] :
       {std::pair<const char*, const DesignRow*>{"best rig", &best}, {"baseline rig", &base}}) {
    std::vector<Point> points;
    for (const DefectScore& d : row->score.defects) points.push_back({d.depth_um, d.cnr, false});
    h += ScatterSvg(points, std::string("depth, µm (") + label + ")", "CNR", {},
                    space.cnr_threshold);
  }
  h += "</div><h2>The same defects (sample 0)</h2>";
  h += ImagesSection("best: " + RigText(space, best), *in.best_images, space.processing);
  h += ImagesSection("baseline: the scene's own rig", *in.baseline_images, space.processing);

  // The ten best rigs.
  std::vector<size_t> order;
  for (size_t r = 1; r < rows.size(); ++r) order.push_back(r);
  std::stable_sort(order.begin(), order.end(), [&](size_t a, size_t b) {
    return rows[a].score.mean_cnr > rows[b].score.mean_cnr;
  });
  h += "<h2>Best rigs</h2><table><tr><th>rig</th>";
  for (const DesignParameter& p : space.parameters) h += "<th>" + HtmlEscape(p.name) + "</th>";
  h += "<th>mean CNR</th><th>visible</th><th>smallest visible depth, µm</th></tr>";
  for (size_t k = 0; k < order.size() && k < 10; ++k) {
    const DesignRow& r = rows[order[k]];
    h += "<tr><td>" + std::to_string(order[k]) + "</td>";
    for (size_t i = 0; i < r.rig.size(); ++i) {
      h += "<td>" + HtmlEscape(space.parameters[i].Format(r.rig[i])) + "</td>";
    }
    h += "<td>" + Num(r.score.mean_cnr) + "</td><td>" +
         Num(100.0 * r.score.visible_fraction, "%.0f") + " %</td><td>" +
         Num(r.score.min_visible_depth_um) + "</td></tr>";
  }
  h += "</table><p>Every rig: designs.csv; every defect: defects.csv; the best rig as a scene: "
       "best.yaml.</p></body></html>\n";
  return h;
}

}  // namespace flawforge::design
