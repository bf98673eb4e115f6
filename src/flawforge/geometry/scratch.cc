// Scratches: an elongated gouge along a curved path, V- or U-shaped across.
#include <cmath>

#include "flawforge/geometry/defects3d.h"
#include "flawforge/util/error.h"

namespace flawforge::geometry {
namespace {

struct ScratchOptions {
  // Cross-section: V (tool tip) or U (rounded).
  recipe::Distribution section = recipe::Distribution::Label("V");
  // Deepest depth along the path, µm.
  recipe::Distribution depth_um = recipe::Distribution::Uniform(20.0, 80.0);
  // Depth at the end of the path relative to its start (depth varies linearly between).
  recipe::Distribution depth_end_ratio = recipe::Distribution::Uniform(0.3, 1.0);
  // Width at the surface, mm.
  recipe::Distribution width_mm = recipe::Distribution::Uniform(0.1, 0.3);
  // Length along the path's chord, mm.
  recipe::Distribution length_mm = recipe::Distribution::Uniform(2.0, 8.0);
  // Bow of the path: the midpoint's offset from the chord, as a fraction of the length.
  recipe::Distribution bow = recipe::Distribution::Uniform(-0.15, 0.15);
  // Direction of the chord in the tangent plane, degrees.
  recipe::Distribution orientation_deg = recipe::Distribution::Uniform(0.0, 180.0);
  // Fraction of the length at each end over which the depth fades in and out.
  double taper = 0.15;

  void Check() const {
    recipe::CheckRange(depth_um, "depth_um", 0, false, 1e4, "use a depth in (0, 10000] µm");
    recipe::CheckRange(depth_end_ratio, "depth_end_ratio", 0, true, 1, "use a ratio in [0, 1]");
    recipe::CheckRange(width_mm, "width_mm", 0, false, 50, "use a width in (0, 50] mm");
    recipe::CheckRange(length_mm, "length_mm", 0, false, 500, "use a length in (0, 500] mm");
    recipe::CheckRange(bow, "bow", -0.5, true, 0.5, "use a bow in [-0.5, 0.5]");
    FF_CHECK_OPTION(taper >= 0 && taper <= 0.5, "taper", "use a fraction in [0, 0.5]");
  }
};

constexpr int kPathSegments = 64;

class ScratchShape : public DefectShape3d {
 public:
  ScratchShape(const LocalFrame& frame, bool v_section, double depth0_um, double depth1_um,
               double width_mm, double length_mm, double bow, double taper)
      : frame_(frame),
        v_(v_section),
        d0_(depth0_um),
        d1_(depth1_um),
        hw_(width_mm / 2),
        taper_(taper) {
    // A quadratic Bézier in the tangent plane; its projection along the normal
    // onto the surface is the scratch (vertices are projected the other way).
    const Eigen::Vector2d p0(-length_mm / 2, 0), p1(0, 2 * bow * length_mm), p2(length_mm / 2, 0);
    path_.resize(kPathSegments + 1);
    s_.resize(kPathSegments + 1, 0.0);
    for (int i = 0; i <= kPathSegments; ++i) {
      const double t = static_cast<double>(i) / kPathSegments;
      path_[i] = (1 - t) * (1 - t) * p0 + 2 * (1 - t) * t * p1 + t * t * p2;
      if (i > 0) s_[i] = s_[i - 1] + (path_[i] - path_[i - 1]).norm();
    }
    reach_ = hw_ + std::abs(bow) * length_mm + length_mm * 0.5;
  }

  double DepthUm(const Vec3d& p, const Vec3d& n) const override {
    const Vec3d l = frame_.ToLocal(p);
    if (!frame_.Faces(l, n, reach_)) return 0.0;
    const Eigen::Vector2d q(l.x(), l.y());
    double best = std::numeric_limits<double>::infinity(), best_s = 0.0;
    for (int i = 0; i < kPathSegments; ++i) {
      const Eigen::Vector2d d = path_[i + 1] - path_[i];
      const double len2 = d.squaredNorm();
      const double t = len2 > 0 ? std::clamp((q - path_[i]).dot(d) / len2, 0.0, 1.0) : 0.0;
      const double dist2 = (q - path_[i] - t * d).squaredNorm();
      if (dist2 < best) {
        best = dist2;
        best_s = s_[i] + t * (s_[i + 1] - s_[i]);
      }
    }
    const double dist = std::sqrt(best);
    if (dist >= hw_) return 0.0;
    const double f = best_s / s_.back();
    double along = d0_ + f * (d1_ - d0_);
    if (taper_ > 0) {
      const double e = std::clamp(std::min(f, 1.0 - f) / taper_, 0.0, 1.0);
      along *= e * e * (3 - 2 * e);  // smoothstep: no step where the gouge starts
    }
    const double t = dist / hw_;
    return along * (v_ ? 1.0 - t : std::sqrt(1.0 - t * t));
  }

  // Balls along the path for refinement.
  void AddFootprint(double sag_mm) {
    const double step = s_.back() / kPathSegments;
    for (const Eigen::Vector2d& p : path_) {
      footprint.push_back(
          {frame_.origin + p.x() * frame_.t + p.y() * frame_.b, hw_ + step + sag_mm});
    }
  }

 private:
  LocalFrame frame_;
  bool v_;
  double d0_, d1_, hw_, taper_;
  double reach_ = 0;
  std::vector<Eigen::Vector2d> path_;
  std::vector<double> s_;
};

class ScratchModel : public Defect3dModel {
 public:
  explicit ScratchModel(ScratchOptions o) : o_(std::move(o)) {}
  std::unique_ptr<DefectShape3d> Draw(const DefectSite& site, Rng& rng) const override {
    const std::string section = o_.section.SampleLabel(rng);
    const double depth_um = o_.depth_um.Sample(rng);
    const double ratio = o_.depth_end_ratio.Sample(rng);
    const double width_mm = o_.width_mm.Sample(rng);
    const double length_mm = o_.length_mm.Sample(rng);
    const double bow = o_.bow.Sample(rng);
    const double orientation_deg = o_.orientation_deg.Sample(rng);
    const LocalFrame frame = site.frame.Rotated(orientation_deg * M_PI / 180.0);
    auto shape = std::make_unique<ScratchShape>(frame, section == "V", depth_um, depth_um * ratio,
                                                width_mm, length_mm, bow, o_.taper);
    // Curved parts leave the tangent plane; a little slack keeps the balls on the surface.
    shape->AddFootprint(0.05 * length_mm);
    shape->center = frame.origin;
    shape->params = {{"section", section},
                     {"depth_um", depth_um},
                     {"depth_end_ratio", ratio},
                     {"width_mm", width_mm},
                     {"length_mm", length_mm},
                     {"bow", bow},
                     {"orientation_deg", orientation_deg}};
    return shape;
  }

 private:
  ScratchOptions o_;
};

std::unique_ptr<Defect3dModel> MakeScratchModel(const recipe::Dict& dict) {
  ScratchOptions o;
  o.section = dict.GetLabelDist("section", "V", {"V", "U"});
  o.depth_um = dict.GetDist("depth_um", o.depth_um);
  o.depth_end_ratio = dict.GetDist("depth_end_ratio", o.depth_end_ratio);
  o.width_mm = dict.GetDist("width_mm", o.width_mm);
  o.length_mm = dict.GetDist("length_mm", o.length_mm);
  o.bow = dict.GetDist("bow", o.bow);
  o.orientation_deg = dict.GetDist("orientation_deg", o.orientation_deg);
  o.taper = dict.GetDouble("taper", o.taper);
  dict.Checked([&] { o.Check(); });
  return std::make_unique<ScratchModel>(std::move(o));
}

}  // namespace

FF_REGISTER_DEFECT3D_MODEL("scratch", MakeScratchModel);

}  // namespace flawforge::geometry
