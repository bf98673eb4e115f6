#include "flawforge/surface/defects.h"

#include <algorithm>
#include <cmath>
#include <map>

#include "flawforge/util/error.h"
#include "flawforge/util/strings.h"

namespace flawforge::surface {
namespace {

std::map<std::string, DefectFactory>& Registry() {
  static std::map<std::string, DefectFactory> registry;
  return registry;
}

}  // namespace

void TintOptions::Check() const {
  FF_CHECK_OPTION(color_bgr.size() == 3, "color_bgr", "give three values [b, g, r] in 0..1");
  for (double c : color_bgr) {
    FF_CHECK_OPTION(c >= 0 && c <= 1, "color_bgr", "give linear colour values in 0..1");
  }
  FF_CHECK_OPTION(strength >= 0 && strength <= 1, "strength", "use a blend weight in 0..1");
  FF_CHECK_OPTION(noise_scale_mm > 0, "noise_scale_mm", "use a cell size in mm, e.g. 0.4");
  FF_CHECK_OPTION(noise_amount >= 0 && noise_amount <= 1, "noise_amount", "use 0..1");
}

std::optional<TintOptions> ParseTint(const recipe::Dict& dict, const std::string& key) {
  if (!dict.Has(key)) return std::nullopt;
  const recipe::Dict t = dict.Child(key);
  TintOptions o;
  o.color_bgr = t.GetDoubles("color_bgr", o.color_bgr);
  o.strength = t.GetDouble("strength", o.strength);
  o.noise_scale_mm = t.GetDouble("noise_scale_mm", o.noise_scale_mm);
  o.noise_amount = t.GetDouble("noise_amount", o.noise_amount);
  t.Checked([&] { o.Check(); });
  return o;
}

bool RegisterDefectModel(const std::string& type, DefectFactory factory) {
  Registry()[type] = std::move(factory);
  return true;
}

std::vector<std::string> DefectModelNames() {
  std::vector<std::string> names;
  for (const auto& [name, f] : Registry()) names.push_back(name);
  return names;
}

DefectEntry ParseDefectEntry(const recipe::Dict& dict) {
  DefectEntry e;
  e.type = dict.RequireString("type");
  const auto it = Registry().find(e.type);
  if (it == Registry().end()) {
    const std::string near = NearestWord(e.type, DefectModelNames());
    dict.Fail("type",
              "unknown defect type '" + e.type + "'" +
                  (near.empty() ? "" : " (did you mean '" + near + "'?)"),
              "use one of " + JoinOr(DefectModelNames()));
  }
  e.count = dict.GetDist("count", e.count);
  e.weight = dict.GetDouble("weight", e.weight);
  if (dict.Has("weight") && !(e.weight >= 0.0)) {
    dict.Fail("weight", "weight must be >= 0", "give this entry's share of defective samples");
  }
  dict.Checked([&] {
    recipe::CheckRange(e.count, "count", 0, true, std::numeric_limits<double>::infinity(),
                       "use a count of 0 or more");
  });
  e.model = it->second(dict);
  return e;
}

float CrossSectionDepth(CrossSection section, float t) {
  t = std::clamp(t, 0.0f, 1.0f);
  switch (section) {
    case CrossSection::kV:
      return 1.0f - t;
    case CrossSection::kU:
      return std::sqrt(1.0f - t * t);
    case CrossSection::kCrack:
      // Steep walls: a crack is a narrow slot, nearly as deep at its lips.
      return 1.0f - 0.6f * t * t;
  }
  return 0.0f;
}

void StampStroke(cv::Mat& depth_um, cv::Point2d p0, cv::Point2d p1, float depth0_um,
                 float depth1_um, float half_width0_px, float half_width1_px,
                 CrossSection section) {
  FF_CHECK(depth_um.type() == CV_32FC1);
  const double reach = std::max(half_width0_px, half_width1_px) + 1.0;
  const int x0 = std::max(0, static_cast<int>(std::floor(std::min(p0.x, p1.x) - reach)));
  const int x1 =
      std::min(depth_um.cols - 1, static_cast<int>(std::ceil(std::max(p0.x, p1.x) + reach)));
  const int y0 = std::max(0, static_cast<int>(std::floor(std::min(p0.y, p1.y) - reach)));
  const int y1 =
      std::min(depth_um.rows - 1, static_cast<int>(std::ceil(std::max(p0.y, p1.y) + reach)));
  const cv::Point2d d = p1 - p0;
  const double len2 = d.dot(d);
  for (int y = y0; y <= y1; ++y) {
    float* row = depth_um.ptr<float>(y);
    for (int x = x0; x <= x1; ++x) {
      const cv::Point2d p(x + 0.5 - p0.x, y + 0.5 - p0.y);
      const double t = len2 > 0 ? std::clamp(p.dot(d) / len2, 0.0, 1.0) : 0.0;
      const cv::Point2d q = p - t * d;
      const float dist = static_cast<float>(std::sqrt(q.dot(q)));
      const float tf = static_cast<float>(t);
      const float hw = half_width0_px + tf * (half_width1_px - half_width0_px);
      if (hw <= 0.0f || dist >= hw) continue;
      const float depth =
          (depth0_um + tf * (depth1_um - depth0_um)) * CrossSectionDepth(section, dist / hw);
      row[x] = std::max(row[x], depth);
    }
  }
}

void DropShallow(cv::Mat& depth_um) {
  FF_CHECK(depth_um.type() == CV_32FC1);
  for (int y = 0; y < depth_um.rows; ++y) {
    float* row = depth_um.ptr<float>(y);
    for (int x = 0; x < depth_um.cols; ++x) {
      if (!(row[x] >= kMinDepthUm)) row[x] = 0.0f;
    }
  }
}

cv::Rect WindowAround(cv::Point2d center, double half_extent_x_px, double half_extent_y_px,
                      cv::Point2d* center_in_window) {
  const int x0 = static_cast<int>(std::floor(center.x - half_extent_x_px)) - 2;
  const int y0 = static_cast<int>(std::floor(center.y - half_extent_y_px)) - 2;
  const int x1 = static_cast<int>(std::ceil(center.x + half_extent_x_px)) + 2;
  const int y1 = static_cast<int>(std::ceil(center.y + half_extent_y_px)) + 2;
  if (center_in_window != nullptr) *center_in_window = center - cv::Point2d(x0, y0);
  return cv::Rect(x0, y0, x1 - x0, y1 - y0);
}

}  // namespace flawforge::surface
