// Nicks: a small chip knocked out of a sharp edge (trailing edges, plate rims).
#include <cmath>

#include "flawforge/geometry/defects3d.h"
#include "flawforge/util/error.h"

namespace flawforge::geometry {
namespace {

struct NickOptions {
  // Depth of material removed at the edge point, µm.
  recipe::Distribution depth_um = recipe::Distribution::Uniform(20.0, 80.0);
  // Radius of the chip around the edge point, mm.
  recipe::Distribution radius_mm = recipe::Distribution::Uniform(0.2, 0.6);
  // Folds sharper than this count as edges, degrees.
  double edge_angle_deg = 30.0;

  void Check() const {
    recipe::CheckRange(depth_um, "depth_um", 0, false, 1e4, "use a depth in (0, 10000] µm");
    recipe::CheckRange(radius_mm, "radius_mm", 0, false, 100, "use a radius in (0, 100] mm");
    FF_CHECK_OPTION(edge_angle_deg > 0 && edge_angle_deg < 180, "edge_angle_deg",
                    "use an angle in (0, 180) degrees");
  }
};

// Material is removed along one direction (the edge's bisector), so both faces
// of the edge are cut by the same chip and the crease stays closed.
class NickShape : public DefectShape3d {
 public:
  NickShape(const DefectSite& site, double depth_um, double radius_mm)
      : site_(site), depth_um_(depth_um), r_(radius_mm) {}

  double DepthUm(const Vec3d& p, const Vec3d& n) const override {
    // Both faces' vertices count; only surfaces facing away from the chip are excluded.
    if (n.dot(site_.frame.n) < -0.2) return 0.0;
    const double r2 = (p - site_.frame.origin).squaredNorm() / (r_ * r_);
    if (r2 >= 1.0) return 0.0;
    return depth_um_ * std::sqrt(1.0 - r2);
  }
  Vec3d Direction(const Vec3d& /*n*/) const override { return site_.frame.n; }

 private:
  DefectSite site_;
  double depth_um_, r_;
};

class NickModel : public Defect3dModel {
 public:
  explicit NickModel(NickOptions o) : o_(std::move(o)) {}
  SiteKind site_kind() const override { return SiteKind::kSharpEdge; }
  double min_edge_angle_deg() const override { return o_.edge_angle_deg; }
  std::unique_ptr<DefectShape3d> Draw(const DefectSite& site, Rng& rng) const override {
    const double depth_um = o_.depth_um.Sample(rng);
    const double radius_mm = o_.radius_mm.Sample(rng);
    auto shape = std::make_unique<NickShape>(site, depth_um, radius_mm);
    shape->footprint.push_back({site.frame.origin, radius_mm});
    shape->center = site.frame.origin;
    const double fold = std::acos(std::clamp(site.n0.dot(site.n1), -1.0, 1.0)) * 180.0 / M_PI;
    shape->params = {{"depth_um", depth_um}, {"radius_mm", radius_mm}, {"edge_fold_deg", fold}};
    return shape;
  }

 private:
  NickOptions o_;
};

std::unique_ptr<Defect3dModel> MakeNickModel(const recipe::Dict& dict) {
  NickOptions o;
  o.depth_um = dict.GetDist("depth_um", o.depth_um);
  o.radius_mm = dict.GetDist("radius_mm", o.radius_mm);
  o.edge_angle_deg = dict.GetDouble("edge_angle_deg", o.edge_angle_deg);
  dict.Checked([&] { o.Check(); });
  return std::make_unique<NickModel>(std::move(o));
}

}  // namespace

FF_REGISTER_DEFECT3D_MODEL("nick", MakeNickModel);

}  // namespace flawforge::geometry
