// Chips and breaks: material broken off at the part's edge, so the background
// shows through the silhouette. The bite is an irregular, faceted polygon
// centred on the outline; the part's pixels inside it become the background
// next to the part (or `background_level` where none is visible, e.g. a tile
// that fills the image: its corners and edges are bitten off dark).
#include <algorithm>
#include <cmath>
#include <opencv2/imgproc.hpp>

#include "flawforge/routes/surface/defects.h"
#include "flawforge/util/error.h"

namespace flawforge::surface {
namespace {

struct ChipOptions {
  // Extent of the bite along the edge, mm.
  recipe::Distribution width_mm = recipe::Distribution::Uniform(0.6, 3.0);
  // How far the bite reaches into the part, as a fraction of its width.
  recipe::Distribution depth_ratio = recipe::Distribution::Uniform(0.25, 0.7);
  // Rotation of the bite from the edge's normal, degrees.
  recipe::Distribution tilt_deg = recipe::Distribution::Uniform(-25.0, 25.0);
  // Corners of the polygon before its sides are broken.
  recipe::Distribution vertices = recipe::Distribution::Uniform(5.0, 9.0);
  // Irregularity of the outline (0 = an ellipse-like polygon).
  double roughness = 0.35;
  // Linear grey level of the background where no background is visible.
  recipe::Distribution background_level = recipe::Distribution::Uniform(0.02, 0.08);
  // Relative pixel noise of that level.
  double background_noise = 0.15;
  // Blur of the bite's outline, pixels (0 = only the pixel-area anti-aliasing).
  recipe::Distribution edge_blur_px = 0.0;

  void Check() const {
    recipe::CheckRange(width_mm, "width_mm", 0, false, 1e3, "use a width in mm");
    recipe::CheckRange(depth_ratio, "depth_ratio", 0, false, 4, "use a ratio in (0, 4]");
    recipe::CheckRange(vertices, "vertices", 3, true, 64, "use 3..64 corners");
    FF_CHECK_OPTION(roughness >= 0 && roughness <= 0.8, "roughness", "use 0..0.8");
    recipe::CheckRange(background_level, "background_level", 0, true, 1,
                       "use a linear grey level in [0, 1]");
    FF_CHECK_OPTION(background_noise >= 0 && background_noise <= 1, "background_noise", "use 0..1");
    recipe::CheckRange(edge_blur_px, "edge_blur_px", 0, true, 20, "use 0..20 pixels");
  }
};

class ChipModel : public DefectModel {
 public:
  explicit ChipModel(ChipOptions options) : o_(std::move(options)) {}

  Placement placement() const override { return Placement::kEdge; }
  bool has_depth() const override { return false; }

  DefectInstance Draw(const DefectContext& ctx, Rng& rng) const override {
    const double width_mm = o_.width_mm.Sample(rng);
    const double depth_ratio = o_.depth_ratio.Sample(rng);
    const double tilt_deg = o_.tilt_deg.Sample(rng);
    const int vertices = static_cast<int>(std::max<int64_t>(3, o_.vertices.SampleInt(rng)));
    const double level = o_.background_level.Sample(rng);
    const double blur = o_.edge_blur_px.Sample(rng);
    const double half_along = 0.5 * width_mm * 1000.0 / ctx.pixel_size_um;
    const double half_across = depth_ratio * 2.0 * half_along;
    // The background fill samples as far as the polygon reaches (see EdgePolygonCoverage).
    const double reach = (1.0 + o_.roughness) * 1.3 * std::max(half_along, half_across) + blur * 3;
    DefectInstance inst;
    // The polygon's long axis runs along the edge (across the outward normal).
    const cv::Mat bite = EdgePolygonCoverage(ctx, half_along, half_across, tilt_deg, vertices,
                                             o_.roughness, blur, rng, &inst);
    // Only the part loses material: the background is already background.
    cv::Mat part;
    RemovableInWindow(ctx, inst.window).convertTo(part, CV_32FC1, 1.0 / 255.0);
    inst.coverage = bite.mul(part);
    DropFaint(inst.coverage);
    Rng fill_rng = rng.Fork(1);
    inst.replacement =
        BackgroundFill(ctx, inst.window, 2.0 * reach, level, o_.background_noise, fill_rng);
    inst.params = {{"width_mm", width_mm},
                   {"depth_ratio", depth_ratio},
                   {"tilt_deg", tilt_deg},
                   {"vertices", vertices},
                   {"background_level", level},
                   {"edge_blur_px", blur},
                   {"center_px", {ctx.center_px.x, ctx.center_px.y}}};
    return inst;
  }

 private:
  ChipOptions o_;
};

std::unique_ptr<DefectModel> MakeChipModel(const recipe::Dict& dict) {
  ChipOptions o;
  o.width_mm = dict.GetDist("width_mm", o.width_mm);
  o.depth_ratio = dict.GetDist("depth_ratio", o.depth_ratio);
  o.tilt_deg = dict.GetDist("tilt_deg", o.tilt_deg);
  o.vertices = dict.GetDist("vertices", o.vertices);
  o.roughness = dict.GetDouble("roughness", o.roughness);
  o.background_level = dict.GetDist("background_level", o.background_level);
  o.background_noise = dict.GetDouble("background_noise", o.background_noise);
  o.edge_blur_px = dict.GetDist("edge_blur_px", o.edge_blur_px);
  dict.Checked([&] { o.Check(); });
  return std::make_unique<ChipModel>(std::move(o));
}

}  // namespace

// A break is a chip; its own name keeps the records' type the user's word.
FF_REGISTER_DEFECT_MODEL("chip", MakeChipModel);
FF_REGISTER_DEFECT_MODEL("break", MakeChipModel);

}  // namespace flawforge::surface
