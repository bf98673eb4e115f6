// Cracks: a narrow slot grown as a branching random walk, deepest where it
// started and shallowing towards every tip.
#include <algorithm>
#include <cmath>
#include <deque>
#include <vector>

#include "flawforge/routes/surface/defects.h"
#include "flawforge/util/error.h"

namespace flawforge::surface {
namespace {

constexpr double kDegToRad = M_PI / 180.0;

struct CrackOptions {
  // Depth where the crack started (its middle), µm; it shallows towards the tips.
  recipe::Distribution depth_um = recipe::Distribution::Uniform(20.0, 80.0);
  // Length of the main crack, tip to tip, mm.
  recipe::Distribution length_mm = recipe::Distribution::Uniform(2.0, 8.0);
  // Opening width at the start, mm (at least ~1.2 px is drawn so it stays connected).
  recipe::Distribution width_mm = recipe::Distribution::Uniform(0.05, 0.11);
  // Main direction, degrees counter-clockwise from the image x axis.
  recipe::Distribution angle_deg = recipe::Distribution::Uniform(0.0, 180.0);
  // Length of one walk step, mm.
  double step_mm = 0.1;
  // Standard deviation of the direction change per step, degrees.
  double turn_std_deg = 12.0;
  // Probability per step that a branch splits off.
  double branch_probability = 0.04;
  // Most branches per crack (beyond the two halves of the main crack).
  int max_branches = 4;
  // Angle between a branch and its parent, degrees (side drawn at random).
  recipe::Distribution branch_angle_deg = recipe::Distribution::Uniform(20.0, 50.0);

  void Check() const {
    recipe::CheckRange(depth_um, "depth_um", 0, false, std::numeric_limits<double>::infinity(),
                       "use a positive depth in µm");
    recipe::CheckRange(length_mm, "length_mm", 0, false, std::numeric_limits<double>::infinity(),
                       "use a positive length in mm");
    recipe::CheckRange(width_mm, "width_mm", 0, false, std::numeric_limits<double>::infinity(),
                       "use a positive width in mm");
    FF_CHECK_OPTION(step_mm > 0, "step_mm", "use a positive step in mm, e.g. 0.1");
    FF_CHECK_OPTION(turn_std_deg >= 0 && turn_std_deg <= 90, "turn_std_deg", "use 0..90 degrees");
    FF_CHECK_OPTION(branch_probability >= 0 && branch_probability <= 1, "branch_probability",
                    "use a probability in 0..1");
    FF_CHECK_OPTION(max_branches >= 0 && max_branches <= 64, "max_branches", "use 0..64");
  }
};

// One straight piece of the crack with its depth and opening at both ends.
struct Segment {
  cv::Point2d p0, p1;
  float rel0, rel1;  // depth relative to the crack's start
};

class CrackModel : public DefectModel {
 public:
  explicit CrackModel(CrackOptions options) : o_(std::move(options)) {}

  DefectInstance Draw(const DefectContext& ctx, Rng& rng) const override {
    const double depth_um = o_.depth_um.Sample(rng);
    const double length_mm = o_.length_mm.Sample(rng);
    const double width_mm = o_.width_mm.Sample(rng);
    const double angle_deg = o_.angle_deg.Sample(rng);
    const double px_per_mm = 1000.0 / ctx.pixel_size_um;
    const double step_px = std::max(0.5, o_.step_mm * px_per_mm);
    const double turn_std = o_.turn_std_deg * kDegToRad;

    // A walker grows one arm; the two halves of the main crack start at the
    // centre in opposite directions, branches start on an arm.
    struct Walker {
      cv::Point2d start;
      double heading, steps_total;
      float rel_start;
    };
    const double half_steps = 0.5 * length_mm * px_per_mm / step_px;
    const double a = angle_deg * kDegToRad;
    std::deque<Walker> queue = {{{0, 0}, a, half_steps, 1.0f},
                                {{0, 0}, a + M_PI, half_steps, 1.0f}};
    std::vector<Segment> segments;
    int branches = 0;
    while (!queue.empty()) {
      const Walker w = queue.front();
      queue.pop_front();
      cv::Point2d p = w.start;
      double heading = w.heading;
      const int n = std::max(1, static_cast<int>(std::lround(w.steps_total)));
      for (int i = 0; i < n; ++i) {
        // Turning noise with a weak pull back to the arm's heading keeps a
        // crack jagged but going somewhere, as stress fields make it.
        heading += turn_std * rng.Normal() + 0.15 * (w.heading - heading);
        // Image rows go down while headings are measured with y up.
        const cv::Point2d q = p + step_px * cv::Point2d(std::cos(heading), -std::sin(heading));
        // Depth falls as the square root of the distance left to the tip.
        const float rel0 =
            w.rel_start * static_cast<float>(std::sqrt(1.0 - static_cast<double>(i) / n));
        const float rel1 =
            w.rel_start * static_cast<float>(std::sqrt(1.0 - static_cast<double>(i + 1) / n));
        segments.push_back({p, q, rel0, rel1});
        p = q;
        if (branches < o_.max_branches && i + 2 < n && rng.Bernoulli(o_.branch_probability)) {
          const double side = rng.Bernoulli(0.5) ? 1.0 : -1.0;
          const double turn = side * o_.branch_angle_deg.Sample(rng) * kDegToRad;
          queue.push_back({p, heading + turn, (n - i - 1) * rng.Uniform(0.4, 0.8), 0.7f * rel1});
          ++branches;
        }
      }
    }

    const float half_width_px = static_cast<float>(0.5 * width_mm * px_per_mm);
    double hx = 0, hy = 0;
    for (const auto& s : segments) {
      hx = std::max({hx, std::abs(s.p0.x), std::abs(s.p1.x)});
      hy = std::max({hy, std::abs(s.p0.y), std::abs(s.p1.y)});
    }
    DefectInstance inst;
    cv::Point2d c;
    const double reach = std::max(half_width_px, 0.6f) + 1.0;
    inst.window = WindowAround(ctx.center_px, hx + reach, hy + reach, &c);
    inst.depth_um = cv::Mat::zeros(inst.window.size(), CV_32FC1);
    const float depth = static_cast<float>(depth_um);
    // The opening narrows with depth towards the tips but never below ~1.2 px,
    // so the drawn crack stays one connected line of pixels.
    auto half_width = [&](float rel) { return std::max(0.6f, half_width_px * std::sqrt(rel)); };
    for (const auto& s : segments) {
      StampStroke(inst.depth_um, s.p0 + c, s.p1 + c, depth * s.rel0, depth * s.rel1,
                  half_width(s.rel0), half_width(s.rel1), CrossSection::kCrack);
    }
    DropShallow(inst.depth_um);
    inst.params = {{"depth_um", depth_um},
                   {"length_mm", length_mm},
                   {"width_mm", width_mm},
                   {"angle_deg", angle_deg},
                   {"branches", branches}};
    return inst;
  }

 private:
  CrackOptions o_;
};

std::unique_ptr<DefectModel> MakeCrackModel(const recipe::Dict& dict) {
  CrackOptions o;
  o.depth_um = dict.GetDist("depth_um", o.depth_um);
  o.length_mm = dict.GetDist("length_mm", o.length_mm);
  o.width_mm = dict.GetDist("width_mm", o.width_mm);
  o.angle_deg = dict.GetDist("angle_deg", o.angle_deg);
  o.step_mm = dict.GetDouble("step_mm", o.step_mm);
  o.turn_std_deg = dict.GetDouble("turn_std_deg", o.turn_std_deg);
  o.branch_probability = dict.GetDouble("branch_probability", o.branch_probability);
  o.max_branches = static_cast<int>(dict.GetInt("max_branches", o.max_branches));
  o.branch_angle_deg = dict.GetDist("branch_angle_deg", o.branch_angle_deg);
  dict.Checked([&] { o.Check(); });
  return std::make_unique<CrackModel>(std::move(o));
}

}  // namespace

FF_REGISTER_DEFECT_MODEL("crack", MakeCrackModel);

}  // namespace flawforge::surface
