// Dents: a round or elliptical indentation (impact, handling damage).
#include <cmath>

#include "flawforge/geometry/defects3d.h"
#include "flawforge/util/error.h"

namespace flawforge::geometry {
namespace {

struct DentOptions {
  // Profile: spherical_cap (a ball pressed in), gaussian (soft) or ellipsoidal (half ellipsoid).
  recipe::Distribution profile = recipe::Distribution::Label("spherical_cap");
  // Depth at the centre, µm.
  recipe::Distribution depth_um = recipe::Distribution::Uniform(20.0, 80.0);
  // Radius of the footprint along its major axis, mm.
  recipe::Distribution radius_mm = recipe::Distribution::Uniform(0.3, 1.0);
  // Minor / major axis of the footprint (1: round).
  recipe::Distribution aspect = 1.0;
  // Direction of the major axis in the tangent plane, degrees from the frame's t axis.
  recipe::Distribution orientation_deg = recipe::Distribution::Uniform(0.0, 180.0);

  void Check() const {
    recipe::CheckRange(depth_um, "depth_um", 0, false, 1e4, "use a depth in (0, 10000] µm");
    recipe::CheckRange(radius_mm, "radius_mm", 0, false, 100, "use a radius in (0, 100] mm");
    recipe::CheckRange(aspect, "aspect", 0, false, 1, "use an aspect in (0, 1]");
  }
};

class DentShape : public DefectShape3d {
 public:
  DentShape(const LocalFrame& frame, std::string profile, double depth_um, double radius_mm,
            double aspect)
      : frame_(frame),
        profile_(std::move(profile)),
        depth_um_(depth_um),
        a_(radius_mm),
        aspect_(aspect) {
    const double d = depth_um * 1e-3;
    sphere_r_ = (a_ * a_ + d * d) / (2 * d);
    const double sigma = 1.0 / 2.5;  // in units of the radius, as route 1's pits
    tail_ = std::exp(-0.5 / (sigma * sigma));
    inv_two_sigma2_ = 0.5 / (sigma * sigma);
  }

  double DepthUm(const Vec3d& p, const Vec3d& n) const override {
    const Vec3d l = frame_.ToLocal(p);
    if (!frame_.Faces(l, n, a_)) return 0.0;
    const double x = l.x() / a_, y = l.y() / (a_ * aspect_);
    const double rho2 = x * x + y * y;
    if (rho2 >= 1.0) return 0.0;
    if (profile_ == "gaussian") {
      return depth_um_ * (std::exp(-rho2 * inv_two_sigma2_) - tail_) / (1.0 - tail_);
    }
    if (profile_ == "ellipsoidal") return depth_um_ * std::sqrt(1.0 - rho2);
    // Spherical cap through the rim; elliptical footprints scale it along the minor axis.
    const double r = std::sqrt(rho2) * a_;
    const double d = depth_um_ * 1e-3;
    return std::max(0.0, std::sqrt(sphere_r_ * sphere_r_ - r * r) - (sphere_r_ - d)) * 1e3;
  }

 private:
  LocalFrame frame_;
  std::string profile_;
  double depth_um_, a_, aspect_;
  double sphere_r_ = 0, tail_ = 0, inv_two_sigma2_ = 0;
};

class DentModel : public Defect3dModel {
 public:
  explicit DentModel(DentOptions o) : o_(std::move(o)) {}
  std::unique_ptr<DefectShape3d> Draw(const DefectSite& site, Rng& rng) const override {
    const std::string profile = o_.profile.SampleLabel(rng);
    const double depth_um = o_.depth_um.Sample(rng);
    const double radius_mm = o_.radius_mm.Sample(rng);
    const double aspect = o_.aspect.Sample(rng);
    const double orientation_deg = o_.orientation_deg.Sample(rng);
    const LocalFrame frame = site.frame.Rotated(orientation_deg * M_PI / 180.0);
    auto shape = std::make_unique<DentShape>(frame, profile, depth_um, radius_mm, aspect);
    shape->footprint.push_back({frame.origin, radius_mm});
    shape->center = frame.origin;
    shape->params = {{"profile", profile},
                     {"depth_um", depth_um},
                     {"radius_mm", radius_mm},
                     {"aspect", aspect},
                     {"orientation_deg", orientation_deg}};
    return shape;
  }

 private:
  DentOptions o_;
};

std::unique_ptr<Defect3dModel> MakeDentModel(const recipe::Dict& dict) {
  DentOptions o;
  o.profile =
      dict.GetLabelDist("profile", "spherical_cap", {"spherical_cap", "gaussian", "ellipsoidal"});
  o.depth_um = dict.GetDist("depth_um", o.depth_um);
  o.radius_mm = dict.GetDist("radius_mm", o.radius_mm);
  o.aspect = dict.GetDist("aspect", o.aspect);
  o.orientation_deg = dict.GetDist("orientation_deg", o.orientation_deg);
  dict.Checked([&] { o.Check(); });
  return std::make_unique<DentModel>(std::move(o));
}

}  // namespace

FF_REGISTER_DEFECT3D_MODEL("dent", MakeDentModel);

}  // namespace flawforge::geometry
