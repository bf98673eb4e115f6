// Scratches: a curved groove with a V or U cross-section whose depth tapers
// at the ends and wanders smoothly along the path, as a dragged hard particle
// or tool edge leaves.
#include <algorithm>
#include <cmath>

#include "flawforge/routes/surface/defects.h"
#include "flawforge/util/error.h"

namespace flawforge::surface {
namespace {

struct ScratchOptions {
  // Cross-section: V (sharp tip) or U (rounded tool).
  recipe::Distribution profile = recipe::Distribution::LabelChoice({"V", "U"});
  // Width at the surface, mm.
  recipe::Distribution width_mm = recipe::Distribution::Uniform(0.08, 0.25);
  // Length end to end, mm.
  recipe::Distribution length_mm = recipe::Distribution::Uniform(2.0, 10.0);
  // Deepest depth along the path, µm.
  recipe::Distribution depth_um = recipe::Distribution::Uniform(5.0, 30.0);
  // Direction, degrees counter-clockwise from the image x axis.
  recipe::Distribution angle_deg = recipe::Distribution::Uniform(0.0, 180.0);
  // Bend: sideways offset of each Bézier control point as a fraction of the
  // length (drawn twice: equal signs bend like a C, opposite like an S).
  recipe::Distribution curvature = recipe::Distribution::Uniform(-0.2, 0.2);
  // Fraction of the length at each end over which the depth fades to 0.
  double taper = 0.2;
  // Relative amplitude of the smooth random depth variation along the path.
  double depth_variation = 0.3;

  void Check() const {
    recipe::CheckRange(width_mm, "width_mm", 0, false, std::numeric_limits<double>::infinity(),
                       "use a positive width in mm");
    recipe::CheckRange(length_mm, "length_mm", 0, false, std::numeric_limits<double>::infinity(),
                       "use a positive length in mm");
    recipe::CheckRange(depth_um, "depth_um", 0, false, std::numeric_limits<double>::infinity(),
                       "use a positive depth in µm");
    recipe::CheckRange(curvature, "curvature", -1, true, 1, "use -1..1 (0 is straight)");
    FF_CHECK_OPTION(taper >= 0 && taper <= 0.5, "taper", "use a fraction in 0..0.5");
    FF_CHECK_OPTION(depth_variation >= 0 && depth_variation < 1, "depth_variation",
                    "use a fraction in [0, 1)");
  }
};

cv::Point2d Bezier(const cv::Point2d p[4], double t) {
  const double s = 1.0 - t;
  return s * s * s * p[0] + 3 * s * s * t * p[1] + 3 * s * t * t * p[2] + t * t * t * p[3];
}

class ScratchModel : public DefectModel {
 public:
  explicit ScratchModel(ScratchOptions options) : o_(std::move(options)) {}

  DefectInstance Draw(const DefectContext& ctx, Rng& rng) const override {
    const std::string& profile = o_.profile.SampleLabel(rng);
    const double width_mm = o_.width_mm.Sample(rng);
    const double length_mm = o_.length_mm.Sample(rng);
    const double depth_um = o_.depth_um.Sample(rng);
    const double angle_deg = o_.angle_deg.Sample(rng);
    const double bend0 = o_.curvature.Sample(rng), bend1 = o_.curvature.Sample(rng);
    double phase[3], freq[3];
    for (int k = 0; k < 3; ++k) {
      phase[k] = rng.Uniform(0, 2 * M_PI);
      freq[k] = (k + 1) * rng.Uniform(0.7, 1.6);
    }
    const double px_per_mm = 1000.0 / ctx.pixel_size_um;
    const double len_px = length_mm * px_per_mm;
    const float half_width_px = static_cast<float>(0.5 * width_mm * px_per_mm);
    // Image rows go down while angles are measured with y up.
    const double a = angle_deg * M_PI / 180.0;
    const cv::Point2d along(std::cos(a), -std::sin(a)), side(std::sin(a), std::cos(a));
    cv::Point2d ctrl[4] = {-0.5 * len_px * along, -len_px / 6.0 * along + bend0 * len_px * side,
                           len_px / 6.0 * along + bend1 * len_px * side, 0.5 * len_px * along};
    double hx = 0, hy = 0;
    for (const auto& p : ctrl) hx = std::max(hx, std::abs(p.x)), hy = std::max(hy, std::abs(p.y));
    DefectInstance inst;
    cv::Point2d c;
    inst.window = WindowAround(ctx.center_px, hx + half_width_px, hy + half_width_px, &c);
    for (auto& p : ctrl) p += c;
    inst.depth_um = cv::Mat::zeros(inst.window.size(), CV_32FC1);

    auto depth_at = [&](double s) {
      const double edge = std::min(s, 1.0 - s);
      double fade = o_.taper > 0 ? std::min(1.0, edge / o_.taper) : 1.0;
      fade = fade * fade * (3 - 2 * fade);
      double wander = 0;
      for (int k = 0; k < 3; ++k) wander += std::sin(2 * M_PI * freq[k] * s + phase[k]) / (k + 1);
      wander /= 1.0 + 1.0 / 2 + 1.0 / 3;
      return static_cast<float>(depth_um * fade * (1.0 - o_.depth_variation * 0.5 * (1 - wander)));
    };
    const CrossSection section = profile == "U" ? CrossSection::kU : CrossSection::kV;
    const int n = std::max(8, static_cast<int>(std::ceil(len_px / 1.5)));
    cv::Point2d prev = Bezier(ctrl, 0.0);
    float prev_depth = depth_at(0.0);
    for (int i = 1; i <= n; ++i) {
      const double s = static_cast<double>(i) / n;
      const cv::Point2d p = Bezier(ctrl, s);
      const float d = depth_at(s);
      StampStroke(inst.depth_um, prev, p, prev_depth, d, half_width_px, half_width_px, section);
      prev = p;
      prev_depth = d;
    }
    DropShallow(inst.depth_um);
    inst.params = {{"profile", profile},   {"width_mm", width_mm},   {"length_mm", length_mm},
                   {"depth_um", depth_um}, {"angle_deg", angle_deg}, {"curvature", {bend0, bend1}}};
    return inst;
  }

 private:
  ScratchOptions o_;
};

std::unique_ptr<DefectModel> MakeScratchModel(const recipe::Dict& dict) {
  ScratchOptions o;
  if (dict.Has("profile")) o.profile = dict.GetLabelDist("profile", "V", {"V", "U"});
  o.width_mm = dict.GetDist("width_mm", o.width_mm);
  o.length_mm = dict.GetDist("length_mm", o.length_mm);
  o.depth_um = dict.GetDist("depth_um", o.depth_um);
  o.angle_deg = dict.GetDist("angle_deg", o.angle_deg);
  o.curvature = dict.GetDist("curvature", o.curvature);
  o.taper = dict.GetDouble("taper", o.taper);
  o.depth_variation = dict.GetDouble("depth_variation", o.depth_variation);
  dict.Checked([&] { o.Check(); });
  return std::make_unique<ScratchModel>(std::move(o));
}

}  // namespace

FF_REGISTER_DEFECT_MODEL("scratch", MakeScratchModel);

}  // namespace flawforge::surface
