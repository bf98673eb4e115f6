#include "flawforge/routes/baselines/draem.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <functional>
#include <limits>
#include <memory>
#include <opencv2/imgproc.hpp>

#include "flawforge/image/io.h"
#include "flawforge/photo/route.h"
#include "flawforge/util/error.h"

namespace flawforge::baselines {

const std::vector<std::string>& DraemOpNames() {
  static const std::vector<std::string> names = {"brightness", "gamma",     "invert",
                                                 "solarize",   "posterize", "rotate90"};
  return names;
}

namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr int kBlock = 8;  // see perlin.cc: fixed inner loops vectorise at -O2

// Sub-streams of the Rng given to DraemAugment.
constexpr uint64_t kSubDecision = 0, kSubDraws = 1, kSubNoise = 2;

int ClampToInt(int64_t v) {
  return static_cast<int>(
      std::clamp<int64_t>(v, std::numeric_limits<int>::min(), std::numeric_limits<int>::max()));
}

bool IsKnownOp(const std::string& name) {
  const auto& names = DraemOpNames();
  return std::find(names.begin(), names.end(), name) != names.end();
}

// Texture augmentations are value maps on 8-bit codes (as imgaug applies them
// to uint8 images in DRAEM), except rotate90, which commutes with them. So the
// whole chain is one 256-entry table per channel plus an optional rotation,
// and the texture is touched once instead of once per op.
struct TextureOps {
  std::array<std::array<double, 256>, 3> code{};  // per channel, code -> code
  int rotate_quarters = 0;
  nlohmann::json params = nlohmann::json::array();
};

TextureOps DrawTextureOps(const DraemOptions& o, Rng& rng) {
  TextureOps t;
  for (auto& ch : t.code) {
    for (int v = 0; v < 256; ++v) ch[static_cast<size_t>(v)] = v;
  }
  // Distinct ops in random order: a partial Fisher-Yates shuffle.
  std::vector<std::string> pool = o.augment_ops;
  for (int k = 0; k < o.num_augment_ops; ++k) {
    const size_t pick = k + rng.UniformInt(pool.size() - static_cast<size_t>(k));
    std::swap(pool[static_cast<size_t>(k)], pool[pick]);
    const std::string& op = pool[static_cast<size_t>(k)];
    nlohmann::json p = {{"op", op}};
    std::function<double(double, int)> f;
    if (op == "brightness") {
      const double mul = rng.Uniform(0.8, 1.2), add = rng.Uniform(-30.0, 30.0);
      p["mul"] = mul;
      p["add"] = add;
      f = [=](double v, int) { return v * mul + add; };
    } else if (op == "gamma") {
      // Per channel, as DRAEM's GammaContrast(per_channel=True).
      std::array<double, 3> g{};
      for (double& x : g) x = rng.Uniform(0.5, 2.0);
      p["gamma"] = g;
      f = [=](double v, int c) { return 255.0 * std::pow(v / 255.0, g[static_cast<size_t>(c)]); };
    } else if (op == "invert") {
      f = [](double v, int) { return 255.0 - v; };
    } else if (op == "solarize") {
      const double threshold = rng.Uniform(32.0, 128.0);
      p["threshold"] = threshold;
      f = [=](double v, int) { return v >= threshold ? 255.0 - v : v; };
    } else if (op == "posterize") {
      const int bits = 1 + static_cast<int>(rng.UniformInt(7));
      p["bits"] = bits;
      const int keep = (0xFF << (8 - bits)) & 0xFF;
      f = [=](double v, int) { return static_cast<double>(static_cast<int>(v) & keep); };
    } else {  // rotate90
      t.rotate_quarters = 1 + static_cast<int>(rng.UniformInt(3));
      p["quarters"] = t.rotate_quarters;
    }
    if (f) {
      for (int c = 0; c < 3; ++c) {
        for (double& v : t.code[static_cast<size_t>(c)]) {
          // Round and clip after each op, as a uint8 pipeline does.
          v = std::clamp(std::round(f(v, c)), 0.0, 255.0);
        }
      }
    }
    t.params.push_back(std::move(p));
  }
  return t;
}

// out = m ? (1 - beta) tex + beta base : base, which is the DRAEM blend
// base (1 - m) + (1 - beta) tex m + beta base m for a binary m, evaluated so
// that pixels outside the mask are copied bit for bit.
void BlendRow(int n, const float* __restrict base, const float* __restrict tex,
              const float* __restrict m, float beta, float* __restrict out) {
  const float keep = 1.0f - beta;
  int x = 0;
  for (; x + kBlock <= n; x += kBlock) {
    for (int k = 0; k < kBlock; ++k) {
      const int i = x + k;
      const float mixed = keep * tex[i] + beta * base[i];
      out[i] = m[i] != 0.0f ? mixed : base[i];
    }
  }
  for (; x < n; ++x) {
    const float mixed = keep * tex[x] + beta * base[x];
    out[x] = m[x] != 0.0f ? mixed : base[x];
  }
}

// The 0 / 255 mask row as 0 / 1 floats, repeated for each channel.
void ExpandMaskRow(int w, int channels, const uint8_t* __restrict m, float* __restrict out) {
  if (channels == 1) {
    for (int x = 0; x < w; ++x) out[x] = m[x] != 0 ? 1.0f : 0.0f;
    return;
  }
  for (int x = 0; x < w; ++x) {
    const float v = m[x] != 0 ? 1.0f : 0.0f;
    for (int c = 0; c < channels; ++c) out[x * channels + c] = v;
  }
}

}  // namespace

void DraemOptions::Check() const {
  FF_CHECK_OPTION(anomaly_probability >= 0 && anomaly_probability <= 1, "anomaly_probability",
                  "use a probability in [0, 1] (DRAEM trains with 0.5)");
  recipe::CheckRange(scale_exponent, "scale_exponent", 0, true, 10,
                     "use exponents in 0..10 (2^e noise cells across the image), e.g. "
                     "{choice: [0, 1, 2, 3, 4, 5]}");
  FF_CHECK_OPTION(threshold > -1 && threshold < 1, "threshold",
                  "use a value in (-1, 1): the noise lies in [-1, 1]; DRAEM uses 0.5");
  recipe::CheckRange(beta, "beta", 0, true, 1, "use values in [0, 1], e.g. {uniform: [0, 0.8]}");
  FF_CHECK_OPTION(!anomaly_source.empty(), "anomaly_source",
                  "use input, procedural, or a folder or glob of texture images");
  FF_CHECK_OPTION(anomaly_color_space == "srgb" || anomaly_color_space == "linear",
                  "anomaly_color_space", "use srgb or linear");
  for (size_t i = 0; i < augment_ops.size(); ++i) {
    FF_CHECK_OPTION(IsKnownOp(augment_ops[i]), "augment_ops",
                    "use names from brightness, gamma, invert, solarize, posterize, rotate90");
    FF_CHECK_OPTION(std::count(augment_ops.begin(), augment_ops.end(), augment_ops[i]) == 1,
                    "augment_ops", "name each augmentation once");
  }
  FF_CHECK_OPTION(num_augment_ops >= 0 && num_augment_ops <= static_cast<int>(augment_ops.size()),
                  "num_augment_ops", "use 0 up to the number of augment_ops (DRAEM: 3)");
  FF_CHECK_OPTION(min_component_area_px >= 0, "min_component_area_px",
                  "use a pixel count >= 0 (0 keeps every component)");
}

DraemOptions ParseDraemOptions(const recipe::Dict& dict, const std::string& base_dir) {
  DraemOptions o;
  o.anomaly_probability = dict.GetDouble("anomaly_probability", o.anomaly_probability);
  o.scale_exponent = dict.GetDist("scale_exponent", o.scale_exponent);
  o.rotation_deg = dict.GetDist("rotation_deg", o.rotation_deg);
  o.threshold = dict.GetDouble("threshold", o.threshold);
  o.beta = dict.GetDist("beta", o.beta);
  o.anomaly_source = dict.GetString("anomaly_source", o.anomaly_source);
  o.anomaly_color_space =
      dict.GetEnum("anomaly_color_space", o.anomaly_color_space, {"srgb", "linear"});
  o.augment_ops = dict.GetStrings("augment_ops", o.augment_ops);
  o.num_augment_ops = ClampToInt(dict.GetInt("num_augment_ops", o.num_augment_ops));
  o.min_component_area_px =
      ClampToInt(dict.GetInt("min_component_area_px", o.min_component_area_px));
  dict.Checked([&] { o.Check(); });
  if (o.anomaly_source != "input" && o.anomaly_source != "procedural" && !base_dir.empty() &&
      !std::filesystem::path(o.anomaly_source).is_absolute()) {
    o.anomaly_source =
        (std::filesystem::path(base_dir) / o.anomaly_source).lexically_normal().string();
  }
  return o;
}

bool DraemDrawsAnomaly(const DraemOptions& options, const Rng& rng) {
  if (options.anomaly_probability >= 1.0) return true;
  Rng decision = rng.Fork(kSubDecision);
  return decision.Bernoulli(options.anomaly_probability);
}

DraemResult DraemAugment(const cv::Mat& base, const cv::Mat& texture, const DraemOptions& o,
                         const Rng& rng, const cv::Mat& roi, DraemScratch* scratch) {
  FF_CHECK(base.type() == CV_32FC1 || base.type() == CV_32FC3);
  DraemScratch local;
  DraemScratch& s = scratch != nullptr ? *scratch : local;
  const cv::Size size = base.size();
  const int channels = base.channels();
  DraemResult r;
  auto unchanged = [&] {
    r.has_anomaly = false;
    r.image = base.clone();
    r.mask = cv::Mat::zeros(size, CV_8UC1);
    r.labels.release();
    r.components.clear();
    r.texture.release();
    r.params["has_anomaly"] = false;
    return r;
  };
  if (!DraemDrawsAnomaly(o, rng)) return unchanged();

  Rng draws = rng.Fork(kSubDraws);
  const int ex = static_cast<int>(o.scale_exponent.SampleInt(draws));
  const int ey = static_cast<int>(o.scale_exponent.SampleInt(draws));
  const double angle_deg = o.rotation_deg.Sample(draws);
  const float beta = static_cast<float>(o.beta.Sample(draws));
  const TextureOps ops = DrawTextureOps(o, draws);
  r.params = {{"has_anomaly", true},      {"scale_exponents", {ex, ey}},
              {"angle_deg", angle_deg},   {"beta", static_cast<double>(beta)},
              {"threshold", o.threshold}, {"ops", ops.params}};

  PerlinNoise(size, 1 << ex, 1 << ey, angle_deg * kPi / 180.0, rng.Fork(kSubNoise), &s.noise,
              &s.perlin);
  cv::compare(s.noise, o.threshold, s.mask, cv::CMP_GT);
  r.mask = s.mask;
  if (!roi.empty()) cv::bitwise_and(r.mask, roi, r.mask);
  const int num_labels =
      cv::connectedComponentsWithStats(r.mask, s.labels, s.stats, s.centroids, 8, CV_32S);
  r.labels = s.labels;
  for (int label = 1; label < num_labels; ++label) {
    const int* st = s.stats.ptr<int>(label);
    const cv::Rect box(st[cv::CC_STAT_LEFT], st[cv::CC_STAT_TOP], st[cv::CC_STAT_WIDTH],
                       st[cv::CC_STAT_HEIGHT]);
    const int area = st[cv::CC_STAT_AREA];
    if (area >= o.min_component_area_px) {
      r.components.push_back({label, box, area});
      continue;
    }
    // Too small to be a useful defect: remove it from the mask and labels, so
    // the image never changes where no mask says so.
    for (int y = box.y; y < box.y + box.height; ++y) {
      int* l = r.labels.ptr<int>(y);
      uint8_t* m = r.mask.ptr<uint8_t>(y);
      for (int x = box.x; x < box.x + box.width; ++x) {
        if (l[x] == label) {
          l[x] = 0;
          m[x] = 0;
        }
      }
    }
  }
  if (r.components.empty()) {
    nlohmann::json drawn = r.params;
    unchanged();
    r.params = std::move(drawn);
    r.params["has_anomaly"] = false;
    return r;
  }

  // The texture: matching channels, rotated, resized, then the op table
  // (which also decodes sRGB to linear) in one cv::LUT pass.
  FF_CHECK(!texture.empty() && texture.depth() == CV_8U &&
           (texture.channels() == 1 || texture.channels() == 3));
  const cv::Mat* t = &texture;
  if (texture.channels() != channels) {
    cv::cvtColor(texture, s.texture8, channels == 1 ? cv::COLOR_BGR2GRAY : cv::COLOR_GRAY2BGR);
    t = &s.texture8;
  }
  cv::Mat rotated;
  if (ops.rotate_quarters != 0) {
    static constexpr cv::RotateFlags kRotations[] = {cv::ROTATE_90_CLOCKWISE, cv::ROTATE_180,
                                                     cv::ROTATE_90_COUNTERCLOCKWISE};
    cv::rotate(*t, rotated, kRotations[ops.rotate_quarters - 1]);
    t = &rotated;
  }
  if (t->size() != size) {
    cv::resize(*t, s.resized8, size, 0, 0, cv::INTER_LINEAR);
    t = &s.resized8;
  }
  s.lut.resize(static_cast<size_t>(256) * channels);
  for (int v = 0; v < 256; ++v) {
    for (int c = 0; c < channels; ++c) {
      const double code = ops.code[static_cast<size_t>(c)][static_cast<size_t>(v)];
      s.lut[static_cast<size_t>(v) * channels + c] =
          image::SrgbToLinear(static_cast<float>(code / 255.0));
    }
  }
  const cv::Mat lut(1, 256, CV_32FC(channels), s.lut.data());
  cv::LUT(*t, lut, s.texture);
  r.texture = s.texture;

  r.has_anomaly = true;
  r.image.create(size, base.type());
  const int n = size.width * channels;
  s.mask_row.resize(static_cast<size_t>(n));
  float* mrow = s.mask_row.data();
  for (int y = 0; y < size.height; ++y) {
    ExpandMaskRow(size.width, channels, r.mask.ptr<uint8_t>(y), mrow);
    BlendRow(n, base.ptr<float>(y), r.texture.ptr<float>(y), mrow, beta, r.image.ptr<float>(y));
  }
  return r;
}

cv::Mat DraemProceduralTexture(cv::Size size, int channels, const Rng& rng) {
  FF_CHECK(channels == 1 || channels == 3);
  Rng draws = rng.Fork(0);
  const int res = 2 << draws.UniformInt(3);  // 2, 4 or 8 cells at the coarsest octave
  const double angle = draws.Uniform(0.0, kPi);
  std::vector<cv::Mat> planes(static_cast<size_t>(channels));
  PerlinScratch scratch;
  cv::Mat octave;
  for (int c = 0; c < channels; ++c) {
    cv::Mat acc = cv::Mat::zeros(size, CV_32FC1);
    double amplitude = 1.0;
    for (int k = 0; k < 4; ++k) {
      PerlinNoise(size, res << k, res << k, angle, rng.Fork(16 + 4 * c + k), &octave, &scratch);
      cv::scaleAdd(octave, amplitude, acc, acc);
      amplitude *= 0.5;
    }
    const double mean = draws.Uniform(0.2, 0.8), contrast = draws.Uniform(0.15, 0.4);
    acc.convertTo(planes[static_cast<size_t>(c)], CV_8U, 255.0 * contrast, 255.0 * mean);
  }
  cv::Mat out;
  cv::merge(planes, out);
  return out;
}

namespace {

// The `draem:` generator: base image from the input, texture from the anomaly
// source, one mask and record per kept component.
class DraemGenerator final : public dataset::Generator {
 public:
  DraemGenerator(DraemOptions options, std::vector<std::string> files,
                 const dataset::GeneratorContext& context,
                 std::shared_ptr<const photo::InputSource> input)
      : options_(std::move(options)),
        files_(std::move(files)),
        seed_(context.seed),
        input_(std::move(input)) {
    FF_CHECK_MSG(input_ != nullptr, "the draem generator needs an input source");
  }

  dataset::Sample Generate(int64_t index) const override {
    const photo::BaseImage base = input_->Load(index);
    const Rng root(seed_, static_cast<uint64_t>(index), Stream::kBaseline);
    const Rng augment = root.Fork(1);
    cv::Mat texture;
    std::string texture_source;
    if (DraemDrawsAnomaly(options_, augment)) {
      texture = LoadTexture(index, base, root.Fork(2), &texture_source);
    }
    // One scratch per worker thread: buffers are reused across samples.
    thread_local DraemScratch scratch;
    DraemResult r = DraemAugment(base.linear, texture, options_, augment, base.roi, &scratch);

    dataset::Sample s;
    s.index = index;
    s.image = std::move(r.image);
    s.pixel_size_um = input_->options().pixel_size_um;
    s.source = base.source;
    s.encoding = base.encoding;
    s.bit_depth = base.bit_depth;
    s.params = r.params;
    s.params["generator"] = "draem";
    if (r.has_anomaly) s.params["texture"] = texture_source;
    for (size_t k = 0; k < r.components.size(); ++k) {
      const DraemComponent& comp = r.components[k];
      cv::Mat mask = cv::Mat::zeros(s.image.size(), CV_8UC1);
      cv::Mat inside = mask(comp.bbox);
      cv::compare(r.labels(comp.bbox), comp.label, inside, cv::CMP_EQ);
      // The record is built on the box alone (same area, no full-image scan).
      dataset::DefectRecord rec = dataset::MakeDefectRecord(static_cast<int>(k), "draem", inside,
                                                            cv::Mat(), s.pixel_size_um, r.params);
      rec.bbox.x += comp.bbox.x;
      rec.bbox.y += comp.bbox.y;
      s.masks.push_back(std::move(mask));
      s.defects.push_back(std::move(rec));
    }
    return s;
  }

 private:
  cv::Mat LoadTexture(int64_t index, const photo::BaseImage& base, Rng rng,
                      std::string* source) const {
    const int channels = base.linear.channels();
    if (options_.anomaly_source == "procedural") {
      *source = "procedural";
      return DraemProceduralTexture(base.linear.size(), channels, rng);
    }
    cv::Mat linear;
    if (options_.anomaly_source == "input") {
      // Another base image: a different file where there are several, else a
      // fresh built-in surface (any other index).
      const size_t n = input_->files().size();
      int64_t other = index;
      if (input_->builtin()) {
        other = index + 1 + static_cast<int64_t>(rng.UniformInt(uint64_t{1} << 40));
      } else if (n > 1) {
        other = index + 1 + static_cast<int64_t>(rng.UniformInt(n - 1));
      }
      const photo::BaseImage b = input_->Load(other);
      linear = b.linear;
      *source = "input:" + b.source;
    } else {
      const std::string& path = files_[rng.UniformInt(files_.size())];
      linear = image::ReadLinear(path, options_.anomaly_color_space == "linear"
                                           ? image::ColorSpace::kLinear
                                           : image::ColorSpace::kSrgb);
      *source = path;
    }
    return image::ToFixed(linear, 8, image::ColorSpace::kSrgb);
  }

  DraemOptions options_;
  std::vector<std::string> files_;
  uint64_t seed_;
  std::shared_ptr<const photo::InputSource> input_;
};

std::unique_ptr<dataset::Generator> MakeDraemGenerator(
    const recipe::Dict& section, const dataset::GeneratorContext& context,
    std::shared_ptr<const photo::InputSource> input) {
  DraemOptions options = ParseDraemOptions(section, context.base_dir);
  std::vector<std::string> files;
  if (options.anomaly_source != "input" && options.anomaly_source != "procedural") {
    try {
      files = photo::ResolveImages(options.anomaly_source);
    } catch (const Error& e) {
      throw Error(e.what_text() + " (" + options.anomaly_source + ")",
                  section.LocationOf("anomaly_source"),
                  "give input, procedural, or a folder or glob of texture images");
    }
  }
  return std::make_unique<DraemGenerator>(std::move(options), std::move(files), context,
                                          std::move(input));
}

}  // namespace

FF_REGISTER_PHOTO_GENERATOR("draem", MakeDraemGenerator);

}  // namespace flawforge::baselines
