// The CutPaste baseline (Li et al., CVPR 2021): a region of the good image is
// cut and pasted elsewhere, either as a rectangle ("patch") or as a thin
// rotated bar ("scar"), optionally colour-jittered. The `cutpaste:` generator.
#include <algorithm>
#include <cmath>
#include <cstring>
#include <memory>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "flawforge/photo/route.h"
#include "flawforge/recipe/dict.h"
#include "flawforge/recipe/distribution.h"
#include "flawforge/util/error.h"
#include "flawforge/util/rng.h"

namespace flawforge::baselines {
namespace {

constexpr double kPi = 3.14159265358979323846;

struct CutPasteOptions {
  // Probability that a sample gets a pasted region at all.
  double anomaly_probability = 1.0;
  // Variant per sample: "patch", "scar", or {choice: [patch, scar]}.
  recipe::Distribution variant = recipe::Distribution::LabelChoice({"patch", "scar"});
  // Patch area as a fraction of the image area.
  recipe::Distribution patch_area_ratio = recipe::Distribution::Uniform(0.02, 0.15);
  // Patch aspect ratio (width / height) range [lo, hi], drawn log-uniformly.
  std::vector<double> patch_aspect_ratio = {0.3, 3.3};
  // Colour jitter strength of patches (brightness, contrast, saturation, hue); 0 = off.
  double patch_color_jitter = 0.1;
  // Scar width (short side), pixels.
  recipe::Distribution scar_width_px = recipe::Distribution::Uniform(2.0, 16.0);
  // Scar length (long side), pixels.
  recipe::Distribution scar_length_px = recipe::Distribution::Uniform(10.0, 25.0);
  // Scar rotation, degrees.
  recipe::Distribution scar_rotation_deg = recipe::Distribution::Uniform(-45.0, 45.0);
  // Colour jitter strength of scars; 0 = off.
  double scar_color_jitter = 0.1;

  // Throws flawforge::Error naming the first invalid field.
  void Check() const {
    FF_CHECK_OPTION(anomaly_probability >= 0 && anomaly_probability <= 1, "anomaly_probability",
                    "use a probability in [0, 1]");
    recipe::CheckRange(patch_area_ratio, "patch_area_ratio", 0, false, 1,
                       "use fractions in (0, 1], e.g. {uniform: [0.02, 0.15]}");
    FF_CHECK_OPTION(patch_aspect_ratio.size() == 2 && patch_aspect_ratio[0] > 0 &&
                        patch_aspect_ratio[0] <= patch_aspect_ratio[1],
                    "patch_aspect_ratio", "give [lo, hi] with 0 < lo <= hi, e.g. [0.3, 3.3]");
    FF_CHECK_OPTION(patch_color_jitter >= 0 && patch_color_jitter <= 0.5, "patch_color_jitter",
                    "use 0..0.5 (0.1 as CutPaste; 0 turns jitter off)");
    recipe::CheckRange(scar_width_px, "scar_width_px", 1, true, 4096,
                       "use widths of 1..4096 pixels, e.g. {uniform: [2, 16]}");
    recipe::CheckRange(scar_length_px, "scar_length_px", 1, true, 4096,
                       "use lengths of 1..4096 pixels, e.g. {uniform: [10, 25]}");
    FF_CHECK_OPTION(scar_color_jitter >= 0 && scar_color_jitter <= 0.5, "scar_color_jitter",
                    "use 0..0.5 (0.1 as CutPaste; 0 turns jitter off)");
  }
};

CutPasteOptions ParseCutPasteOptions(const recipe::Dict& d) {
  CutPasteOptions o;
  o.anomaly_probability = d.GetDouble("anomaly_probability", o.anomaly_probability);
  if (d.Has("variant")) o.variant = d.GetLabelDist("variant", "patch", {"patch", "scar"});
  o.patch_area_ratio = d.GetDist("patch_area_ratio", o.patch_area_ratio);
  o.patch_aspect_ratio = d.GetDoubles("patch_aspect_ratio", o.patch_aspect_ratio);
  o.patch_color_jitter = d.GetDouble("patch_color_jitter", o.patch_color_jitter);
  o.scar_width_px = d.GetDist("scar_width_px", o.scar_width_px);
  o.scar_length_px = d.GetDist("scar_length_px", o.scar_length_px);
  o.scar_rotation_deg = d.GetDist("scar_rotation_deg", o.scar_rotation_deg);
  o.scar_color_jitter = d.GetDouble("scar_color_jitter", o.scar_color_jitter);
  d.Checked([&] { o.Check(); });
  return o;
}

// Colour jitter as torchvision's ColorJitter(j, j, j, j), in a fixed order:
// brightness and contrast factors in [1 - j, 1 + j], saturation likewise
// (colour only), hue a rotation of the YIQ chroma by up to j turns. Values are
// clipped to [0, 1]. Returns the drawn factors.
nlohmann::json ColorJitter(cv::Mat* patch, double j, Rng& rng) {
  const double brightness = rng.Uniform(1.0 - j, 1.0 + j);
  const double contrast = rng.Uniform(1.0 - j, 1.0 + j);
  const double saturation = rng.Uniform(1.0 - j, 1.0 + j);
  const double hue = rng.Uniform(-j, j);
  const int channels = patch->channels();
  *patch *= brightness;
  cv::Mat gray;
  if (channels == 3) {
    cv::transform(*patch, gray, cv::Matx13f(0.114f, 0.587f, 0.299f));
  } else {
    gray = *patch;
  }
  const double mean = cv::mean(gray)[0];
  *patch = (*patch - cv::Scalar::all(mean)) * contrast + cv::Scalar::all(mean);
  if (channels == 3) {
    const float s = static_cast<float>(saturation);
    const float c = static_cast<float>(std::cos(2.0 * kPi * hue));
    const float h = static_cast<float>(std::sin(2.0 * kPi * hue));
    // BGR -> YIQ, scale and rotate the chroma, back to BGR: one 3x3 matrix.
    const cv::Matx33f to_yiq(0.114f, 0.587f, 0.299f,    //
                             -0.322f, -0.274f, 0.596f,  //
                             0.312f, -0.523f, 0.211f);
    const cv::Matx33f chroma(1, 0, 0, 0, s * c, -s * h, 0, s * h, s * c);
    const cv::Matx33f to_bgr(1.0f, -1.106f, 1.703f,   //
                             1.0f, -0.272f, -0.647f,  //
                             1.0f, 0.956f, 0.621f);
    cv::transform(*patch, *patch, to_bgr * chroma * to_yiq);
  }
  cv::min(cv::max(*patch, 0.0), 1.0, *patch);
  return {
      {"brightness", brightness}, {"contrast", contrast}, {"saturation", saturation}, {"hue", hue}};
}

nlohmann::json RectJson(const cv::Rect& r) { return {r.x, r.y, r.width, r.height}; }

class CutPasteGenerator final : public dataset::Generator {
 public:
  CutPasteGenerator(CutPasteOptions options, const dataset::GeneratorContext& context,
                    std::shared_ptr<const photo::InputSource> input)
      : options_(std::move(options)), seed_(context.seed), input_(std::move(input)) {
    FF_CHECK_MSG(input_ != nullptr, "the cutpaste generator needs an input source");
  }

  dataset::Sample Generate(int64_t index) const override {
    const photo::BaseImage base = input_->Load(index);
    dataset::Sample s;
    s.index = index;
    s.pixel_size_um = input_->options().pixel_size_um;
    s.source = base.source;
    s.encoding = base.encoding;
    s.bit_depth = base.bit_depth;
    s.params = {{"generator", "cutpaste"}, {"has_anomaly", false}};
    s.image = base.linear.clone();

    const Rng root(seed_, static_cast<uint64_t>(index), Stream::kBaseline);
    Rng decision = root.Fork(0);
    if (options_.anomaly_probability < 1.0 && !decision.Bernoulli(options_.anomaly_probability)) {
      return s;
    }
    Rng draws = root.Fork(1);
    const std::string variant = options_.variant.SampleLabel(draws);
    cv::Mat mask = cv::Mat::zeros(s.image.size(), CV_8UC1);
    nlohmann::json params = variant == "patch" ? Patch(base.linear, draws, &s.image, &mask)
                                               : Scar(base.linear, draws, &s.image, &mask);
    params["variant"] = variant;
    const std::string type = "cutpaste_" + variant;
    s.defects.push_back(
        dataset::MakeDefectRecord(0, type, mask, cv::Mat(), s.pixel_size_um, params));
    s.masks.push_back(std::move(mask));
    s.params["has_anomaly"] = true;
    s.params["variant"] = variant;
    return s;
  }

 private:
  nlohmann::json Patch(const cv::Mat& base, Rng& rng, cv::Mat* out, cv::Mat* mask) const {
    const int w_img = base.cols, h_img = base.rows;
    const double area_ratio = options_.patch_area_ratio.Sample(rng);
    const double log_aspect = rng.Uniform(std::log(options_.patch_aspect_ratio[0]),
                                          std::log(options_.patch_aspect_ratio[1]));
    const double aspect = std::exp(log_aspect);
    const double area = area_ratio * w_img * h_img;
    const int w = std::clamp(static_cast<int>(std::lround(std::sqrt(area * aspect))), 1, w_img);
    const int h = std::clamp(static_cast<int>(std::lround(std::sqrt(area / aspect))), 1, h_img);
    const cv::Rect from(rng.UniformIndex(w_img - w + 1), rng.UniformIndex(h_img - h + 1), w, h);
    const cv::Rect to(rng.UniformIndex(w_img - w + 1), rng.UniformIndex(h_img - h + 1), w, h);
    cv::Mat patch = base(from).clone();
    nlohmann::json p = {{"area_ratio", area_ratio},
                        {"aspect_ratio", aspect},
                        {"source", RectJson(from)},
                        {"target", RectJson(to)}};
    if (options_.patch_color_jitter > 0) {
      p["jitter"] = ColorJitter(&patch, options_.patch_color_jitter, rng);
    }
    patch.copyTo((*out)(to));
    (*mask)(to).setTo(255);
    return p;
  }

  nlohmann::json Scar(const cv::Mat& base, Rng& rng, cv::Mat* out, cv::Mat* mask) const {
    const int w_img = base.cols, h_img = base.rows;
    const double width = options_.scar_width_px.Sample(rng);
    const double length = options_.scar_length_px.Sample(rng);
    const double angle_deg = options_.scar_rotation_deg.Sample(rng);
    const int sw = std::clamp(static_cast<int>(std::lround(width)), 1, w_img);
    const int sl = std::clamp(static_cast<int>(std::lround(length)), 1, h_img);
    const cv::Rect from(rng.UniformIndex(w_img - sw + 1), rng.UniformIndex(h_img - sl + 1), sw, sl);
    const double a = angle_deg * kPi / 180.0;
    const double cs = std::cos(a), sn = std::sin(a);
    // Integer box of the rotated bar; the tiny slack keeps an unrotated bar at
    // exactly sw x sl (cos 0 = 1 gives bw = sw, not sw + rounding).
    const int bw = static_cast<int>(std::ceil(std::abs(sw * cs) + std::abs(sl * sn) - 1e-9));
    const int bh = static_cast<int>(std::ceil(std::abs(sw * sn) + std::abs(sl * cs) - 1e-9));
    const int x0 = rng.UniformIndex(std::max(1, w_img - bw + 1));
    const int y0 = rng.UniformIndex(std::max(1, h_img - bh + 1));
    const double cx = x0 + 0.5 * bw, cy = y0 + 0.5 * bh;
    cv::Mat bar = base(from).clone();
    nlohmann::json p = {{"width_px", width},
                        {"length_px", length},
                        {"angle_deg", angle_deg},
                        {"source", RectJson(from)},
                        {"target_center", {cx, cy}}};
    if (options_.scar_color_jitter > 0) {
      p["jitter"] = ColorJitter(&bar, options_.scar_color_jitter, rng);
    }
    // Each target pixel whose centre falls inside the rotated bar takes the
    // bar pixel it maps back onto (nearest: no new values, exact mask).
    const size_t px_bytes = base.elemSize();
    for (int y = y0; y < std::min(h_img, y0 + bh); ++y) {
      for (int x = x0; x < std::min(w_img, x0 + bw); ++x) {
        const double dx = x + 0.5 - cx, dy = y + 0.5 - cy;
        const double u = cs * dx + sn * dy + 0.5 * sw;
        const double v = -sn * dx + cs * dy + 0.5 * sl;
        if (u < 0 || u >= sw || v < 0 || v >= sl) continue;
        const int bu = std::min(static_cast<int>(u), sw - 1);
        const int bv = std::min(static_cast<int>(v), sl - 1);
        std::memcpy(out->ptr(y, x), bar.ptr(bv, bu), px_bytes);
        mask->at<uint8_t>(y, x) = 255;
      }
    }
    return p;
  }

  CutPasteOptions options_;
  uint64_t seed_;
  std::shared_ptr<const photo::InputSource> input_;
};

std::unique_ptr<dataset::Generator> MakeCutPasteGenerator(
    const recipe::Dict& section, const dataset::GeneratorContext& context,
    std::shared_ptr<const photo::InputSource> input) {
  return std::make_unique<CutPasteGenerator>(ParseCutPasteOptions(section), context,
                                             std::move(input));
}

}  // namespace

FF_REGISTER_PHOTO_GENERATOR("cutpaste", MakeCutPasteGenerator);

}  // namespace flawforge::baselines
