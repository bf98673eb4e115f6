// Burrs and flash: material beyond the part's silhouette (a burr left by
// cutting, flash squeezed out of a mould's parting line). The lump is an
// irregular polygon centred on the outline; its background pixels become the
// part's surface, mirrored from just inside the edge, a little brighter or
// darker where the lump faces the light differently. Burrs need a background
// to show: where the part fills the image its outline is the image border and
// nothing of a burr is inside the image (the instance is dropped).
#include <algorithm>
#include <cmath>
#include <opencv2/imgproc.hpp>

#include "flawforge/routes/surface/defects.h"
#include "flawforge/util/error.h"

namespace flawforge::surface {
namespace {

struct BurrOptions {
  // Extent of the lump along the edge, mm.
  recipe::Distribution width_mm = recipe::Distribution::Uniform(0.5, 3.0);
  // How far it sticks out of the part, as a fraction of its width.
  recipe::Distribution height_ratio = recipe::Distribution::Uniform(0.15, 0.5);
  // Rotation of the lump from the edge's normal, degrees.
  recipe::Distribution tilt_deg = recipe::Distribution::Uniform(-20.0, 20.0);
  // Corners of the polygon before its sides are broken.
  recipe::Distribution vertices = recipe::Distribution::Uniform(5.0, 9.0);
  // Irregularity of the outline.
  double roughness = 0.3;
  // Factor on the mirrored surface (> 1: the lump catches the light).
  recipe::Distribution brightness = recipe::Distribution::Uniform(0.85, 1.2);
  // Blur of the lump's outline, pixels.
  recipe::Distribution edge_blur_px = 0.0;

  void Check() const {
    recipe::CheckRange(width_mm, "width_mm", 0, false, 1e3, "use a width in mm");
    recipe::CheckRange(height_ratio, "height_ratio", 0, false, 4, "use a ratio in (0, 4]");
    recipe::CheckRange(vertices, "vertices", 3, true, 64, "use 3..64 corners");
    FF_CHECK_OPTION(roughness >= 0 && roughness <= 0.8, "roughness", "use 0..0.8");
    recipe::CheckRange(brightness, "brightness", 0, false, 4, "use a factor in (0, 4]");
    recipe::CheckRange(edge_blur_px, "edge_blur_px", 0, true, 20, "use 0..20 pixels");
  }
};

class BurrModel : public DefectModel {
 public:
  explicit BurrModel(BurrOptions options) : o_(std::move(options)) {}

  Placement placement() const override { return Placement::kEdge; }
  bool has_depth() const override { return false; }

  DefectInstance Draw(const DefectContext& ctx, Rng& rng) const override {
    FF_CHECK(ctx.image != nullptr);
    const double width_mm = o_.width_mm.Sample(rng);
    const double height_ratio = o_.height_ratio.Sample(rng);
    const double tilt_deg = o_.tilt_deg.Sample(rng);
    const int vertices = static_cast<int>(std::max<int64_t>(3, o_.vertices.SampleInt(rng)));
    const double brightness = o_.brightness.Sample(rng);
    const double blur = o_.edge_blur_px.Sample(rng);
    const double half_along = 0.5 * width_mm * 1000.0 / ctx.pixel_size_um;
    const double half_across = height_ratio * 2.0 * half_along;
    DefectInstance inst;
    const cv::Mat lump = EdgePolygonCoverage(ctx, half_along, half_across, tilt_deg, vertices,
                                             o_.roughness, blur, rng, &inst);
    const cv::Mat part8 = PartInWindow(ctx, inst.window);
    const cv::Mat off_part8 = part8 == 0;
    cv::Mat off_part;
    off_part8.convertTo(off_part, CV_32FC1, 1.0 / 255.0);
    inst.coverage = lump.mul(off_part);
    DropFaint(inst.coverage);
    // Distance of each background pixel from the part, to mirror the surface
    // across the edge: a pixel e outside takes the one e + 1 inside.
    cv::Mat outside_px;
    cv::distanceTransform(off_part8, outside_px, cv::DIST_L2, 3);
    const cv::Mat& image = *ctx.image;
    const cv::Point2d n = ctx.outward;
    const int channels = image.channels();
    const cv::Rect inside = inst.window & cv::Rect(cv::Point(0, 0), ctx.image_size);
    cv::Scalar part_mean = cv::Scalar::all(0.5);
    if (!inside.empty() && cv::countNonZero(part8(inside - inst.window.tl())) > 0) {
      part_mean = cv::mean(image(inside), part8(inside - inst.window.tl()));
    }
    inst.replacement = cv::Mat::zeros(inst.window.size(), image.type());
    for (int y = 0; y < inst.window.height; ++y) {
      const float* cov = inst.coverage.ptr<float>(y);
      const float* e = outside_px.ptr<float>(y);
      float* rep = inst.replacement.ptr<float>(y);
      for (int x = 0; x < inst.window.width; ++x) {
        if (cov[x] <= 0.0f) continue;
        const double back = 2.0 * e[x] + 1.0;
        const int qx = static_cast<int>(std::floor(inst.window.x + x + 0.5 - n.x * back));
        const int qy = static_cast<int>(std::floor(inst.window.y + y + 0.5 - n.y * back));
        const bool on_part =
            qx >= 0 && qy >= 0 && qx < ctx.image_size.width && qy < ctx.image_size.height &&
            (ctx.foreground == nullptr || ctx.foreground->at<uint8_t>(qy, qx) != 0);
        for (int k = 0; k < channels; ++k) {
          const double v = on_part ? image.ptr<float>(qy)[qx * channels + k] : part_mean[k];
          rep[x * channels + k] = static_cast<float>(std::clamp(v * brightness, 0.0, 1.0));
        }
      }
    }
    inst.params = {{"width_mm", width_mm},
                   {"height_ratio", height_ratio},
                   {"tilt_deg", tilt_deg},
                   {"vertices", vertices},
                   {"brightness", brightness},
                   {"edge_blur_px", blur},
                   {"center_px", {ctx.center_px.x, ctx.center_px.y}}};
    return inst;
  }

 private:
  BurrOptions o_;
};

std::unique_ptr<DefectModel> MakeBurrModel(const recipe::Dict& dict) {
  BurrOptions o;
  o.width_mm = dict.GetDist("width_mm", o.width_mm);
  o.height_ratio = dict.GetDist("height_ratio", o.height_ratio);
  o.tilt_deg = dict.GetDist("tilt_deg", o.tilt_deg);
  o.vertices = dict.GetDist("vertices", o.vertices);
  o.roughness = dict.GetDouble("roughness", o.roughness);
  o.brightness = dict.GetDist("brightness", o.brightness);
  o.edge_blur_px = dict.GetDist("edge_blur_px", o.edge_blur_px);
  dict.Checked([&] { o.Check(); });
  return std::make_unique<BurrModel>(std::move(o));
}

}  // namespace

FF_REGISTER_DEFECT_MODEL("burr", MakeBurrModel);

}  // namespace flawforge::surface
