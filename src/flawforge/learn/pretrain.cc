#include "flawforge/learn/pretrain.h"

#include <torch/torch.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <future>
#include <mutex>
#include <nlohmann/json.hpp>
#include <numeric>
#include <opencv2/imgproc.hpp>
#include <sstream>

#include "flawforge/image/io.h"
#include "flawforge/learn/data.h"
#include "flawforge/learn/models.h"
#include "flawforge/metrics/compare.h"
#include "flawforge/util/error.h"
#include "flawforge/util/file.h"
#include "flawforge/util/log.h"
#include "flawforge/util/progress.h"
#include "flawforge/util/rng.h"
#include "flawforge/util/thread_pool.h"

namespace flawforge::learn {
namespace {

using nlohmann::json;
constexpr uint32_t kOrderStream = static_cast<uint32_t>(Stream::kUser) + 20;
constexpr uint32_t kViewStream = static_cast<uint32_t>(Stream::kUser) + 21;
// A feature-map cell is "corrupted" when at least this many of its pixels changed:
// a 2 px scratch across a 32 px cell changes ~60, a pinhole ~5.
constexpr int kCellMinPixels = 4;
constexpr const char* kCorruptions[] = {"blotch", "scratch", "noise_patch", "cut_paste"};

int ThreadsOrAll(int threads) { return threads > 0 ? threads : HardwareThreads(); }

json ReadJsonFile(const fs::path& path) {
  try {
    return json::parse(ReadFile(path));
  } catch (const json::exception& e) {
    throw Error(std::string("bad JSON: ") + e.what(), path.string(),
                "point --backbone to a folder written by flawforge pretrain");
  }
}

// The whole image as float HWC in [0, 1], RGB order, with `channels` channels.
cv::Mat DecodeFull(const std::string& path, int channels) {
  const cv::Mat raw = image::Read(path);
  double scale = 1.0;
  if (raw.depth() == CV_8U) {
    scale = 1.0 / 255.0;
  } else if (raw.depth() == CV_16U) {
    scale = 1.0 / 65535.0;
  } else if (raw.depth() != CV_32F && raw.depth() != CV_64F) {
    throw Error("unsupported pixel type (use 8/16-bit or float images)", path);
  }
  cv::Mat f;
  raw.convertTo(f, CV_32F, scale);
  if (f.channels() == 4) cv::cvtColor(f, f, cv::COLOR_BGRA2BGR);
  if (f.channels() == 3) cv::cvtColor(f, f, cv::COLOR_BGR2RGB);
  if (f.channels() != 1 && f.channels() != 3) {
    throw Error("unsupported number of channels: " + std::to_string(f.channels()), path);
  }
  if (channels == 1 && f.channels() == 3) {
    throw Error("a colour image among grey ones (the backbone is 1-channel)", path,
                "pretrain with --channels 3, or convert the images to grey");
  }
  if (channels == 3 && f.channels() == 1) cv::cvtColor(f, f, cv::COLOR_GRAY2RGB);
  return f;
}

cv::Mat ResizeTo(const cv::Mat& img, int w, int h) {
  if (img.cols == w && img.rows == h) return img.clone();
  cv::Mat out;
  const bool shrink = img.cols > w && img.rows > h;
  cv::resize(img, out, cv::Size(w, h), 0, 0, shrink ? cv::INTER_AREA : cv::INTER_LINEAR);
  return out;
}

// Adds alpha * delta (per channel) to img; alpha is CV_32F, one channel.
void AddScaled(cv::Mat& img, const cv::Mat& alpha, const std::array<float, 3>& delta) {
  const int c = img.channels();
  for (int y = 0; y < img.rows; ++y) {
    float* p = img.ptr<float>(y);
    const float* a = alpha.ptr<float>(y);
    for (int x = 0; x < img.cols; ++x) {
      for (int k = 0; k < c; ++k) p[x * c + k] += a[x] * delta[static_cast<size_t>(k)];
    }
  }
}

// A darker or brighter shift, slightly tinted per channel for colour images.
std::array<float, 3> Shift(Rng& rng, double lo, double hi) {
  const double d = rng.Uniform(lo, hi) * (rng.Bernoulli(0.5) ? -1.0 : 1.0);
  std::array<float, 3> out{};
  for (auto& v : out) v = static_cast<float>(d * rng.Uniform(0.85, 1.15));
  return out;
}

// A soft elliptical stain (corrosion, uneven finish): additive, texture kept.
void Blotch(cv::Mat& img, Rng& rng) {
  const int s = img.cols;
  cv::Mat alpha = cv::Mat::zeros(img.size(), CV_32F);
  const double a = s * rng.Uniform(0.015, 0.2), b = a * rng.Uniform(0.3, 1.0);
  const cv::Point c(static_cast<int>(rng.Uniform(0, s)), static_cast<int>(rng.Uniform(0, s)));
  cv::ellipse(alpha, c,
              cv::Size(std::max(1, static_cast<int>(a)), std::max(1, static_cast<int>(b))),
              rng.Uniform(0, 180), 0, 360, cv::Scalar(rng.Uniform(0.5, 1.0)), cv::FILLED);
  const double sigma = std::max(0.5, b * rng.Uniform(0.1, 0.5));
  cv::GaussianBlur(alpha, alpha, cv::Size(0, 0), sigma);
  AddScaled(img, alpha, Shift(rng, 0.1, 0.4));
}

// A thin, slightly bent line (scratch, crack).
void Scratch(cv::Mat& img, Rng& rng) {
  const int s = img.cols;
  cv::Mat alpha = cv::Mat::zeros(img.size(), CV_32F);
  cv::Point2d p(rng.Uniform(0, s), rng.Uniform(0, s));
  double angle = rng.Uniform(0, 2 * M_PI);
  const int segments = 1 + static_cast<int>(rng.UniformInt(3));
  const double seg_len = s * rng.Uniform(0.15, 0.6) / segments;
  const int thickness = 1 + static_cast<int>(rng.UniformInt(s >= 96 ? 3 : 2));
  for (int i = 0; i < segments; ++i) {
    const cv::Point2d q = p + seg_len * cv::Point2d(std::cos(angle), std::sin(angle));
    cv::line(alpha, cv::Point(p), cv::Point(q), cv::Scalar(1.0), thickness, cv::LINE_8);
    p = q;
    angle += rng.Uniform(-0.5, 0.5);
  }
  cv::GaussianBlur(alpha, alpha, cv::Size(0, 0), rng.Uniform(0.4, 0.9));
  AddScaled(img, alpha, Shift(rng, 0.15, 0.5));
}

// A rectangle of grain the part does not have (sensor or texture anomaly).
void NoisePatch(cv::Mat& img, Rng& rng) {
  const int s = img.cols;
  const int w = std::max(2, static_cast<int>(s * rng.Uniform(0.05, 0.25)));
  const int h = std::max(2, static_cast<int>(s * rng.Uniform(0.05, 0.25)));
  const int x0 = rng.UniformIndex(s - w + 1);
  const int y0 = rng.UniformIndex(s - h + 1);
  const double sd = rng.Uniform(0.06, 0.2);
  const int c = img.channels();
  for (int y = y0; y < y0 + h; ++y) {
    float* p = img.ptr<float>(y);
    for (int x = x0; x < x0 + w; ++x) {
      for (int k = 0; k < c; ++k) p[x * c + k] += static_cast<float>(rng.Normal(0.0, sd));
    }
  }
}

// A patch of the same image pasted elsewhere, maybe flipped and re-lit (CutPaste,
// Li et al. 2021): a local break of the part's regular structure.
void CutPaste(cv::Mat& img, Rng& rng) {
  const int s = img.cols;
  const int w = std::max(2, static_cast<int>(s * rng.Uniform(0.08, 0.3)));
  const int h = std::max(2, static_cast<int>(s * rng.Uniform(0.08, 0.3)));
  auto corner = [&](int len) { return rng.UniformIndex(s - len + 1); };
  const cv::Rect from(corner(w), corner(h), w, h);
  const cv::Rect to(corner(w), corner(h), w, h);
  cv::Mat patch = img(from).clone();
  const uint32_t bits = rng.NextU32();
  if (bits & 1u) cv::flip(patch, patch, 1);
  if (bits & 2u) cv::flip(patch, patch, 0);
  patch.convertTo(patch, -1, rng.Uniform(0.85, 1.15), rng.Uniform(-0.05, 0.05));
  patch.copyTo(img(to));
}

struct View {
  cv::Mat image;    // S x S float, channels as the backbone, [0, 1]
  cv::Mat changed;  // S x S CV_8U, non-zero where a corruption changed the pixel
};

// The random view number `k` of epoch `epoch` of `full`: crop, flips and quarter
// turns, brightness / contrast jitter, then (unless left clean) 1-3 corruptions.
View MakeView(const cv::Mat& full, const PretrainOptions& o, Rng rng) {
  const int s = o.input_size;
  cv::Mat crop;
  if (o.tile_size > 0) {
    const int t = o.tile_size;
    const int w = full.cols, h = full.rows;  // enlarged to >= t at decoding
    const int x0 = rng.UniformIndex(w - t + 1);
    const int y0 = rng.UniformIndex(h - t + 1);
    crop = ResizeTo(full(cv::Rect(x0, y0, t, t)), s, s);
  } else {
    const int w = std::max(1, static_cast<int>(std::lround(full.cols * rng.Uniform(0.5, 1.0))));
    const int h = std::max(1, static_cast<int>(std::lround(full.rows * rng.Uniform(0.5, 1.0))));
    const int x0 = rng.UniformIndex(full.cols - w + 1);
    const int y0 = rng.UniformIndex(full.rows - h + 1);
    crop = ResizeTo(full(cv::Rect(x0, y0, w, h)), s, s);
  }
  View v;
  v.image = ApplyAugment(crop, DrawAugment(rng, "flip_rot"), /*normal_map=*/false);
  const double contrast = rng.Uniform(0.8, 1.25), brightness = rng.Uniform(-0.08, 0.08);
  const double mean = cv::mean(v.image)[0];
  v.image.convertTo(v.image, -1, contrast, (1.0 - contrast) * mean + brightness);
  cv::max(v.image, 0.0, v.image);
  cv::min(v.image, 1.0, v.image);
  const cv::Mat original = v.image.clone();
  if (!rng.Bernoulli(o.clean_fraction)) {
    const int n = 1 + static_cast<int>(rng.UniformInt(3));
    for (int i = 0; i < n; ++i) {
      Rng r = rng.Fork(static_cast<uint64_t>(i));
      switch (r.UniformInt(4)) {
        case 0:
          Blotch(v.image, r);
          break;
        case 1:
          Scratch(v.image, r);
          break;
        case 2:
          NoisePatch(v.image, r);
          break;
        default:
          CutPaste(v.image, r);
          break;
      }
    }
    cv::max(v.image, 0.0, v.image);
    cv::min(v.image, 1.0, v.image);
  }
  // "Changed" by what the network can see, so an invisible paste is no label.
  cv::Mat diff;
  cv::absdiff(v.image, original, diff);
  if (diff.channels() == 3) {
    std::vector<cv::Mat> planes;
    cv::split(diff, planes);
    diff = cv::max(cv::max(planes[0], planes[1]), planes[2]);
  }
  v.changed = diff > o.changed_threshold;
  return v;
}

// Cell targets (grid x grid, 1 where >= kCellMinPixels changed) and the image target.
void Targets(const cv::Mat& changed, int grid, float* cells, float* image) {
  const int s = changed.cols;
  float any = 0.0f;
  for (int gy = 0; gy < grid; ++gy) {
    for (int gx = 0; gx < grid; ++gx) {
      const cv::Rect r(gx * s / grid, gy * s / grid, (gx + 1) * s / grid - gx * s / grid,
                       (gy + 1) * s / grid - gy * s / grid);
      const float t = cv::countNonZero(changed(r)) >= kCellMinPixels ? 1.0f : 0.0f;
      cells[gy * grid + gx] = t;
      any = std::max(any, t);
    }
  }
  *image = any;
}

// Decoded images, cached up to a budget; tiles enlarge images smaller than a tile.
class ImageCache {
 public:
  ImageCache(std::vector<std::string> paths, const PretrainOptions& o, int channels)
      : paths_(std::move(paths)),
        o_(o),
        channels_(channels),
        cache_(paths_.size()),
        mean_(paths_.size()),
        sd_(paths_.size()) {
    left_ = o.cache_mb << 20;
  }
  // The decoded image and, when `stats`, its per-channel mean and standard
  // deviation (before any enlarging), as LoadInput's per-image normalisation.
  cv::Mat Get(size_t i, cv::Scalar* mean = nullptr, cv::Scalar* sd = nullptr) {
    {
      std::lock_guard<std::mutex> lock(mu_);
      if (!cache_[i].empty()) {
        if (mean != nullptr) *mean = mean_[i];
        if (sd != nullptr) *sd = sd_[i];
        return cache_[i];
      }
    }
    cv::Mat img = DecodeFull(paths_[i], channels_);
    cv::Scalar m, d;
    cv::meanStdDev(img, m, d);
    if (mean != nullptr) *mean = m;
    if (sd != nullptr) *sd = d;
    const int t = o_.tile_size;
    if (t > 0 && std::min(img.cols, img.rows) < t) {
      const double f = static_cast<double>(t) / std::min(img.cols, img.rows);
      img = ResizeTo(img, std::max(t, static_cast<int>(std::ceil(img.cols * f))),
                     std::max(t, static_cast<int>(std::ceil(img.rows * f))));
    }
    const auto bytes = static_cast<int64_t>(img.total() * img.elemSize());
    std::lock_guard<std::mutex> lock(mu_);
    if (cache_[i].empty() && left_ >= bytes) {
      cache_[i] = img;
      mean_[i] = m;
      sd_[i] = d;
      left_ -= bytes;
    }
    return img;
  }

 private:
  std::vector<std::string> paths_;
  const PretrainOptions& o_;
  int channels_;
  std::mutex mu_;
  std::vector<cv::Mat> cache_;
  std::vector<cv::Scalar> mean_, sd_;
  int64_t left_ = 0;
};

double LrAt(double peak, int64_t step, int64_t warmup, int64_t total) {
  if (step < warmup) return peak * static_cast<double>(step + 1) / static_cast<double>(warmup);
  const double t = static_cast<double>(step - warmup) /
                   static_cast<double>(std::max<int64_t>(1, total - warmup));
  return peak * 0.5 * (1.0 + std::cos(M_PI * t));
}

// The pretext heads: per-cell (1x1 convolution) and per-image (linear on the pooled
// features, the classifier head's shape). Not saved: the classifier brings its own.
struct PretextHeadsImpl : torch::nn::Module {
  explicit PretextHeadsImpl(int64_t dim) {
    cell = register_module("cell", torch::nn::Conv2d(torch::nn::Conv2dOptions(dim, 1, 1)));
    image = register_module("image", torch::nn::Linear(dim, 1));
  }
  torch::nn::Conv2d cell{nullptr};
  torch::nn::Linear image{nullptr};
};
TORCH_MODULE(PretextHeads);

bool IsBackboneKey(const std::string& key) { return key.rfind("block", 0) == 0; }

json ToJson(const PretrainEpoch& e) {
  return {{"epoch", e.epoch},
          {"lr", e.lr},
          {"loss", e.loss},
          {"cell_loss", e.cell_loss},
          {"image_loss", e.image_loss},
          {"image_accuracy", e.image_accuracy},
          {"seconds", e.seconds}};
}

std::string ViewText(const PretrainOptions& o) {
  if (o.tile_size > 0) {
    return "random " + std::to_string(o.tile_size) + " px tile at the image's resolution" +
           (o.tile_size != o.input_size ? ", resized to " + std::to_string(o.input_size) : "");
  }
  return "random crop (each side 50-100 % of the image's), resized to " +
         std::to_string(o.input_size) + " px";
}

}  // namespace

void PretrainOptions::Check() const {
  FF_CHECK_OPTION(!images.empty(), "images", "name the folder of good images");
  FF_CHECK_OPTION(!output_dir.empty(), "output", "name the backbone folder (-o)");
  ModelSpec s;
  s.arch = arch;
  s.width = width;
  s.Check();
  FF_CHECK_OPTION(input_size >= 16 && input_size <= 1024, "input-size", "use 16..1024 pixels");
  FF_CHECK_OPTION(normalize == "dataset" || normalize == "image", "normalize",
                  "use dataset (a fixed mean and std) or image (each image by its own)");
  FF_CHECK_OPTION(channels == 0 || channels == 1 || channels == 3, "channels",
                  "use 0 (from the images), 1 or 3");
  FF_CHECK_OPTION(batch_size >= 2, "batch", "use a batch of at least 2 (batch norm)");
  FF_CHECK_OPTION(epochs >= 1, "epochs", "train for at least one epoch");
  FF_CHECK_OPTION(lr > 0.0 && lr < 1.0, "lr", "use a learning rate in (0, 1)");
  FF_CHECK_OPTION(weight_decay >= 0.0, "weight-decay", "use a non-negative weight decay");
  FF_CHECK_OPTION(tile_size == 0 || (tile_size >= 16 && tile_size <= 4096), "tiles",
                  "use 0 (whole-image crops) or a tile side of 16..4096 pixels");
  FF_CHECK_OPTION(clean_fraction >= 0.0 && clean_fraction < 1.0, "clean-fraction",
                  "use a share in [0, 1)");
  FF_CHECK_OPTION(changed_threshold > 0.0 && changed_threshold < 1.0, "changed-threshold",
                  "use a pixel change in (0, 1)");
  FF_CHECK_OPTION(threads >= 0, "threads", "use 0 (all cores) or a positive count");
  FF_CHECK_OPTION(cache_mb >= 0, "cache-mb", "use a non-negative cache size");
}

PretrainOptions ApplyPretrainPreset(const std::string& preset, PretrainOptions o) {
  if (preset == "cpu") {
    o.arch = "resnet_small";
    o.width = 1.0;
    o.input_size = 96;
    o.tile_size = 96;
    o.normalize = "image";
    o.epochs = 40;
    return o;
  }
  if (preset == "fast") {
    o.input_size = 128;
    o.width = 0.5;
    o.epochs = 40;
    return o;
  }
  throw Error("unknown preset '" + preset + "'", "--preset", "use cpu or fast");
}

PretrainResult Pretrain(const PretrainOptions& o) {
  o.Check();
  const fs::path out(o.output_dir);
  std::error_code ec;
  if (fs::exists(out / "backbone.json", ec)) {
    throw Error("the folder already holds a backbone", o.output_dir,
                "choose another folder (-o), or remove the old backbone");
  }
  fs::create_directories(out, ec);
  if (ec) {
    throw Error("could not create the folder: " + ec.message(), o.output_dir,
                "choose an output folder you can write to (-o)");
  }
  const metrics::ImageSet set = metrics::ListImages(o.images);
  const int threads = ThreadsOrAll(o.threads);
  torch::set_num_threads(threads);
  int channels = o.channels;
  if (channels == 0) channels = image::Read(set.paths.front()).channels() == 1 ? 1 : 3;

  ModelSpec spec;
  spec.arch = o.arch;
  spec.width = o.width;
  spec.in_channels = channels;
  spec.dropout = o.arch == "mobilenet_v2" ? 0.2 : 0.0;
  const InputSpec input =
      MakeInputSpec(o.input_size, channels, /*normal_map=*/false, o.normalize == "image");
  torch::manual_seed(o.seed);
  ClassifierNet net = MakeClassifier(spec);
  PretextHeads heads(net->feature_dim());
  int grid = 0;
  {
    torch::NoGradGuard no_grad;
    net->eval();
    grid = static_cast<int>(
        net->feature_map(torch::zeros({1, channels, o.input_size, o.input_size})).size(2));
  }
  std::vector<torch::Tensor> params = net->parameters();
  for (const auto& p : heads->parameters()) params.push_back(p);
  torch::optim::AdamW optimizer(params,
                                torch::optim::AdamWOptions(o.lr).weight_decay(o.weight_decay));

  const auto n = static_cast<int64_t>(set.paths.size());
  const int64_t batch = o.batch_size;
  const int64_t steps_per_epoch = std::max<int64_t>(1, n / batch);
  const int64_t total_steps = steps_per_epoch * o.epochs;
  {
    std::ostringstream os;
    os << "pretraining " << o.arch << " (width " << o.width << ", " << o.input_size << " px, "
       << channels << " channel(s)) on " << n << " good image(s): " << ViewText(o) << "; "
       << steps_per_epoch << " step(s) of " << batch << " per epoch, corruption grid " << grid
       << "x" << grid;
    LogLine(LogLevel::kInfo, os.str());
  }

  ImageCache images(set.paths, o, channels);
  ThreadPool pool(threads);
  const int64_t floats = static_cast<int64_t>(channels) * o.input_size * o.input_size;
  PretrainResult result;
  result.images = n;
  result.grid = grid;
  const auto start = std::chrono::steady_clock::now();
  auto last_log = start - std::chrono::hours(1);
  for (int epoch = 1; epoch <= o.epochs; ++epoch) {
    const auto t0 = std::chrono::steady_clock::now();
    // A fresh order of the images each epoch; view k shows image order[k % n].
    std::vector<int64_t> order(static_cast<size_t>(n));
    std::iota(order.begin(), order.end(), 0);
    Rng order_rng(o.seed, static_cast<uint64_t>(epoch), kOrderStream);
    for (int64_t i = n - 1; i > 0; --i) {
      std::swap(order[static_cast<size_t>(i)],
                order[order_rng.UniformInt(static_cast<uint64_t>(i + 1))]);
    }
    auto make_batch = [&](int64_t step) {
      torch::Tensor x = torch::empty({batch, channels, o.input_size, o.input_size});
      torch::Tensor cells = torch::empty({batch, 1, grid, grid});
      torch::Tensor image = torch::empty({batch, 1});
      float* px = x.data_ptr<float>();
      float* pc = cells.data_ptr<float>();
      float* pi = image.data_ptr<float>();
      ParallelFor(pool, 0, batch, [&](int64_t b) {
        const int64_t k = step * batch + b;
        cv::Scalar mean, sd;
        const cv::Mat full =
            images.Get(static_cast<size_t>(order[static_cast<size_t>(k % n)]), &mean, &sd);
        View v =
            MakeView(full, o,
                     Rng(o.seed, MixSeed(static_cast<uint64_t>(epoch), static_cast<uint64_t>(k)),
                         kViewStream));
        // Per-image normalisation after the corruptions (their threshold is in
        // [0, 1] units), by the whole image's statistics as LoadInput's.
        if (input.per_image) v.image = NormalisePerImage(v.image, mean, sd);
        ToChw(v.image, input, px + b * floats);
        Targets(v.changed, grid, pc + b * grid * grid, pi + b);
      });
      return std::make_tuple(x.contiguous(torch::MemoryFormat::ChannelsLast), cells, image);
    };
    net->train();
    heads->train();
    double loss_sum = 0.0, cell_sum = 0.0, image_sum = 0.0, right = 0.0, lr = o.lr;
    // View making for the next step overlaps the current one.
    auto next = std::async(std::launch::async, make_batch, int64_t{0});
    for (int64_t step = 0; step < steps_per_epoch; ++step) {
      auto [x, cells, image] = next.get();
      if (step + 1 < steps_per_epoch) next = std::async(std::launch::async, make_batch, step + 1);
      lr = LrAt(o.lr, (epoch - 1) * steps_per_epoch + step, steps_per_epoch, total_steps);
      for (auto& group : optimizer.param_groups()) group.options().set_lr(lr);
      optimizer.zero_grad();
      const torch::Tensor fmap = net->feature_map(x);
      const torch::Tensor cell_logits = heads->cell(fmap);
      const torch::Tensor image_logits = heads->image(fmap.mean({2, 3}));
      const torch::Tensor cell_loss =
          torch::nn::functional::binary_cross_entropy_with_logits(cell_logits, cells);
      const torch::Tensor image_loss =
          torch::nn::functional::binary_cross_entropy_with_logits(image_logits, image);
      const torch::Tensor loss = cell_loss + image_loss;
      loss.backward();
      optimizer.step();
      loss_sum += loss.item<double>();
      cell_sum += cell_loss.item<double>();
      image_sum += image_loss.item<double>();
      right += (image_logits.detach().gt(0).to(torch::kFloat) == image).sum().item<double>();
    }
    PretrainEpoch rec;
    rec.epoch = epoch;
    rec.lr = lr;
    const auto steps = static_cast<double>(steps_per_epoch);
    rec.loss = loss_sum / steps;
    rec.cell_loss = cell_sum / steps;
    rec.image_loss = image_sum / steps;
    rec.image_accuracy = right / (steps * static_cast<double>(batch));
    const auto now = std::chrono::steady_clock::now();
    rec.seconds = std::chrono::duration<double>(now - t0).count();
    result.history.push_back(rec);
    const double elapsed = std::chrono::duration<double>(now - start).count();
    const double views = static_cast<double>(epoch * steps_per_epoch * batch);
    if (epoch == 1 || epoch == o.epochs ||
        std::chrono::duration<double>(now - last_log).count() >= 5.0) {
      last_log = now;
      char line[256];
      std::snprintf(line, sizeof(line),
                    "pretrain epoch %d/%d: lr %.3g, loss %.4f (cells %.4f, image %.4f, image "
                    "accuracy %.3f), %.1f views/s, ETA %s",
                    epoch, o.epochs, lr, rec.loss, rec.cell_loss, rec.image_loss,
                    rec.image_accuracy, views / std::max(elapsed, 1e-9),
                    Progress::FormatDuration(elapsed / epoch * (o.epochs - epoch)).c_str());
      LogLine(LogLevel::kInfo, line);
    }
  }
  result.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  result.views_per_second =
      static_cast<double>(total_steps * batch) / std::max(result.seconds, 1e-9);

  {
    torch::serialize::OutputArchive archive;
    for (const auto& p : net->named_parameters()) {
      if (IsBackboneKey(p.key())) archive.write(p.key(), p.value(), /*is_buffer=*/false);
    }
    for (const auto& b : net->named_buffers()) {
      if (IsBackboneKey(b.key())) archive.write(b.key(), b.value(), /*is_buffer=*/true);
    }
    WriteTorchFileAtomic([&](std::ostream& os) { archive.save_to(os); }, out / "weights.pt");
  }
  json hist = json::array();
  for (const auto& e : result.history) hist.push_back(ToJson(e));
  json corruptions = json::array();
  for (const char* c : kCorruptions) corruptions.push_back(c);
  const json meta = {
      {"format", "flawforge-backbone"},
      {"format_version", 1},
      {"model", ToJson(spec)},
      {"input",
       {{"size", input.size},
        {"channels", input.channels},
        {"normal_map", input.normal_map},
        {"normalize", input.per_image ? "image" : "dataset"},
        {"mean", input.mean},
        {"std", input.std},
        {"view", ViewText(o)},
        {"tile_size", o.tile_size}}},
      {"objective",
       {{"name", "corruption_prediction"},
        {"corruptions", corruptions},
        {"corruptions_per_view", "1-3"},
        {"clean_fraction", o.clean_fraction},
        {"changed_threshold", o.changed_threshold},
        {"cell_min_pixels", kCellMinPixels},
        {"grid", grid},
        {"loss",
         "BCE per last-feature-map cell (1x1 conv head) + BCE per image (linear head on the "
         "pooled features)"}}},
      {"training",
       {{"images", n},
        {"epochs", o.epochs},
        {"batch_size", batch},
        {"lr", o.lr},
        {"weight_decay", o.weight_decay},
        {"seed", o.seed},
        {"threads", threads},
        {"seconds", result.seconds},
        {"views_per_second", result.views_per_second}}},
      {"history", hist},
      {"files", {{"weights", "weights.pt"}}}};
  WriteFileAtomic(out / "backbone.json", meta.dump(2) + "\n");
  return result;
}

BackboneInfo ReadBackboneInfo(const std::string& backbone_dir) {
  const fs::path json_path = fs::path(backbone_dir) / "backbone.json";
  std::error_code ec;
  if (!fs::exists(json_path, ec) || !fs::exists(fs::path(backbone_dir) / "weights.pt", ec)) {
    throw Error("the folder holds no backbone (backbone.json and weights.pt)", backbone_dir,
                "give a folder written by flawforge pretrain (-o)");
  }
  const json meta = ReadJsonFile(json_path);
  BackboneInfo info;
  try {
    if (meta.at("format").get<std::string>() != "flawforge-backbone") {
      throw Error("not a backbone description", json_path.string(),
                  "give a folder written by flawforge pretrain (a model folder is not one)");
    }
    info.spec = ModelSpecFromJson(meta.at("model"), json_path.string());
    info.input_size = meta.at("input").at("size").get<int>();
    info.normal_map = meta.at("input").at("normal_map").get<bool>();
    info.per_image = meta.at("input").value("normalize", std::string("dataset")) == "image";
  } catch (const json::exception& e) {
    throw Error(std::string("bad backbone description: ") + e.what(), json_path.string(),
                "the folder was not written by flawforge pretrain, or is damaged");
  }
  return info;
}

void InitFromBackbone(const std::string& backbone_dir, const InputSpec& input,
                      ClassifierNetImpl& net) {
  const int input_size = input.size;
  const bool normal_map = input.normal_map;
  const BackboneInfo b = ReadBackboneInfo(backbone_dir);
  const ModelSpec& s = net.spec();
  std::vector<std::string> differ;
  auto num = [](double v) {
    std::ostringstream os;
    os << v;
    return os.str();
  };
  if (b.spec.arch != s.arch)
    differ.push_back("arch " + b.spec.arch + " (classifier: " + s.arch + ")");
  if (b.spec.width != s.width) {
    differ.push_back("width " + num(b.spec.width) + " (classifier: " + num(s.width) + ")");
  }
  if (b.spec.in_channels != s.in_channels) {
    differ.push_back("channels " + std::to_string(b.spec.in_channels) +
                     " (classifier: " + std::to_string(s.in_channels) + ")");
  }
  if (b.input_size != input_size) {
    differ.push_back("input size " + std::to_string(b.input_size) +
                     " (classifier: " + std::to_string(input_size) + ")");
  }
  if (b.normal_map != normal_map) {
    differ.push_back(std::string("normalisation for ") + (b.normal_map ? "normal maps" : "photos") +
                     " (classifier: " + (normal_map ? "normal maps" : "photos") + ")");
  }
  if (b.per_image != input.per_image) {
    differ.push_back(std::string("normalize ") + (b.per_image ? "image" : "dataset") +
                     " (classifier: " + (input.per_image ? "image" : "dataset") + ")");
  }
  const std::string json_path = (fs::path(backbone_dir) / "backbone.json").string();
  if (!differ.empty()) {
    std::string what = "the backbone does not fit the classifier: ";
    for (size_t i = 0; i < differ.size(); ++i) what += (i ? "; " : "") + differ[i];
    throw Error(what, json_path,
                "train with the backbone's --arch " + b.spec.arch + " --width " +
                    num(b.spec.width) + " --input-size " + std::to_string(b.input_size) +
                    " --channels " + std::to_string(b.spec.in_channels) + " --normalize " +
                    (b.per_image ? "image" : "dataset") +
                    ", or pretrain a backbone with the classifier's");
  }
  const std::string weights = (fs::path(backbone_dir) / "weights.pt").string();
  torch::serialize::InputArchive archive;
  try {
    archive.load_from(weights);
  } catch (const c10::Error& e) {
    throw Error("could not load the backbone: " + std::string(e.what_without_backtrace()), weights,
                "pretrain the backbone again (flawforge pretrain)");
  }
  torch::NoGradGuard no_grad;
  auto copy = [&](const std::string& key, torch::Tensor& dst, bool is_buffer) {
    torch::Tensor t;
    if (!archive.try_read(key, t, is_buffer) || t.sizes().vec() != dst.sizes().vec()) {
      throw Error("the backbone's weights do not fit the classifier ('" + key +
                      "' is missing or has another shape)",
                  weights, "pretrain the backbone again with the classifier's options");
    }
    dst.copy_(t);
  };
  for (auto& p : net.named_parameters()) {
    if (IsBackboneKey(p.key())) copy(p.key(), p.value(), false);
  }
  for (auto& p : net.named_buffers()) {
    if (IsBackboneKey(p.key())) copy(p.key(), p.value(), true);
  }
}

}  // namespace flawforge::learn
