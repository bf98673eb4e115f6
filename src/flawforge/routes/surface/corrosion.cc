// Corrosion: localized wall thinning grown by a cellular automaton.
//
// Cells of a grid (a few pixels each) are either sound or corroded. Corrosion
// starts at a few nuclei; each step a sound cell dissolves with a probability
// that grows with its corroded neighbours (more so along the anisotropy axis,
// as thinning runs along a pipe), and a corroded cell deepens, more likely
// when its neighbours are already deeper, so depth accumulates with time
// since dissolution into smooth bowls. A susceptibility envelope (an ellipse
// of radius_mm with a rough edge) bounds the attack. Every draw is positional
// (Rng::At4(x, y, step)) and updates are synchronous, so the result is
// independent of visit order.
#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <opencv2/imgproc.hpp>
#include <vector>

#include "flawforge/image/value_noise.h"
#include "flawforge/routes/surface/defects.h"
#include "flawforge/util/error.h"

namespace flawforge::surface {
namespace {

constexpr double kDegToRad = M_PI / 180.0;
// Cells across the major semi-axis of the envelope: enough for a smooth bowl
// after upsampling, few enough that a sample with several defects stays fast.
constexpr double kCellsPerRadius = 28.0;
constexpr float kToUnit = 1.0f / 4294967296.0f;

struct CorrosionOptions {
  // Deepest wall loss, µm; depths are clamped to it.
  recipe::Distribution max_depth_um = recipe::Distribution::Uniform(150.0, 500.0);
  // Radius of the attacked region (geometric mean of its semi-axes), mm.
  recipe::Distribution radius_mm = recipe::Distribution::Uniform(1.5, 4.0);
  // Number of pit nuclei the attack starts from.
  recipe::Distribution nuclei = recipe::Distribution::Uniform(2.0, 7.0);
  // Spread of the nuclei around the centre, as a fraction of the radius.
  double nuclei_spread = 0.4;
  // Automaton steps (more steps: wider and deeper, up to the envelope and max depth).
  recipe::Distribution steps = 60.0;
  // Probability per step that one corroded neighbour dissolves a sound cell.
  recipe::Distribution dissolution_probability = 0.15;
  // Probability per step that a corroded cell deepens (raised by deeper neighbours).
  double deepening_probability = 0.5;
  // Depth added per deepening event, µm; 0 = automatic: the accumulated depth is
  // scaled so its deepest point is 1.15 × max_depth_um before clamping (a bowl
  // whose bottom just reaches the limit, whatever the step count).
  double depth_step_um = 0.0;
  // Elongation: dissolution along the axis is this many times likelier than across (1 = round).
  recipe::Distribution anisotropy = 1.6;
  // Axis of the elongation, degrees counter-clockwise from the image x axis (e.g. a pipe axis).
  recipe::Distribution anisotropy_angle_deg = 0.0;
  // Irregularity of the outline and of the corroded floor (0 = smooth).
  double roughness = 0.35;
  // Corrosion-product colour blended in with depth; none if absent.
  std::optional<TintOptions> tint;

  void Check() const {
    recipe::CheckRange(max_depth_um, "max_depth_um", 0, false,
                       std::numeric_limits<double>::infinity(), "use a positive depth in µm");
    recipe::CheckRange(radius_mm, "radius_mm", 0, false, 100, "use a radius in (0, 100] mm");
    recipe::CheckRange(nuclei, "nuclei", 1, true, 1000, "use 1..1000 nuclei");
    FF_CHECK_OPTION(nuclei_spread >= 0 && nuclei_spread <= 1, "nuclei_spread", "use 0..1");
    recipe::CheckRange(steps, "steps", 1, true, 1000, "use 1..1000 steps");
    recipe::CheckRange(dissolution_probability, "dissolution_probability", 0, false, 1,
                       "use a probability in (0, 1]");
    FF_CHECK_OPTION(deepening_probability > 0 && deepening_probability <= 1,
                    "deepening_probability", "use a probability in (0, 1]");
    FF_CHECK_OPTION(depth_step_um >= 0, "depth_step_um", "use 0 (automatic) or a depth in µm");
    recipe::CheckRange(anisotropy, "anisotropy", 0.2, true, 5, "use 0.2..5 (1 is round)");
    FF_CHECK_OPTION(roughness >= 0 && roughness <= 1, "roughness", "use 0..1");
  }
};

class CorrosionModel : public DefectModel {
 public:
  explicit CorrosionModel(CorrosionOptions options) : o_(std::move(options)) {}

  const TintOptions* tint() const override { return o_.tint ? &*o_.tint : nullptr; }

  DefectInstance Draw(const DefectContext& ctx, Rng& rng) const override {
    const double max_depth_um = o_.max_depth_um.Sample(rng);
    const double radius_mm = o_.radius_mm.Sample(rng);
    const int nuclei = static_cast<int>(std::max<int64_t>(1, o_.nuclei.SampleInt(rng)));
    const int steps = static_cast<int>(std::max<int64_t>(1, o_.steps.SampleInt(rng)));
    const double p_dissolve = o_.dissolution_probability.Sample(rng);
    const double anisotropy = o_.anisotropy.Sample(rng);
    const double axis_deg = o_.anisotropy_angle_deg.Sample(rng);
    const Rng field_rng = rng.Fork(1);  // positional draws of this instance

    // Envelope semi-axes in pixels, then the cell size and grid.
    const double radius_px = radius_mm * 1000.0 / ctx.pixel_size_um;
    const double stretch = std::sqrt(anisotropy);
    const double ra_px = radius_px * stretch, rc_px = radius_px / stretch;
    const double cell_px = std::max(1.0, std::max(ra_px, rc_px) / kCellsPerRadius);
    const double ra = ra_px / cell_px, rc = rc_px / cell_px;  // in cells
    const int half = static_cast<int>(std::ceil(1.4 * std::max(ra, rc))) + 2;
    const int n = 2 * half + 1;  // grid is n x n cells, centre cell at (half, half)
    const double axis = axis_deg * kDegToRad;
    // Axis in grid coordinates (rows go down, angles are measured with y up).
    const double ax = std::cos(axis), ay = -std::sin(axis);

    // Susceptibility: ~1 inside the elliptical envelope, falling steeply at a
    // rim made irregular by coarse noise.
    cv::Mat rim_noise(n, n, CV_32FC1, cv::Scalar(0));
    image::AddValueNoise(rim_noise, 0.0, 7.0, 7.0, 0.7f, field_rng, 1);
    image::AddValueNoise(rim_noise, 0.0, 3.0, 3.0, 0.3f, field_rng, 2);
    std::vector<float> suscept(static_cast<size_t>(n) * n);
    // Deepening rate: some patches of the floor dissolve faster, so a patch of
    // corrosion holds several overlapping bowls rather than one cone.
    cv::Mat rate_noise(n, n, CV_32FC1, cv::Scalar(0));
    image::AddValueNoise(rate_noise, 0.0, 9.0, 9.0, 1.0f, field_rng, 5);
    std::vector<float> rate(static_cast<size_t>(n) * n);
    for (int y = 0; y < n; ++y) {
      for (int x = 0; x < n; ++x) {
        const double dx = x - half, dy = y - half;
        const double u = (dx * ax + dy * ay) / ra, v = (-dx * ay + dy * ax) / rc;
        const double wobble = 1.0 + 0.5 * o_.roughness * rim_noise.at<float>(y, x);
        const double rho2 = (u * u + v * v) * wobble * wobble;
        suscept[static_cast<size_t>(y) * n + x] = static_cast<float>(std::exp(-rho2 * rho2 * rho2));
        rate[static_cast<size_t>(y) * n + x] =
            std::max(0.1f, 1.0f + static_cast<float>(o_.roughness) * rate_noise.at<float>(y, x));
      }
    }

    // Per-neighbour dissolution probability: anisotropy^(cos 2ψ) favours the
    // axis; diagonal neighbours are farther and count less.
    static constexpr int kDx[8] = {-1, 0, 1, -1, 1, -1, 0, 1};
    static constexpr int kDy[8] = {-1, -1, -1, 0, 0, 1, 1, 1};
    std::array<float, 8> p_neighbour{};
    for (int k = 0; k < 8; ++k) {
      const double len = std::hypot(kDx[k], kDy[k]);
      const double c = (kDx[k] * ax + kDy[k] * ay) / len;
      const double w = std::pow(anisotropy, 2.0 * c * c - 1.0) / len;
      p_neighbour[static_cast<size_t>(k)] = static_cast<float>(std::min(0.999, p_dissolve * w));
    }

    const bool auto_depth = o_.depth_step_um <= 0;
    const double depth_step = auto_depth ? 1.0 : o_.depth_step_um;
    const float max_depth =
        auto_depth ? std::numeric_limits<float>::max() : static_cast<float>(max_depth_um);
    std::vector<float> level(static_cast<size_t>(n) * n, -1.0f);  // < 0: sound
    int x0 = n, y0 = n, x1 = -1, y1 = -1;                         // corroded bbox
    auto corrode = [&](int x, int y, float depth, std::vector<float>& dst) {
      dst[static_cast<size_t>(y) * n + x] = depth;
      x0 = std::min(x0, x), y0 = std::min(y0, y), x1 = std::max(x1, x), y1 = std::max(y1, y);
    };
    for (int k = 0; k < nuclei; ++k) {
      const double u = rng.Normal() * o_.nuclei_spread * ra;
      const double v = rng.Normal() * o_.nuclei_spread * rc;
      const int x = std::clamp(static_cast<int>(std::lround(half + u * ax - v * ay)), 1, n - 2);
      const int y = std::clamp(static_cast<int>(std::lround(half + u * ay + v * ax)), 1, n - 2);
      corrode(x, y, static_cast<float>(depth_step), level);
    }

    std::vector<float> next = level;
    int corroded_cells = 0;
    for (int step = 0; step < steps; ++step) {
      // Only cells next to corrosion can change.
      const int bx0 = std::max(1, x0 - 1), by0 = std::max(1, y0 - 1);
      const int bx1 = std::min(n - 2, x1 + 1), by1 = std::min(n - 2, y1 + 1);
      for (int y = by0; y <= by1; ++y) {
        for (int x = bx0; x <= bx1; ++x) {
          const size_t i = static_cast<size_t>(y) * n + x;
          const float own = level[i];
          float sound_prob = 1.0f;  // probability that no neighbour dissolves this cell
          int deeper = 0;
          for (int k = 0; k < 8; ++k) {
            const float nb = level[i + static_cast<size_t>(kDy[k] * n + kDx[k])];
            if (nb < 0.0f) continue;
            sound_prob *= 1.0f - p_neighbour[static_cast<size_t>(k)] * suscept[i];
            if (nb > own) ++deeper;
          }
          if (own < 0.0f && sound_prob == 1.0f) continue;
          const auto r = field_rng.At4(static_cast<uint32_t>(x), static_cast<uint32_t>(y),
                                       static_cast<uint32_t>(step) + 16u);
          if (own < 0.0f) {
            if (static_cast<float>(r[0]) * kToUnit >= 1.0f - sound_prob) continue;
            corrode(x, y, static_cast<float>(0.5 * depth_step), next);
          } else {
            const double p_deepen =
                std::min(1.0, o_.deepening_probability * (0.6 + deeper / 6.0) * suscept[i]);
            if (static_cast<float>(r[1]) * kToUnit < p_deepen) {
              const double add = depth_step * rate[i] * (0.5 + static_cast<float>(r[2]) * kToUnit);
              next[i] = std::min(max_depth, static_cast<float>(own + add));
            }
          }
        }
      }
      level = next;
    }

    // Depth in cells, lightly smoothed so shading sees plausible slopes.
    float deepest = 0.0f;
    for (float v : level) deepest = std::max(deepest, v);
    const float scale =
        auto_depth && deepest > 0 ? 1.15f * static_cast<float>(max_depth_um) / deepest : 1.0f;
    cv::Mat cells(n, n, CV_32FC1);
    for (int y = 0; y < n; ++y) {
      float* row = cells.ptr<float>(y);
      for (int x = 0; x < n; ++x) {
        const float d = std::max(0.0f, level[static_cast<size_t>(y) * n + x]) * scale;
        corroded_cells += d > 0.0f;
        // Wall loss slows as the wall thins, so old corrosion flattens into a
        // floor while the young rim stays steep: a rounded bowl, not a cone.
        const float t = 1.0f - std::min(1.0f, d / static_cast<float>(max_depth_um));
        row[x] = static_cast<float>(max_depth_um) * (1.0f - t * t) +
                 std::max(0.0f, d - static_cast<float>(max_depth_um));
      }
    }
    cv::GaussianBlur(cells, cells, cv::Size(5, 5), 0.8, 0.8, cv::BORDER_CONSTANT);

    DefectInstance inst;
    const int size_px = static_cast<int>(std::lround(n * cell_px));
    inst.window =
        cv::Rect(static_cast<int>(std::lround(ctx.center_px.x - 0.5 * size_px)),
                 static_cast<int>(std::lround(ctx.center_px.y - 0.5 * size_px)), size_px, size_px);
    cv::resize(cells, inst.depth_um, cv::Size(size_px, size_px), 0, 0, cv::INTER_LINEAR);
    // Pixel-scale roughness of the corroded floor, scaled with depth so the
    // footprint's edge is unchanged.
    if (o_.roughness > 0) {
      cv::Mat floor_noise(inst.depth_um.size(), CV_32FC1, cv::Scalar(0));
      // Rotated lattices keep the grain from lining up with the pixel grid.
      image::AddValueNoise(floor_noise, 0.6, 5.0, 5.0, 0.6f, field_rng, 3);
      image::AddValueNoise(floor_noise, 1.1, 2.2, 2.2, 0.4f, field_rng, 4);
      const float amount = static_cast<float>(0.2 * o_.roughness);
      for (int y = 0; y < inst.depth_um.rows; ++y) {
        float* d = inst.depth_um.ptr<float>(y);
        const float* f = floor_noise.ptr<float>(y);
        for (int x = 0; x < inst.depth_um.cols; ++x) d[x] *= 1.0f + amount * f[x];
      }
    }
    cv::min(inst.depth_um, max_depth_um, inst.depth_um);
    DropShallow(inst.depth_um);
    inst.params = {{"max_depth_um", max_depth_um},
                   {"radius_mm", radius_mm},
                   {"nuclei", nuclei},
                   {"steps", steps},
                   {"dissolution_probability", p_dissolve},
                   {"anisotropy", anisotropy},
                   {"anisotropy_angle_deg", axis_deg},
                   {"cell_px", cell_px},
                   {"corroded_cells", corroded_cells}};
    return inst;
  }

 private:
  CorrosionOptions o_;
};

std::unique_ptr<DefectModel> MakeCorrosionModel(const recipe::Dict& dict) {
  CorrosionOptions o;
  o.max_depth_um = dict.GetDist("max_depth_um", o.max_depth_um);
  o.radius_mm = dict.GetDist("radius_mm", o.radius_mm);
  o.nuclei = dict.GetDist("nuclei", o.nuclei);
  o.nuclei_spread = dict.GetDouble("nuclei_spread", o.nuclei_spread);
  o.steps = dict.GetDist("steps", o.steps);
  o.dissolution_probability = dict.GetDist("dissolution_probability", o.dissolution_probability);
  o.deepening_probability = dict.GetDouble("deepening_probability", o.deepening_probability);
  o.depth_step_um = dict.GetDouble("depth_step_um", o.depth_step_um);
  o.anisotropy = dict.GetDist("anisotropy", o.anisotropy);
  o.anisotropy_angle_deg = dict.GetDist("anisotropy_angle_deg", o.anisotropy_angle_deg);
  o.roughness = dict.GetDouble("roughness", o.roughness);
  dict.Checked([&] { o.Check(); });
  o.tint = ParseTint(dict, "tint");
  return std::make_unique<CorrosionModel>(std::move(o));
}

}  // namespace

FF_REGISTER_DEFECT_MODEL("corrosion", MakeCorrosionModel);

}  // namespace flawforge::surface
