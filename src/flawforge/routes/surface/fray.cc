// Frayed edges: a stretch of the part's outline eroded into a ragged, noisy
// boundary (crumbled sintered edges, torn sheet, worn rims). Part pixels closer
// to the outline than a noisy erosion depth become background; the depth fades
// to 0 at both ends of the stretch.
#include <algorithm>
#include <cmath>
#include <opencv2/imgproc.hpp>

#include "flawforge/image/value_noise.h"
#include "flawforge/routes/surface/defects.h"
#include "flawforge/util/error.h"

namespace flawforge::surface {
namespace {

struct FrayOptions {
  // Length of the frayed stretch along the outline, mm.
  recipe::Distribution length_mm = recipe::Distribution::Uniform(1.5, 6.0);
  // Deepest erosion into the part, mm.
  recipe::Distribution depth_mm = recipe::Distribution::Uniform(0.3, 1.5);
  // How much of the erosion depth the noise takes away (0 = a smooth scallop, 1 = shreds).
  recipe::Distribution raggedness = 0.6;
  // Feature size of the ragged boundary, mm.
  recipe::Distribution noise_scale_mm = 0.3;
  // Linear grey level of the background where no background is visible.
  recipe::Distribution background_level = recipe::Distribution::Uniform(0.02, 0.08);
  // Relative pixel noise of that level.
  double background_noise = 0.15;

  void Check() const {
    recipe::CheckRange(length_mm, "length_mm", 0, false, 1e4, "use a length in mm");
    recipe::CheckRange(depth_mm, "depth_mm", 0, false, 1e3, "use a depth in mm");
    recipe::CheckRange(raggedness, "raggedness", 0, true, 1, "use 0..1");
    recipe::CheckRange(noise_scale_mm, "noise_scale_mm", 0, false, 1e3, "use a size in mm");
    recipe::CheckRange(background_level, "background_level", 0, true, 1,
                       "use a linear grey level in [0, 1]");
    FF_CHECK_OPTION(background_noise >= 0 && background_noise <= 1, "background_noise", "use 0..1");
  }
};

class FrayModel : public DefectModel {
 public:
  explicit FrayModel(FrayOptions options) : o_(std::move(options)) {}

  Placement placement() const override { return Placement::kEdge; }
  bool has_depth() const override { return false; }

  DefectInstance Draw(const DefectContext& ctx, Rng& rng) const override {
    const double length_mm = o_.length_mm.Sample(rng);
    const double depth_mm = o_.depth_mm.Sample(rng);
    const double raggedness = o_.raggedness.Sample(rng);
    const double scale_mm = o_.noise_scale_mm.Sample(rng);
    const double level = o_.background_level.Sample(rng);
    const double px_per_mm = 1000.0 / ctx.pixel_size_um;
    const double half_len = 0.5 * length_mm * px_per_mm;
    const double depth_px = depth_mm * px_per_mm;
    const double reach = std::max(half_len, 2.0 * depth_px) + 2.0;
    DefectInstance inst;
    cv::Point2d c;
    inst.window = WindowAround(ctx.center_px, reach, reach, &c);
    const cv::Size size = inst.window.size();
    const cv::Mat part8 = PartInWindow(ctx, inst.window);
    // The seam of mixed pixels just outside a foreground mask goes too (distance 0).
    const cv::Mat removable = RemovableInWindow(ctx, inst.window);
    // Distance of each part pixel from the background (1 on the outline).
    cv::Mat inward;
    cv::distanceTransform(part8, inward, cv::DIST_L2, 3);
    const Rng noise_rng = rng.Fork(1);
    const double cell = std::max(1.0, scale_mm * px_per_mm);
    cv::Mat noise = cv::Mat::zeros(size, CV_32FC1);
    image::AddValueNoise(noise, 0.0, cell, cell, 0.65f, noise_rng, 1, inst.window.tl());
    image::AddValueNoise(noise, 0.0, 0.4 * cell, 0.4 * cell, 0.35f, noise_rng, 2, inst.window.tl());
    const cv::Point2d tangent(-ctx.outward.y, ctx.outward.x);
    inst.coverage = cv::Mat::zeros(size, CV_32FC1);
    for (int y = 0; y < size.height; ++y) {
      const uint8_t* on_part = removable.ptr<uint8_t>(y);
      const float* in = inward.ptr<float>(y);
      const float* nz = noise.ptr<float>(y);
      float* cov = inst.coverage.ptr<float>(y);
      for (int x = 0; x < size.width; ++x) {
        if (on_part[x] == 0) continue;
        const double u = (cv::Point2d(x + 0.5, y + 0.5) - c).dot(tangent) / half_len;
        if (std::abs(u) >= 1.0) continue;
        const double envelope = std::pow(std::cos(0.5 * M_PI * u), 2.0);
        const double ragged = 1.0 - raggedness * (0.5 + 0.5 * std::clamp<double>(nz[x], -1, 1));
        const double erosion = depth_px * envelope * ragged;
        cov[x] = static_cast<float>(std::clamp(erosion - in[x] + 1.0, 0.0, 1.0));
      }
    }
    DropFaint(inst.coverage);
    Rng fill_rng = rng.Fork(2);
    inst.replacement =
        BackgroundFill(ctx, inst.window, 2.0 * reach, level, o_.background_noise, fill_rng);
    inst.params = {{"length_mm", length_mm},    {"depth_mm", depth_mm},
                   {"raggedness", raggedness},  {"noise_scale_mm", scale_mm},
                   {"background_level", level}, {"center_px", {ctx.center_px.x, ctx.center_px.y}}};
    return inst;
  }

 private:
  FrayOptions o_;
};

std::unique_ptr<DefectModel> MakeFrayModel(const recipe::Dict& dict) {
  FrayOptions o;
  o.length_mm = dict.GetDist("length_mm", o.length_mm);
  o.depth_mm = dict.GetDist("depth_mm", o.depth_mm);
  o.raggedness = dict.GetDist("raggedness", o.raggedness);
  o.noise_scale_mm = dict.GetDist("noise_scale_mm", o.noise_scale_mm);
  o.background_level = dict.GetDist("background_level", o.background_level);
  o.background_noise = dict.GetDouble("background_noise", o.background_noise);
  dict.Checked([&] { o.Check(); });
  return std::make_unique<FrayModel>(std::move(o));
}

}  // namespace

FF_REGISTER_DEFECT_MODEL("fray", MakeFrayModel);

}  // namespace flawforge::surface
