// Albedo-only defects with no depth: stains (a darker or lighter blotch) and
// uneven finish (a band across the part where the grinding or coating went
// differently, often with streaks along the lay). Only the albedo changes, so
// they look the same under any light, and their records have no depth.
#include <algorithm>
#include <cmath>

#include "flawforge/image/value_noise.h"
#include "flawforge/routes/surface/defects.h"
#include "flawforge/util/error.h"

namespace flawforge::surface {
namespace {

constexpr double kDegToRad = M_PI / 180.0;

struct StainOptions {
  // "blotch" (a rounded patch) or "band" (a strip across the whole image).
  recipe::Distribution shape = recipe::Distribution::Label("blotch");
  // Blotch: diameter (geometric mean of its axes); band: width across, mm.
  recipe::Distribution size_mm = recipe::Distribution::Uniform(1.5, 8.0);
  // Blotch: ratio of its long to its short axis (1 = round).
  recipe::Distribution elongation = recipe::Distribution::Uniform(1.0, 2.0);
  // Direction of the long axis (band: its length), degrees from the image x axis.
  recipe::Distribution angle_deg = recipe::Distribution::Uniform(0.0, 180.0);
  // Albedo factor inside (< 1 darker, > 1 lighter).
  recipe::Distribution gain = recipe::Distribution::Uniform(0.6, 0.85);
  // Width of the soft edge, as a fraction of the half size (0 = a sharp edge).
  recipe::Distribution edge_softness = recipe::Distribution::Uniform(0.05, 0.4);
  // Irregularity of the outline (0 = an ellipse or straight edges).
  double roughness = 0.2;
  // Strength of the low-frequency texture of the gain (0 = uniform, < 1).
  recipe::Distribution texture = 0.3;
  // Cell size of that texture, mm.
  double texture_scale_mm = 0.8;
  // Strength of streaks along `streak_angle_deg` added to the texture (0 = none, < 1).
  recipe::Distribution streaks = 0.0;
  // Direction of the streaks (the lay of the finish), degrees.
  double streak_angle_deg = 90.0;
  // Width of one streak, mm (they are 30 times longer).
  double streak_width_mm = 0.15;

  void Check() const {
    recipe::CheckRange(size_mm, "size_mm", 0, false, 1e4, "use a size in mm");
    recipe::CheckRange(elongation, "elongation", 1, true, 20, "use a ratio in [1, 20]");
    recipe::CheckRange(gain, "gain", 0, true, 4, "use an albedo factor in [0, 4] (1 = no change)");
    recipe::CheckRange(edge_softness, "edge_softness", 0, true, 1, "use a fraction in [0, 1]");
    FF_CHECK_OPTION(roughness >= 0 && roughness <= 1, "roughness", "use 0..1");
    recipe::CheckRange(texture, "texture", 0, true, 0.95, "use 0..0.95");
    FF_CHECK_OPTION(texture_scale_mm > 0, "texture_scale_mm", "use a cell size in mm, e.g. 0.8");
    recipe::CheckRange(streaks, "streaks", 0, true, 0.95, "use 0..0.95");
    FF_CHECK_OPTION(streak_width_mm > 0, "streak_width_mm", "use a width in mm, e.g. 0.15");
  }
};

// Smooth step from 0 at e0 to 1 at e1 (a hard step when e0 == e1).
float Smooth(double e0, double e1, double v) {
  if (e1 <= e0) return v >= e1 ? 1.0f : 0.0f;
  const double t = std::clamp((v - e0) / (e1 - e0), 0.0, 1.0);
  return static_cast<float>(t * t * (3.0 - 2.0 * t));
}

class StainModel : public DefectModel {
 public:
  explicit StainModel(StainOptions options) : o_(std::move(options)) {}

  bool has_depth() const override { return false; }

  DefectInstance Draw(const DefectContext& ctx, Rng& rng) const override {
    const std::string& shape = o_.shape.SampleLabel(rng);
    const double size_mm = o_.size_mm.Sample(rng);
    const double elongation = o_.elongation.Sample(rng);
    const double angle_deg = o_.angle_deg.Sample(rng);
    const double gain = o_.gain.Sample(rng);
    const double softness = o_.edge_softness.Sample(rng);
    const double texture = o_.texture.Sample(rng);
    const double streaks = o_.streaks.Sample(rng);
    const Rng noise_rng = rng.Fork(1);
    const double px_per_mm = 1000.0 / ctx.pixel_size_um;
    const double half_px = 0.5 * size_mm * px_per_mm;
    const bool band = shape == "band";
    const double half_long = band ? 0.0 : half_px * std::sqrt(elongation);
    const double half_short = band ? half_px : half_px / std::sqrt(elongation);
    const double reach = 1.0 + o_.roughness;
    DefectInstance inst;
    cv::Point2d c;
    if (band) {
      // A band crosses the whole image: its window is the image.
      inst.window = cv::Rect(cv::Point(0, 0), ctx.image_size);
      c = ctx.center_px;
    } else {
      inst.window = WindowAround(ctx.center_px, half_long * reach, half_long * reach, &c);
    }
    const cv::Size size = inst.window.size();
    // Outline noise: the boundary moves in and out by roughness × the half size.
    cv::Mat wobble = cv::Mat::zeros(size, CV_32FC1);
    const double wobble_cell = std::max(2.0, 0.6 * half_short);
    image::AddValueNoise(wobble, 0.0, wobble_cell, wobble_cell, 1.0f, noise_rng, 1,
                         inst.window.tl());
    cv::Mat tex = cv::Mat::zeros(size, CV_32FC1);
    const double cell = std::max(1.0, o_.texture_scale_mm * px_per_mm);
    image::AddValueNoise(tex, 0.0, cell, cell, static_cast<float>(texture), noise_rng, 2,
                         inst.window.tl());
    if (streaks > 0) {
      const double w = std::max(1.0, o_.streak_width_mm * px_per_mm);
      image::AddValueNoise(tex, o_.streak_angle_deg * kDegToRad, 30.0 * w, w,
                           static_cast<float>(streaks), noise_rng, 3, inst.window.tl());
    }
    const double a = angle_deg * kDegToRad;
    const cv::Point2d along(std::cos(a), -std::sin(a));  // image rows go down
    inst.albedo_gain = cv::Mat(size, CV_32FC1, cv::Scalar(1.0f));
    const double soft = std::clamp(softness, 0.0, 1.0);
    const float max_dev = static_cast<float>(0.95);
    for (int y = 0; y < size.height; ++y) {
      const float* wb = wobble.ptr<float>(y);
      const float* tx = tex.ptr<float>(y);
      float* g = inst.albedo_gain.ptr<float>(y);
      for (int x = 0; x < size.width; ++x) {
        const cv::Point2d p(x + 0.5 - c.x, y + 0.5 - c.y);
        const double u = p.dot(along), v = p.x * along.y - p.y * along.x;
        // r: relative distance from the centre (blotch) or the centre line (band), 1 at the edge.
        const double r = band ? std::abs(v) / half_short
                              : std::sqrt((u / half_long) * (u / half_long) +
                                          (v / half_short) * (v / half_short));
        const double edge = 1.0 + o_.roughness * wb[x];
        const float w = 1.0f - Smooth(edge * (1.0 - soft), edge, r);
        // Below ~2 % the change rounds away in an 8-bit image: end the footprint there.
        if (w < 0.02f) continue;
        const float t = std::clamp(tx[x], -max_dev, max_dev);
        g[x] = static_cast<float>(1.0 + (gain - 1.0) * w * (1.0 + t));
      }
    }
    inst.params = {{"shape", shape},         {"size_mm", size_mm}, {"elongation", elongation},
                   {"angle_deg", angle_deg}, {"gain", gain},       {"edge_softness", softness},
                   {"texture", texture},     {"streaks", streaks}};
    return inst;
  }

 private:
  StainOptions o_;
};

// `uneven` is the same model with the defaults of an uneven finish: a band,
// lighter or darker, with streaks along the lay.
std::unique_ptr<DefectModel> MakeStain(const recipe::Dict& dict, StainOptions o) {
  if (dict.Has("shape")) o.shape = dict.GetLabelDist("shape", "blotch", {"blotch", "band"});
  o.size_mm = dict.GetDist("size_mm", o.size_mm);
  o.elongation = dict.GetDist("elongation", o.elongation);
  o.angle_deg = dict.GetDist("angle_deg", o.angle_deg);
  o.gain = dict.GetDist("gain", o.gain);
  o.edge_softness = dict.GetDist("edge_softness", o.edge_softness);
  o.roughness = dict.GetDouble("roughness", o.roughness);
  o.texture = dict.GetDist("texture", o.texture);
  o.texture_scale_mm = dict.GetDouble("texture_scale_mm", o.texture_scale_mm);
  o.streaks = dict.GetDist("streaks", o.streaks);
  o.streak_angle_deg = dict.GetDouble("streak_angle_deg", o.streak_angle_deg);
  o.streak_width_mm = dict.GetDouble("streak_width_mm", o.streak_width_mm);
  dict.Checked([&] { o.Check(); });
  return std::make_unique<StainModel>(std::move(o));
}

std::unique_ptr<DefectModel> MakeStainModel(const recipe::Dict& dict) {
  return MakeStain(dict, StainOptions{});
}

std::unique_ptr<DefectModel> MakeUnevenModel(const recipe::Dict& dict) {
  StainOptions o;
  o.shape = recipe::Distribution::Label("band");
  o.size_mm = recipe::Distribution::Uniform(4.0, 20.0);
  o.angle_deg = recipe::Distribution::Uniform(-10.0, 10.0);
  o.gain = recipe::Distribution::Choice({0.75, 0.85, 1.2, 1.35});
  o.edge_softness = recipe::Distribution::Uniform(0.0, 0.1);
  o.roughness = 0.1;
  o.texture = 0.2;
  o.streaks = recipe::Distribution::Uniform(0.3, 0.7);
  return MakeStain(dict, std::move(o));
}

}  // namespace

FF_REGISTER_DEFECT_MODEL("stain", MakeStainModel);
FF_REGISTER_DEFECT_MODEL("uneven", MakeUnevenModel);

}  // namespace flawforge::surface
