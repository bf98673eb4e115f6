// Pits: small round holes (pitting corrosion, inclusions pulled out).
#include <cmath>

#include "flawforge/routes/surface/defects.h"
#include "flawforge/util/error.h"

namespace flawforge::surface {
namespace {

struct PitOptions {
  // Cross-section: hemisphere (rounded bowl), cone (sharp bottom) or gaussian (soft).
  recipe::Distribution profile =
      recipe::Distribution::LabelChoice({"hemisphere", "cone", "gaussian"});
  // Depth at the centre, µm.
  recipe::Distribution depth_um = recipe::Distribution::Uniform(20.0, 80.0);
  // Radius where the pit meets the surface, mm.
  recipe::Distribution radius_mm = recipe::Distribution::Uniform(0.1, 0.35);

  void Check() const {
    recipe::CheckRange(depth_um, "depth_um", 0, false, std::numeric_limits<double>::infinity(),
                       "use a positive depth in µm");
    recipe::CheckRange(radius_mm, "radius_mm", 0, false, 50, "use a radius in (0, 50] mm");
  }
};

class PitModel : public DefectModel {
 public:
  explicit PitModel(PitOptions options) : o_(std::move(options)) {}

  DefectInstance Draw(const DefectContext& ctx, Rng& rng) const override {
    const std::string& profile = o_.profile.SampleLabel(rng);
    const double depth_um = o_.depth_um.Sample(rng);
    const double radius_mm = o_.radius_mm.Sample(rng);
    const double radius_px = radius_mm * 1000.0 / ctx.pixel_size_um;
    DefectInstance inst;
    cv::Point2d c;
    inst.window = WindowAround(ctx.center_px, radius_px, radius_px, &c);
    inst.depth_um = cv::Mat::zeros(inst.window.size(), CV_32FC1);
    // The gaussian is shifted and rescaled so it reaches 0 exactly at the radius.
    const double sigma = radius_px / 2.5;
    const double tail = std::exp(-0.5 * radius_px * radius_px / (sigma * sigma));
    for (int y = 0; y < inst.depth_um.rows; ++y) {
      float* row = inst.depth_um.ptr<float>(y);
      for (int x = 0; x < inst.depth_um.cols; ++x) {
        const double dx = x + 0.5 - c.x, dy = y + 0.5 - c.y;
        const double r2 = dx * dx + dy * dy;
        if (r2 >= radius_px * radius_px) continue;
        const double t = std::sqrt(r2) / radius_px;
        double rel;
        if (profile == "hemisphere") {
          rel = std::sqrt(1.0 - t * t);
        } else if (profile == "cone") {
          rel = 1.0 - t;
        } else {
          rel = (std::exp(-0.5 * r2 / (sigma * sigma)) - tail) / (1.0 - tail);
        }
        row[x] = static_cast<float>(depth_um * rel);
      }
    }
    DropShallow(inst.depth_um);
    inst.params = {{"profile", profile}, {"depth_um", depth_um}, {"radius_mm", radius_mm}};
    return inst;
  }

 private:
  PitOptions o_;
};

std::unique_ptr<DefectModel> MakePitModel(const recipe::Dict& dict) {
  PitOptions o;
  if (dict.Has("profile")) {
    o.profile = dict.GetLabelDist("profile", "hemisphere", {"hemisphere", "cone", "gaussian"});
  }
  o.depth_um = dict.GetDist("depth_um", o.depth_um);
  o.radius_mm = dict.GetDist("radius_mm", o.radius_mm);
  dict.Checked([&] { o.Check(); });
  return std::make_unique<PitModel>(std::move(o));
}

}  // namespace

FF_REGISTER_DEFECT_MODEL("pit", MakePitModel);

}  // namespace flawforge::surface
