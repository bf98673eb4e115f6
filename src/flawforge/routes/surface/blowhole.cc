// Blowholes: deep gas cavities of castings and sintered parts. Dark because
// the light of the surroundings does not reach their inside (occlusion), not
// only because their walls cast shadows: a cavity of depth z and radius a sees
// a²/(a² + z²) of the hemisphere above it, so its floor darkens with z/a.
#include <algorithm>
#include <cmath>

#include "flawforge/routes/surface/defects.h"
#include "flawforge/util/error.h"

namespace flawforge::surface {
namespace {

constexpr double kDegToRad = M_PI / 180.0;

struct BlowholeOptions {
  // Radius of the opening (geometric mean of its semi-axes), mm.
  recipe::Distribution radius_mm = recipe::Distribution::Uniform(0.15, 0.6);
  // Ratio of the long to the short semi-axis (1 = round).
  recipe::Distribution elongation = recipe::Distribution::Uniform(1.0, 2.5);
  // Direction of the long axis, degrees counter-clockwise from the image x axis.
  recipe::Distribution angle_deg = recipe::Distribution::Uniform(0.0, 180.0);
  // Depth of the cavity's floor, µm.
  recipe::Distribution depth_um = recipe::Distribution::Uniform(150.0, 600.0);
  // Weight of the occlusion term (1 = the visible-sky fraction; 0 = shadows only).
  recipe::Distribution occlusion = 1.0;
  // Irregularity of the opening's outline (0 = an ellipse).
  double roughness = 0.25;
  // Steepness of the walls: depth ∝ 1 - t^wall_exponent at relative radius t.
  double wall_exponent = 2.5;

  void Check() const {
    recipe::CheckRange(radius_mm, "radius_mm", 0, false, 50, "use a radius in (0, 50] mm");
    recipe::CheckRange(elongation, "elongation", 1, true, 20, "use a ratio in [1, 20]");
    recipe::CheckRange(depth_um, "depth_um", 0, false, std::numeric_limits<double>::infinity(),
                       "use a positive depth in µm");
    recipe::CheckRange(occlusion, "occlusion", 0, false, 1, "use a weight in (0, 1]");
    FF_CHECK_OPTION(roughness >= 0 && roughness <= 0.8, "roughness", "use 0..0.8");
    FF_CHECK_OPTION(wall_exponent >= 1 && wall_exponent <= 32, "wall_exponent", "use 1..32");
  }
};

class BlowholeModel : public DefectModel {
 public:
  explicit BlowholeModel(BlowholeOptions options) : o_(std::move(options)) {}

  DefectInstance Draw(const DefectContext& ctx, Rng& rng) const override {
    const double radius_mm = o_.radius_mm.Sample(rng);
    const double elongation = o_.elongation.Sample(rng);
    const double angle_deg = o_.angle_deg.Sample(rng);
    const double depth_um = o_.depth_um.Sample(rng);
    const double occlusion = o_.occlusion.Sample(rng);
    const double radius_px = radius_mm * 1000.0 / ctx.pixel_size_um;
    const double long_px = radius_px * std::sqrt(elongation);
    const double short_px = radius_px / std::sqrt(elongation);
    // Outline: the radius of each direction is scaled by a smooth random
    // function of the angle (three harmonics with random phases).
    double amp[3], phase[3];
    for (int h = 0; h < 3; ++h) {
      amp[h] = o_.roughness * rng.Uniform(0.0, 1.0) / (h + 1);
      phase[h] = rng.Uniform(0.0, 2.0 * M_PI);
    }
    const double max_scale = 1.0 + amp[0] + amp[1] + amp[2];
    DefectInstance inst;
    cv::Point2d c;
    inst.window = WindowAround(ctx.center_px, long_px * max_scale, long_px * max_scale, &c);
    inst.depth_um = cv::Mat::zeros(inst.window.size(), CV_32FC1);
    inst.albedo_gain = cv::Mat(inst.window.size(), CV_32FC1, cv::Scalar(1.0f));
    const double a = angle_deg * kDegToRad;
    const cv::Point2d along(std::cos(a), -std::sin(a));  // image rows go down
    // The aperture a cavity point sees is its short semi-axis (µm).
    const double aperture_um = short_px * ctx.pixel_size_um;
    for (int y = 0; y < inst.depth_um.rows; ++y) {
      float* d = inst.depth_um.ptr<float>(y);
      float* g = inst.albedo_gain.ptr<float>(y);
      for (int x = 0; x < inst.depth_um.cols; ++x) {
        const cv::Point2d p(x + 0.5 - c.x, y + 0.5 - c.y);
        const double u = p.dot(along) / long_px, v = (p.x * along.y - p.y * along.x) / short_px;
        const double theta = std::atan2(v, u);
        double scale = 1.0;
        for (int h = 0; h < 3; ++h) scale += amp[h] * std::sin((h + 2) * theta + phase[h]);
        const double t = std::sqrt(u * u + v * v) / std::max(0.3, scale);
        if (t >= 1.0) continue;
        const double z = depth_um * (1.0 - std::pow(t, o_.wall_exponent));
        if (z < kMinDepthUm) continue;
        d[x] = static_cast<float>(z);
        const double sky = aperture_um * aperture_um / (aperture_um * aperture_um + z * z);
        g[x] = static_cast<float>(1.0 - occlusion * (1.0 - sky));
      }
    }
    inst.params = {{"radius_mm", radius_mm}, {"elongation", elongation},
                   {"angle_deg", angle_deg}, {"depth_um", depth_um},
                   {"occlusion", occlusion}, {"depth_to_radius", depth_um / aperture_um}};
    return inst;
  }

 private:
  BlowholeOptions o_;
};

std::unique_ptr<DefectModel> MakeBlowholeModel(const recipe::Dict& dict) {
  BlowholeOptions o;
  o.radius_mm = dict.GetDist("radius_mm", o.radius_mm);
  o.elongation = dict.GetDist("elongation", o.elongation);
  o.angle_deg = dict.GetDist("angle_deg", o.angle_deg);
  o.depth_um = dict.GetDist("depth_um", o.depth_um);
  o.occlusion = dict.GetDist("occlusion", o.occlusion);
  o.roughness = dict.GetDouble("roughness", o.roughness);
  o.wall_exponent = dict.GetDouble("wall_exponent", o.wall_exponent);
  dict.Checked([&] { o.Check(); });
  return std::make_unique<BlowholeModel>(std::move(o));
}

}  // namespace

FF_REGISTER_DEFECT_MODEL("blowhole", MakeBlowholeModel);

}  // namespace flawforge::surface
