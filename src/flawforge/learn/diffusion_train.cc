// `flawforge train-generator`: route 3's two training stages and the critic
// (learn/diffusion.h).
//
// Every random draw of step s (which photo, where, the mask, flips, jitter,
// noise level, noise) comes from Rng(seed, s, ...), so that a run resumed from
// a checkpoint takes the same steps as one that was never interrupted.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <opencv2/imgproc.hpp>

#include "flawforge/dataset/real_defects.h"
#include "flawforge/image/io.h"
#include "flawforge/learn/diffusion.h"
#include "flawforge/learn/diffusion_masks.h"
#include "flawforge/learn/diffusion_net.h"
#include "flawforge/learn/models.h"
#include "flawforge/learn/train_internal.h"
#include "flawforge/metrics/compare.h"
#include "flawforge/util/error.h"
#include "flawforge/util/file.h"
#include "flawforge/util/log.h"
#include "flawforge/util/progress.h"
#include "flawforge/util/rng.h"
#include "flawforge/util/thread_pool.h"

namespace flawforge::learn {
namespace fs = std::filesystem;
using nlohmann::json;

void GeneratorTrainOptions::Check() const {
  FF_CHECK_OPTION(!good.empty(), "good", "give a folder or quoted glob of good photos (--good)");
  FF_CHECK_OPTION(!defects.empty(), "defects",
                  "give a folder of real defect photos with masks (--defects)");
  FF_CHECK_OPTION(!output_dir.empty(), "output_dir", "give the model folder to write (-o)");
  FF_CHECK_OPTION(!mults.empty() && mults.size() <= 5, "mults", "use 1 to 5 levels, e.g. 1,2,4");
  for (int m : mults) FF_CHECK_OPTION(m >= 1 && m <= 16, "mults", "use factors 1..16");
  FF_CHECK_OPTION(base_channels >= 8 && base_channels <= 512 && base_channels % 8 == 0,
                  "base_channels", "use a multiple of 8 in 8..512 (group norm of 8 groups)");
  const int multiple = 1 << (static_cast<int>(mults.size()) - 1);
  FF_CHECK_OPTION(crop >= 16 && crop <= 1024 && crop % multiple == 0, "crop",
                  "use 16..1024 pixels, a multiple of 2^(levels - 1)");
  FF_CHECK_OPTION(batch_size >= 1 && batch_size <= 1024, "batch_size", "use 1..1024 crops");
  FF_CHECK_OPTION(surface_steps >= 0 && defect_steps >= 1 && critic_steps >= 1,
                  "surface_steps / defect_steps / critic_steps",
                  "use step counts >= 0 (surface) and >= 1 (defects, critic)");
  FF_CHECK_OPTION(lr > 0 && lr < 1, "lr", "use a learning rate in (0, 1), e.g. 5e-4");
  FF_CHECK_OPTION(warmup_steps >= 0, "warmup_steps", "use a step count >= 0");
  FF_CHECK_OPTION(surface_share >= 0 && surface_share < 1, "surface_share",
                  "use a share in [0, 1)");
  FF_CHECK_OPTION(outside_weight >= 0 && outside_weight <= 1, "outside_weight",
                  "use a weight in [0, 1]");
  FF_CHECK_OPTION(ema_decay >= 0 && ema_decay < 1, "ema_decay",
                  "use a decay in [0, 1), e.g. 0.999");
  FF_CHECK_OPTION(grow_px >= 0 && grow_px <= 32, "grow_px", "use 0..32 pixels");
  FF_CHECK_OPTION(brightness_jitter >= 0 && brightness_jitter <= 0.5, "brightness_jitter",
                  "use 0..0.5");
  FF_CHECK_OPTION(contrast_jitter >= 0 && contrast_jitter <= 0.9, "contrast_jitter", "use 0..0.9");
  FF_CHECK_OPTION(channels == 0 || channels == 1 || channels == 3, "channels",
                  "use 1 (grey), 3 (colour) or 0 (from the photos)");
  FF_CHECK_OPTION(threads >= 0, "threads", "use a thread count >= 0 (0 = all cores)");
  FF_CHECK_OPTION(device == "cpu" || device == "cuda", "device", "use cpu or cuda");
  FF_CHECK_OPTION(checkpoint_every >= 1, "checkpoint_every", "use a step count >= 1");
  FF_CHECK_OPTION(max_steps_this_run >= 0, "max_steps_this_run", "use 0 (no limit) or more");
}

GeneratorTrainOptions ApplyGeneratorPreset(const std::string& preset, GeneratorTrainOptions o) {
  if (preset == "cpu") {
    const GeneratorTrainOptions d;
    o.crop = d.crop;
    o.base_channels = d.base_channels;
    o.mults = d.mults;
    o.batch_size = d.batch_size;
    o.surface_steps = d.surface_steps;
    o.defect_steps = d.defect_steps;
    o.critic_steps = d.critic_steps;
  } else if (preset == "quality") {
    o.crop = 96;
    o.base_channels = 64;
    o.mults = {1, 2, 4, 4};
    o.batch_size = 16;
    o.surface_steps = 12000;
    o.defect_steps = 24000;
    o.critic_steps = 3000;
  } else {
    throw Error("unknown train-generator preset '" + preset + "'", {}, "use cpu or quality");
  }
  o.preset = preset;
  return o;
}

namespace {

void Info(const std::string& s) { LogLine(LogLevel::kInfo, s); }

// Sub-streams of a step's Rng.
constexpr uint32_t kStepStream = static_cast<uint32_t>(Stream::kUser) + 20;
constexpr uint32_t kInitStream = static_cast<uint32_t>(Stream::kUser) + 21;

// A photo in [0, 1] code units (CV_32FC1 / 3) and, for a defect, its mask
// grown by grow_px and the mask's pixels.
struct Photo {
  cv::Mat pixels;
  cv::Mat mask;
  std::vector<cv::Point> mask_points;
  int type = 0;  // 1..K for defects
};

cv::Mat ToChannels(cv::Mat m, int channels) {
  if (m.channels() == channels) return m;
  cv::Mat out;
  cv::cvtColor(m, out, channels == 1 ? cv::COLOR_BGR2GRAY : cv::COLOR_GRAY2BGR);
  return out;
}

// The photo in code units: 8/16-bit scaled to [0, 1], no transfer curve (the
// model works on the values as recorded).
cv::Mat ReadCode(const std::string& path, int channels) {
  return ToChannels(image::ReadLinear(path, image::ColorSpace::kLinear), channels);
}

cv::Mat Grow(const cv::Mat& mask, int px) {
  if (px <= 0) return mask.clone();
  cv::Mat out;
  cv::dilate(mask, out,
             cv::getStructuringElement(cv::MORPH_ELLIPSE, cv::Size(2 * px + 1, 2 * px + 1)));
  return out;
}

// The crop of `m` at `rect`, mirrored at the photo's border where it reaches past it.
cv::Mat CropReflect(const cv::Mat& m, const cv::Rect& rect, int border) {
  const cv::Rect whole(0, 0, m.cols, m.rows);
  const cv::Rect inside = rect & whole;
  if (inside == rect) return m(rect).clone();
  cv::Mat out;
  cv::copyMakeBorder(m(inside), out, inside.y - rect.y, rect.br().y - inside.br().y,
                     inside.x - rect.x, rect.br().x - inside.br().x, border);
  if (out.size() != rect.size()) cv::resize(out, out, rect.size(), 0, 0, cv::INTER_NEAREST);
  return out;
}

// A crop's top-left so that an S-side crop lies in the photo where it can,
// centred on `c` (clamped).
int Start(double c, int side, int extent) {
  const int s = static_cast<int>(std::lround(c - 0.5 * side));
  if (extent <= side) return (extent - side) / 2;
  return std::clamp(s, 0, extent - side);
}

// One training crop: pixels (HWC floats), mask (0/1 floats), type.
struct Crop {
  cv::Mat pixels, mask;
  int type = 0;
};

class Trainer {
 public:
  // `mask_types[i]` is the type index (0..K-1) of masks[i]; `by_type[k]` the
  // defects of type k.
  Trainer(const GeneratorTrainOptions& o, std::vector<Photo> good, std::vector<Photo> defects,
          std::vector<TrainingMask> masks, std::vector<int> mask_types,
          std::vector<std::vector<int>> by_type)
      : o_(o),
        good_(std::move(good)),
        defects_(std::move(defects)),
        masks_(std::move(masks)),
        mask_types_(std::move(mask_types)),
        by_type_(std::move(by_type)) {}

  // A crop of a good photo with a random mask (type 0).
  Crop SurfaceCrop(Rng& rng) const {
    const Photo& p = good_[rng.UniformInt(good_.size())];
    const int s = o_.crop;
    const cv::Rect r(Start(rng.Uniform(0, p.pixels.cols), s, p.pixels.cols),
                     Start(rng.Uniform(0, p.pixels.rows), s, p.pixels.rows), s, s);
    Crop c;
    c.pixels = CropReflect(p.pixels, r, cv::BORDER_REFLECT_101);
    c.mask = RandomMask(c.pixels.size(), masks_, rng);
    Augment(c, rng);
    return c;
  }

  // A crop around a defect of a type drawn uniformly, its grown mask, type 1..K.
  Crop DefectCrop(Rng& rng) const {
    const std::vector<int>& of_type = by_type_[rng.UniformInt(by_type_.size())];
    const Photo& p = defects_[static_cast<size_t>(of_type[rng.UniformInt(of_type.size())])];
    const cv::Point q = p.mask_points[rng.UniformInt(p.mask_points.size())];
    const int s = o_.crop;
    const double jitter = 0.25 * s;
    const cv::Rect r(Start(q.x + rng.Uniform(-jitter, jitter), s, p.pixels.cols),
                     Start(q.y + rng.Uniform(-jitter, jitter), s, p.pixels.rows), s, s);
    Crop c;
    c.pixels = CropReflect(p.pixels, r, cv::BORDER_REFLECT_101);
    c.mask = CropReflect(p.mask, r, cv::BORDER_CONSTANT);
    c.type = p.type;
    Augment(c, rng);
    return c;
  }

  // A good crop under a warped training mask, as the critic's negative, with
  // the type of that mask.
  Crop NegativeCrop(Rng& rng) const {
    Crop c = SurfaceCrop(rng);
    const size_t pick = rng.UniformInt(masks_.size());
    TrainingMask free = masks_[pick];
    free.left = free.right = free.top = free.bottom = false;
    const WarpedMask w = WarpMask(free, MaskWarpOptions{}, rng);
    c.mask = cv::Mat::zeros(c.pixels.size(), CV_8UC1);
    const cv::Point at(static_cast<int>(rng.Uniform(0, c.mask.cols)) - w.mask.cols / 2,
                       static_cast<int>(rng.Uniform(0, c.mask.rows)) - w.mask.rows / 2);
    const cv::Rect dst = cv::Rect(at, w.mask.size()) & cv::Rect(0, 0, c.mask.cols, c.mask.rows);
    if (!dst.empty()) w.mask(dst - at).copyTo(c.mask(dst));
    if (cv::countNonZero(c.mask) == 0) c.mask = RandomMask(c.pixels.size(), {}, rng);
    c.type = 1 + mask_types_[pick];
    return c;
  }

  // Stacks crops into (x0, mask, type) tensors.
  static void Stack(const std::vector<Crop>& crops, int channels, torch::Tensor* x0,
                    torch::Tensor* mask, torch::Tensor* type) {
    const int64_t n = static_cast<int64_t>(crops.size());
    const int h = crops[0].pixels.rows, w = crops[0].pixels.cols;
    *x0 = torch::empty({n, h, w, channels}, torch::kFloat32);
    *mask = torch::empty({n, 1, h, w}, torch::kFloat32);
    *type = torch::empty({n}, torch::kInt64);
    float* xp = x0->data_ptr<float>();
    float* mp = mask->data_ptr<float>();
    for (int64_t i = 0; i < n; ++i) {
      const Crop& c = crops[static_cast<size_t>(i)];
      for (int y = 0; y < h; ++y) {
        std::copy_n(c.pixels.ptr<float>(y), w * channels,
                    xp + (i * h + y) * static_cast<int64_t>(w) * channels);
        const uint8_t* m = c.mask.ptr<uint8_t>(y);
        for (int x = 0; x < w; ++x) mp[(i * h + y) * w + x] = m[x] > 127 ? 1.0f : 0.0f;
      }
      type->data_ptr<int64_t>()[i] = c.type;
    }
    *x0 = (x0->permute({0, 3, 1, 2}) * 2.0 - 1.0).contiguous();
  }

 private:
  void Augment(Crop& c, Rng& rng) const {
    const uint32_t bits = rng.NextU32();
    if (o_.flip && (bits & 1u) != 0) {
      cv::flip(c.pixels, c.pixels, 1);
      cv::flip(c.mask, c.mask, 1);
    }
    if (o_.flip && (bits & 2u) != 0) {
      cv::flip(c.pixels, c.pixels, 0);
      cv::flip(c.mask, c.mask, 0);
    }
    const double gain = 1.0 + rng.Uniform(-o_.contrast_jitter, o_.contrast_jitter);
    const double shift = rng.Uniform(-o_.brightness_jitter, o_.brightness_jitter);
    const cv::Scalar mean = cv::mean(c.pixels);
    cv::Mat out;
    c.pixels.convertTo(out, c.pixels.type(), gain, 0.0);
    out += cv::Scalar::all(shift) + mean * (1.0 - gain);
    c.pixels = cv::min(cv::max(out, 0.0), 1.0);
  }

  const GeneratorTrainOptions& o_;
  std::vector<Photo> good_, defects_;
  std::vector<TrainingMask> masks_;
  std::vector<int> mask_types_;
  std::vector<std::vector<int>> by_type_;
};

// The options a checkpoint must share with the run that resumes it.
json Fingerprint(const GeneratorTrainOptions& o) {
  return {{"good", o.good},
          {"defects", o.defects},
          {"crop", o.crop},
          {"base_channels", o.base_channels},
          {"mults", o.mults},
          {"batch_size", o.batch_size},
          {"surface_steps", o.surface_steps},
          {"defect_steps", o.defect_steps},
          {"critic_steps", o.critic_steps},
          {"lr", o.lr},
          {"warmup_steps", o.warmup_steps},
          {"surface_share", o.surface_share},
          {"outside_weight", o.outside_weight},
          {"ema_decay", o.ema_decay},
          {"grow_px", o.grow_px},
          {"flip", o.flip},
          {"brightness_jitter", o.brightness_jitter},
          {"contrast_jitter", o.contrast_jitter},
          {"channels", o.channels},
          {"seed", o.seed}};
}

void SaveArchive(torch::serialize::OutputArchive& ar, const fs::path& path) {
  WriteTorchFileAtomic([&](std::ostream& os) { ar.save_to(os); }, path);
}

json ToJson(const GeneratorLogEntry& e) {
  return {{"stage", e.stage},
          {"step", e.step},
          {"lr", e.lr},
          {"loss", e.loss},
          {"steps_per_second", e.steps_per_second}};
}

GeneratorLogEntry LogFromJson(const json& j) {
  GeneratorLogEntry e;
  e.stage = j.at("stage").get<std::string>();
  e.step = j.at("step").get<int64_t>();
  e.lr = j.at("lr").get<double>();
  e.loss = j.at("loss").get<double>();
  e.steps_per_second = j.at("steps_per_second").get<double>();
  return e;
}

}  // namespace

GeneratorTrainResult TrainGenerator(const GeneratorTrainOptions& o) {
  o.Check();
  const auto start = std::chrono::steady_clock::now();
  const fs::path out(o.output_dir);
  std::error_code ec;
  const bool has_checkpoint = fs::exists(out / "checkpoint.json", ec);
  if (!o.resume && (has_checkpoint || fs::exists(out / "generator.json", ec))) {
    throw Error("the model folder holds a model already", o.output_dir,
                has_checkpoint ? "pass --resume to continue its training, or choose another folder"
                               : "choose another folder (-o), or remove this one");
  }
  if (o.resume && !has_checkpoint) {
    throw Error("--resume: the model folder holds no checkpoint", o.output_dir,
                fs::exists(out / "generator.json", ec) ? "its training has finished"
                                                       : "start without --resume");
  }
  torch::Device device(torch::kCPU);
  if (o.device == "cuda") {
    if (!torch::cuda::is_available()) {
      throw Error(
          "--device cuda: this libtorch has no CUDA device (Debian's libtorch is built "
          "for the CPU only)",
          {}, "use --device cpu, or a libtorch built with CUDA on a machine with a GPU");
    }
    device = torch::Device(torch::kCUDA);
  }
  train_internal::SetTorchThreads(o.threads);

  // The data.
  const dataset::RealDefectSet real = dataset::ReadRealDefects(o.defects);
  if (real.items.empty()) {
    throw Error("no defect photo with a non-empty mask", o.defects,
                "give photos whose masks mark their defects");
  }
  const metrics::ImageSet good_set = metrics::ListImages(o.good);
  const int channels =
      o.channels != 0
          ? o.channels
          : image::ReadLinear(good_set.paths.front(), image::ColorSpace::kLinear).channels();
  GeneratorTrainResult result;
  result.types = real.types;
  ThreadPool pool(o.threads);
  std::vector<Photo> good(good_set.paths.size());
  ParallelFor(pool, 0, static_cast<int64_t>(good.size()), [&](int64_t i) {
    good[static_cast<size_t>(i)].pixels =
        ReadCode(good_set.paths[static_cast<size_t>(i)], channels);
  });
  std::vector<Photo> defects;
  std::vector<TrainingMask> masks;
  std::vector<std::vector<int>> by_type(real.types.size());
  std::vector<int> type_of_mask;
  for (const dataset::RealDefect& d : real.items) {
    Photo p;
    p.pixels = ReadCode(d.image_path, channels);
    const cv::Mat mask = dataset::ReadBinaryMask(d.mask_path);
    p.mask = Grow(mask, o.grow_px);
    cv::findNonZero(p.mask, p.mask_points);
    const int t = static_cast<int>(std::find(real.types.begin(), real.types.end(), d.type) -
                                   real.types.begin());
    p.type = 1 + t;
    by_type[static_cast<size_t>(t)].push_back(static_cast<int>(defects.size()));
    defects.push_back(std::move(p));
    TrainingMask m;
    m.type = d.type;
    m.source = fs::path(d.image_path).filename().string();
    const cv::Rect box = cv::boundingRect(mask);
    m.mask = mask(box).clone();
    m.image_size = mask.size();
    constexpr int kBorder = 2;
    m.left = box.x <= kBorder;
    m.top = box.y <= kBorder;
    m.right = box.br().x >= mask.cols - kBorder;
    m.bottom = box.br().y >= mask.rows - kBorder;
    masks.push_back(std::move(m));
    type_of_mask.push_back(t);
  }
  result.good_images = static_cast<int64_t>(good.size());
  result.defects = static_cast<int64_t>(defects.size());
  Info("train-generator: " + std::to_string(good.size()) + " good photo(s), " +
       std::to_string(defects.size()) + " defect(s) of " + std::to_string(real.types.size()) +
       " type(s), " + std::to_string(channels) + " channel(s)");
  for (const std::string& e : real.empty_masks) {
    LogLine(LogLevel::kWarning,
            "train-generator: skipped a defect photo whose mask is empty: " + e);
  }
  const Trainer trainer(o, std::move(good), std::move(defects), masks, type_of_mask, by_type);

  // The networks, from a seeded generator.
  torch::manual_seed(static_cast<uint64_t>(Rng(o.seed, 0, kInitStream).NextU64() >> 1));
  diffusion::UNetSpec spec;
  spec.channels = channels;
  spec.base = o.base_channels;
  spec.mults = o.mults;
  spec.num_types = static_cast<int>(real.types.size());
  diffusion::UNet net(spec), ema(spec);
  diffusion::Critic critic(channels, spec.num_types);
  {
    torch::NoGradGuard no_grad;
    auto src = net->parameters();
    auto dst = ema->parameters();
    for (size_t i = 0; i < src.size(); ++i) dst[i].copy_(src[i]);
  }
  net->to(device);
  ema->to(device);
  critic->to(device);
  torch::optim::AdamW opt(net->parameters(), torch::optim::AdamWOptions(o.lr).weight_decay(0.0));
  torch::optim::AdamW critic_opt(critic->parameters(),
                                 torch::optim::AdamWOptions(1e-3).weight_decay(1e-4));
  const int64_t unet_steps = o.surface_steps + o.defect_steps;
  const int64_t total = unet_steps + o.critic_steps;
  int64_t step = 0;
  const json fingerprint = Fingerprint(o);
  train_internal::EnsureDir(out);
  if (o.resume) {
    const json ck = train_internal::ReadJsonFile(out / "checkpoint.json");
    if (ck.value("fingerprint", json()) != fingerprint) {
      throw Error("--resume: the options differ from those the checkpoint was trained with",
                  (out / "checkpoint.json").string(),
                  "resume with the same options (" + ck.value("fingerprint", json()).dump() + ")");
    }
    train_internal::ReadCheckpoint(out, [&] {
      torch::serialize::InputArchive ar, net_ar, ema_ar, critic_ar, opt_ar, copt_ar;
      ar.load_from((out / "checkpoint.pt").string());
      ar.read("net", net_ar);
      ar.read("ema", ema_ar);
      ar.read("critic", critic_ar);
      ar.read("optimizer", opt_ar);
      ar.read("critic_optimizer", copt_ar);
      net->load(net_ar);
      ema->load(ema_ar);
      critic->load(critic_ar);
      opt.load(opt_ar);
      critic_opt.load(copt_ar);
      step = ck.at("step").get<int64_t>();
      for (const json& e : ck.at("history")) result.history.push_back(LogFromJson(e));
    });
    Info("resuming after step " + std::to_string(step) + " of " + std::to_string(total));
  }
  auto save_checkpoint = [&] {
    torch::serialize::OutputArchive ar, net_ar, ema_ar, critic_ar, opt_ar, copt_ar;
    net->save(net_ar);
    ema->save(ema_ar);
    critic->save(critic_ar);
    opt.save(opt_ar);
    critic_opt.save(copt_ar);
    ar.write("net", net_ar);
    ar.write("ema", ema_ar);
    ar.write("critic", critic_ar);
    ar.write("optimizer", opt_ar);
    ar.write("critic_optimizer", copt_ar);
    SaveArchive(ar, out / "checkpoint.pt");
    json hist = json::array();
    for (const auto& e : result.history) hist.push_back(ToJson(e));
    WriteFileAtomic(
        out / "checkpoint.json",
        json{{"step", step}, {"history", hist}, {"fingerprint", fingerprint}}.dump(2) + "\n");
  };

  auto lr_at = [&](int64_t s) {
    double lr = o.lr;
    if (s < o.warmup_steps) lr *= static_cast<double>(s + 1) / static_cast<double>(o.warmup_steps);
    if (s >= o.surface_steps) {
      const double u =
          static_cast<double>(s - o.surface_steps) / static_cast<double>(o.defect_steps);
      lr *= 0.1 + 0.9 * 0.5 * (1.0 + std::cos(3.14159265358979323846 * u));
    }
    return lr;
  };

  // The log: a line every few seconds with loss, rate and ETA.
  double stretch_loss = 0.0, stretch_correct = 0.0;
  int64_t stretch_steps = 0, stretch_items = 0;
  auto stretch_start = std::chrono::steady_clock::now();
  auto run_start = stretch_start;
  const int64_t first_step = step;
  auto log_stretch = [&](const std::string& stage, double lr, bool force) {
    const auto now = std::chrono::steady_clock::now();
    const double secs = std::chrono::duration<double>(now - stretch_start).count();
    if (stretch_steps == 0 || (!force && secs < 10.0)) return;
    GeneratorLogEntry e;
    e.stage = stage;
    e.step = step;
    e.lr = lr;
    e.loss = stretch_loss / static_cast<double>(stretch_steps);
    e.steps_per_second = static_cast<double>(stretch_steps) / std::max(secs, 1e-9);
    result.history.push_back(e);
    if (stage == "critic" && stretch_items > 0) {
      result.critic_accuracy = stretch_correct / static_cast<double>(stretch_items);
    }
    const double run_secs = std::chrono::duration<double>(now - run_start).count();
    const double rate = static_cast<double>(step - first_step) / std::max(run_secs, 1e-9);
    const double eta = rate > 0 ? static_cast<double>(total - step) / rate : 0.0;
    char line[256];
    std::snprintf(
        line, sizeof(line),
        "train-generator: %s, step %lld of %lld, loss %.4f%s, %.2f steps/s, ETA %s", stage.c_str(),
        static_cast<long long>(step), static_cast<long long>(total), e.loss,
        stage == "critic"
            ? (", accuracy " + std::to_string(result.critic_accuracy).substr(0, 5)).c_str()
            : "",
        e.steps_per_second, Progress::FormatDuration(eta).c_str());
    Info(line);
    stretch_loss = stretch_correct = 0.0;
    stretch_steps = stretch_items = 0;
    stretch_start = now;
  };

  int64_t run_steps = 0;
  auto stop_here = [&] { return o.max_steps_this_run > 0 && run_steps >= o.max_steps_this_run; };
  const int64_t batch = o.batch_size;
  net->train();
  while (step < unet_steps && !stop_here()) {
    const bool surface = step < o.surface_steps;
    Rng rng(o.seed, static_cast<uint64_t>(step), kStepStream);
    std::vector<Crop> crops(static_cast<size_t>(batch));
    std::vector<Rng> item_rngs;
    for (int64_t i = 0; i < batch; ++i) item_rngs.push_back(rng.Fork(static_cast<uint64_t>(i)));
    ParallelFor(pool, 0, batch, [&](int64_t i) {
      Rng& r = item_rngs[static_cast<size_t>(i)];
      const bool from_surface = surface || r.Uniform() < o.surface_share;
      crops[static_cast<size_t>(i)] = from_surface ? trainer.SurfaceCrop(r) : trainer.DefectCrop(r);
    });
    torch::Tensor x0, mask, type;
    Trainer::Stack(crops, channels, &x0, &mask, &type);
    Rng noise = rng.Fork(1u << 20);
    torch::Tensor t = torch::empty({batch}, torch::kFloat32);
    torch::Tensor ab = torch::empty({batch, 1, 1, 1}, torch::kFloat32);
    for (int64_t i = 0; i < batch; ++i) {
      const double ti = std::max(1e-3, noise.Uniform());
      t.data_ptr<float>()[i] = static_cast<float>(ti);
      ab.data_ptr<float>()[i] = static_cast<float>(diffusion::AlphaBar(ti));
    }
    torch::Tensor eps = diffusion::Normals(x0, noise);
    x0 = x0.to(device);
    mask = mask.to(device);
    type = type.to(device);
    t = t.to(device);
    ab = ab.to(device);
    eps = eps.to(device);
    const torch::Tensor x_t = mask * (ab.sqrt() * x0 + (1.0 - ab).sqrt() * eps) + (1.0 - mask) * x0;
    const double lr = lr_at(step);
    for (auto& g : opt.param_groups()) static_cast<torch::optim::AdamWOptions&>(g.options()).lr(lr);
    const torch::Tensor pred = net->forward(x_t, mask, t, type);
    const torch::Tensor w = mask + o.outside_weight * (1.0 - mask);
    const torch::Tensor loss =
        (w * (pred - x0).pow(2)).sum() / (w.sum() * static_cast<double>(channels)).clamp_min(1.0);
    opt.zero_grad();
    loss.backward();
    opt.step();
    {
      torch::NoGradGuard no_grad;
      const double d = std::min(
          o.ema_decay, (1.0 + static_cast<double>(step)) / (10.0 + static_cast<double>(step)));
      auto src = net->parameters();
      auto dst = ema->parameters();
      for (size_t i = 0; i < src.size(); ++i) dst[i].mul_(d).add_(src[i], 1.0 - d);
    }
    stretch_loss += loss.item<double>();
    ++stretch_steps;
    ++step;
    ++run_steps;
    const std::string stage = surface ? "surface" : "defects";
    const bool stage_end = step == o.surface_steps || step == unet_steps;
    log_stretch(stage, lr, stage_end);
    if (step % o.checkpoint_every == 0 || stage_end || stop_here()) {
      log_stretch(stage, lr, true);
      save_checkpoint();
    }
  }

  // The critic: real defects under their masks (1 for their type) against
  // good surface under warped training masks (0 for that mask's type).
  critic->train();
  const int64_t critic_batch = 32;
  while (step >= unet_steps && step < total && !stop_here()) {
    Rng rng(o.seed, static_cast<uint64_t>(step), kStepStream);
    std::vector<Crop> crops(static_cast<size_t>(critic_batch));
    std::vector<Rng> item_rngs;
    for (int64_t i = 0; i < critic_batch; ++i)
      item_rngs.push_back(rng.Fork(static_cast<uint64_t>(i)));
    ParallelFor(pool, 0, critic_batch, [&](int64_t i) {
      Rng& r = item_rngs[static_cast<size_t>(i)];
      crops[static_cast<size_t>(i)] = i % 2 == 0 ? trainer.DefectCrop(r) : trainer.NegativeCrop(r);
    });
    torch::Tensor x, mask, type;
    Trainer::Stack(crops, channels, &x, &mask, &type);
    torch::Tensor label = torch::empty({critic_batch}, torch::kFloat32);
    for (int64_t i = 0; i < critic_batch; ++i)
      label.data_ptr<float>()[i] = i % 2 == 0 ? 1.0f : 0.0f;
    x = x.to(device);
    mask = mask.to(device);
    type = type.to(device);
    label = label.to(device);
    const torch::Tensor logits =
        critic->forward(x, mask).gather(1, (type - 1).unsqueeze(1)).squeeze(1);
    const torch::Tensor loss = torch::binary_cross_entropy_with_logits(logits, label);
    critic_opt.zero_grad();
    loss.backward();
    critic_opt.step();
    stretch_loss += loss.item<double>();
    stretch_correct += ((logits > 0).to(torch::kFloat32) == label).sum().item<double>();
    stretch_items += critic_batch;
    ++stretch_steps;
    ++step;
    ++run_steps;
    log_stretch("critic", 1e-3, step == total);
    if (step % o.checkpoint_every == 0 || step == total || stop_here()) {
      log_stretch("critic", 1e-3, true);
      save_checkpoint();
    }
  }
  result.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  if (step < total) {
    Info("train-generator: stopped after step " + std::to_string(step) + " of " +
         std::to_string(total) + " as asked; continue with --resume");
    return result;
  }

  // The model folder: masks, weights, critic, then generator.json last.
  ema->to(torch::kCPU);
  critic->to(torch::kCPU);
  train_internal::EnsureDir(out / "masks");
  json mask_list = json::array();
  for (size_t i = 0; i < masks.size(); ++i) {
    char name[32];
    std::snprintf(name, sizeof(name), "masks/%04zu.png", i);
    image::Write((out / name).string(), masks[i].mask);
    mask_list.push_back({{"type", masks[i].type},
                         {"source", masks[i].source},
                         {"file", name},
                         {"image_size", {masks[i].image_size.width, masks[i].image_size.height}},
                         {"left", masks[i].left},
                         {"right", masks[i].right},
                         {"top", masks[i].top},
                         {"bottom", masks[i].bottom}});
  }
  WriteFileAtomic(out / "masks.json", json{{"masks", mask_list}}.dump(1) + "\n");
  {
    torch::serialize::OutputArchive ar;
    ema->save(ar);
    SaveArchive(ar, out / "weights.pt");
    torch::serialize::OutputArchive car;
    critic->save(car);
    SaveArchive(car, out / "critic.pt");
  }
  json hist = json::array();
  for (const auto& e : result.history) hist.push_back(ToJson(e));
  json options = fingerprint;
  options["preset"] = o.preset;
  const json meta = {{"format", "flawforge-diffusion"},
                     {"version", kGeneratorFormatVersion},
                     {"unet", spec.ToJson()},
                     {"types", real.types},
                     {"crop", o.crop},
                     {"grow_px", o.grow_px},
                     {"schedule", "cosine"},
                     {"prediction", "x0"},
                     {"good_images", result.good_images},
                     {"defects", result.defects},
                     {"options", options},
                     {"critic_accuracy", result.critic_accuracy},
                     {"history", hist},
                     {"weights_sha256", Sha256Hex(ReadFile(out / "weights.pt"))}};
  WriteFileAtomic(out / "generator.json", meta.dump(2) + "\n");
  fs::remove(out / "checkpoint.pt", ec);
  fs::remove(out / "checkpoint.json", ec);
  result.finished = true;
  return result;
}

}  // namespace flawforge::learn
