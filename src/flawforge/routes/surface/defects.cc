#include "flawforge/routes/surface/defects.h"

#include <algorithm>
#include <cmath>
#include <opencv2/imgproc.hpp>

#include "flawforge/util/error.h"
#include "flawforge/util/registry.h"

namespace flawforge::surface {
namespace {

Registry<DefectFactory>& DefectModels() {
  static Registry<DefectFactory> registry("defect type");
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

bool RegisterDefectModel(const std::string& type, DefectFactory factory,
                         const RegistrationSite& where) {
  return DefectModels().Add(type, std::move(factory), where);
}

std::vector<std::string> DefectModelNames() { return DefectModels().Names(); }

DefectEntry ParseDefectEntry(const recipe::Dict& dict) {
  DefectEntry e;
  e.type = dict.RequireString("type");
  const DefectFactory* factory = DefectModels().Find(e.type);
  if (factory == nullptr) {
    const Error unknown = DefectModels().UnknownName(e.type);
    dict.Fail("type", unknown.what_text(), unknown.fix());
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
  e.model = (*factory)(dict);
  // The type the records say: `name` where the model is generic (an exemplar of real
  // blowholes is a "blowhole"), else the model's type.
  e.type = dict.GetString("name", e.type);
  if (e.type.empty()) dict.Fail("name", "an empty defect name", "name the type, e.g. blowhole");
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

cv::Mat PartInWindow(const DefectContext& ctx, const cv::Rect& window) {
  FF_CHECK(!ctx.image_size.empty());
  cv::Mat part = cv::Mat::zeros(window.size(), CV_8UC1);
  const cv::Rect inside = window & cv::Rect(cv::Point(0, 0), ctx.image_size);
  if (inside.empty()) return part;
  if (ctx.foreground != nullptr) {
    FF_CHECK(ctx.foreground->type() == CV_8UC1 && ctx.foreground->size() == ctx.image_size);
    (*ctx.foreground)(inside).copyTo(part(inside - window.tl()));
  } else {
    part(inside - window.tl()).setTo(255);
  }
  return part;
}

cv::Mat RemovableInWindow(const DefectContext& ctx, const cv::Rect& window) {
  cv::Mat part = PartInWindow(ctx, window);
  if (ctx.foreground == nullptr) return part;
  cv::dilate(part, part, cv::getStructuringElement(cv::MORPH_RECT, cv::Size(3, 3)), {-1, -1}, 2);
  // Beyond the image nothing is removed (and nothing shows).
  const cv::Rect inside = window & cv::Rect(cv::Point(0, 0), ctx.image_size);
  cv::Mat keep = cv::Mat::zeros(window.size(), CV_8UC1);
  if (!inside.empty()) keep(inside - window.tl()).setTo(255);
  return part & keep;
}

cv::Mat EdgePolygonCoverage(const DefectContext& ctx, double half_along_px, double half_across_px,
                            double tilt_deg, int vertices, double roughness, double blur_px,
                            Rng& rng, DefectInstance* inst) {
  const double reach =
      (1.0 + roughness) * 1.3 * std::max(half_along_px, half_across_px) + blur_px * 3;
  cv::Point2d c;
  inst->window = WindowAround(ctx.center_px, reach, reach, &c);
  const double t = tilt_deg * M_PI / 180.0;
  const cv::Point2d n = ctx.outward;
  const cv::Point2d rotated(n.x * std::cos(t) - n.y * std::sin(t),
                            n.x * std::sin(t) + n.y * std::cos(t));
  const cv::Point2d along(-rotated.y, rotated.x);
  cv::Mat coverage = RoughPolygonCoverage(inst->window.size(), c, along, half_along_px,
                                          half_across_px, vertices, roughness, rng);
  if (blur_px > 0) cv::GaussianBlur(coverage, coverage, cv::Size(), blur_px);
  return coverage;
}

cv::Mat RoughPolygonCoverage(cv::Size size, cv::Point2d center, cv::Point2d along,
                             double half_along_px, double half_across_px, int vertices,
                             double roughness, Rng& rng) {
  FF_CHECK(vertices >= 3);
  const cv::Point2d across(-along.y, along.x);
  std::vector<cv::Point2d> poly;
  for (int k = 0; k < vertices; ++k) {
    const double theta = 2.0 * M_PI * (k + rng.Uniform(-0.3, 0.3)) / vertices;
    const double rho = std::max(0.2, 1.0 + roughness * rng.Uniform(-1.0, 1.0));
    poly.push_back(center + along * (half_along_px * rho * std::cos(theta)) +
                   across * (half_across_px * rho * std::sin(theta)));
  }
  // Two rounds of midpoint displacement: a fractured edge is faceted at every scale.
  for (int round = 0; round < 2; ++round) {
    std::vector<cv::Point2d> finer;
    for (size_t i = 0; i < poly.size(); ++i) {
      const cv::Point2d a = poly[i], b = poly[(i + 1) % poly.size()];
      const cv::Point2d d = b - a;
      const cv::Point2d normal(-d.y, d.x);  // length |d|
      finer.push_back(a);
      finer.push_back(0.5 * (a + b) + normal * (0.3 * roughness * rng.Uniform(-1.0, 1.0)));
    }
    poly = std::move(finer);
  }
  // Area coverage from a 4 × 4 supersampled raster. fillPoly puts integer
  // coordinates at pixel centres, ours are at +0.5: hence the -0.5 (fine pixels).
  constexpr int kSuper = 4;
  constexpr int kShift = 4;  // fraction bits of fillPoly's fixed-point vertices
  std::vector<cv::Point> fixed;
  fixed.reserve(poly.size());
  for (const auto& p : poly) {
    fixed.emplace_back(static_cast<int>(std::lround((p.x * kSuper - 0.5) * (1 << kShift))),
                       static_cast<int>(std::lround((p.y * kSuper - 0.5) * (1 << kShift))));
  }
  cv::Mat fine = cv::Mat::zeros(size.height * kSuper, size.width * kSuper, CV_8UC1);
  const std::vector<std::vector<cv::Point>> polys = {fixed};
  cv::fillPoly(fine, polys, cv::Scalar(255), cv::LINE_8, kShift);
  cv::Mat coverage;
  fine.convertTo(fine, CV_32FC1, 1.0 / 255.0);
  cv::resize(fine, coverage, size, 0, 0, cv::INTER_AREA);
  return coverage;
}

cv::Mat BackgroundFill(const DefectContext& ctx, const cv::Rect& window, double reach_px,
                       double level, double noise, Rng& rng) {
  FF_CHECK(ctx.image != nullptr);
  const int channels = ctx.image->channels();
  cv::Scalar mean = cv::Scalar::all(level), spread = cv::Scalar::all(level * noise);
  if (ctx.foreground != nullptr) {
    const int r = static_cast<int>(std::ceil(reach_px));
    const cv::Rect near =
        cv::Rect(window.x - r, window.y - r, window.width + 2 * r, window.height + 2 * r) &
        cv::Rect(cv::Point(0, 0), ctx.image_size);
    if (!near.empty()) {
      const cv::Mat background = (*ctx.foreground)(near) == 0;
      // A handful of background pixels is an edge artefact of the foreground
      // mask, not a background to copy.
      if (cv::countNonZero(background) >= 16) {
        cv::meanStdDev((*ctx.image)(near), mean, spread, background);
      }
    }
  }
  cv::Mat fill(window.size(), ctx.image->type());
  for (int y = 0; y < fill.rows; ++y) {
    float* row = fill.ptr<float>(y);
    for (int x = 0; x < fill.cols; ++x) {
      const double n = rng.Normal();
      for (int c = 0; c < channels; ++c) {
        row[x * channels + c] = static_cast<float>(std::clamp(mean[c] + spread[c] * n, 0.0, 1.0));
      }
    }
  }
  return fill;
}

DefectInstance DefectModel::DrawDecoy(const DefectContext& /*ctx*/, Rng& /*rng*/) const {
  FF_CHECK_MSG(false, "this defect type draws no decoys");
  return {};
}

void DropFaint(cv::Mat& coverage) {
  FF_CHECK(coverage.type() == CV_32FC1);
  for (int y = 0; y < coverage.rows; ++y) {
    float* row = coverage.ptr<float>(y);
    for (int x = 0; x < coverage.cols; ++x) {
      if (!(row[x] >= 1.0f / 512.0f)) row[x] = 0.0f;
    }
  }
}

}  // namespace flawforge::surface
