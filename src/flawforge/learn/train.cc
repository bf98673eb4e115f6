#include "flawforge/learn/train.h"

#include <torch/script.h>
#include <torch/torch.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <functional>
#include <future>
#include <nlohmann/json.hpp>
#include <numeric>
#include <sstream>

#include "flawforge/image/io.h"
#include "flawforge/learn/data.h"
#include "flawforge/learn/models.h"
#include "flawforge/learn/pretrain.h"
#include "flawforge/metrics/visibility.h"
#include "flawforge/report/report.h"
#include "flawforge/util/error.h"
#include "flawforge/util/file.h"
#include "flawforge/util/log.h"
#include "flawforge/util/rng.h"
#include "flawforge/util/thread_pool.h"

namespace flawforge::learn {
namespace {

using nlohmann::json;
constexpr uint32_t kSamplerStream = static_cast<uint32_t>(Stream::kUser) + 1;

void Info(const std::string& s) { LogLine(LogLevel::kInfo, s); }

int ThreadsOrAll(int threads) { return threads > 0 ? threads : HardwareThreads(); }

void SetTorchThreads(int threads) { torch::set_num_threads(ThreadsOrAll(threads)); }

void EnsureDir(const fs::path& dir) {
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec) {
    throw Error("could not create the folder: " + ec.message(), dir.string(),
                "choose an output folder you can write to (-o)");
  }
}

// torch archives written to a temporary name and renamed, as every flawforge file.
void SaveArchiveAtomic(torch::serialize::OutputArchive& archive, const fs::path& path) {
  const fs::path tmp = path.string() + ".ff-tmp";
  try {
    archive.save_to(tmp.string());
  } catch (const c10::Error& e) {
    throw Error("could not write: " + std::string(e.what_without_backtrace()), path.string(),
                "check that the folder is writable and the disk not full");
  }
  std::error_code ec;
  fs::rename(tmp, path, ec);
  if (ec) throw Error("could not move into place: " + ec.message(), path.string());
}

json ReadJsonFile(const fs::path& path) {
  try {
    return json::parse(ReadFile(path));
  } catch (const json::exception& e) {
    throw Error(std::string("bad JSON: ") + e.what(), path.string());
  }
}

json NumberOrNull(double v) { return std::isfinite(v) ? json(v) : json(nullptr); }

// Scores (softmax probability of NG) and mean cross-entropy of `loader`'s items.
struct Scored {
  std::vector<double> scores;
  double loss = 0.0;
};

Scored ScoreAll(ClassifierNet& net, BatchLoader& loader, int batch_size) {
  net->eval();
  c10::InferenceMode inference;
  const FoldedBatchNorm folded(*net);
  Scored out;
  const auto n = static_cast<int64_t>(loader.items().size());
  const InputSpec& spec = loader.spec();
  double loss_sum = 0.0;
  for (int64_t begin = 0; begin < n; begin += batch_size) {
    const int64_t end = std::min(n, begin + batch_size);
    std::vector<int64_t> idx(static_cast<size_t>(end - begin));
    std::iota(idx.begin(), idx.end(), begin);
    torch::Tensor x = torch::empty({end - begin, spec.channels, spec.size, spec.size});
    loader.Fill(idx, {}, x.data_ptr<float>());
    const torch::Tensor logits = net->forward(x.contiguous(torch::MemoryFormat::ChannelsLast));
    std::vector<int64_t> labels;
    for (const int64_t i : idx) labels.push_back(loader.items()[static_cast<size_t>(i)].label);
    const torch::Tensor y = torch::tensor(labels, torch::kLong);
    loss_sum +=
        torch::nn::functional::cross_entropy(
            logits, y, torch::nn::functional::CrossEntropyFuncOptions().reduction(torch::kSum))
            .item<double>();
    const torch::Tensor p = torch::softmax(logits, 1).select(1, 1).contiguous();
    const float* pp = p.data_ptr<float>();
    for (int64_t i = 0; i < end - begin; ++i) out.scores.push_back(pp[i]);
  }
  out.loss = n > 0 ? loss_sum / static_cast<double>(n) : 0.0;
  return out;
}

// "Precise BN" (Wu & Johnson 2021, "Rethinking 'Batch' in BatchNorm"): the batch-norm
// running statistics recomputed with the epoch's final weights, as the plain average of
// `batches` training batches' statistics, in place of the exponential average (momentum
// 0.1) collected while the weights were still changing. Parameters are untouched.
void RecalibrateBatchNorm(ClassifierNet& net, int64_t batches,
                          const std::function<torch::Tensor(int64_t)>& batch_at) {
  if (batches <= 0) return;
  std::vector<torch::nn::BatchNorm2dImpl*> bns;
  for (auto& m : net->modules(/*include_self=*/false)) {
    if (auto* bn = m->as<torch::nn::BatchNorm2d>()) bns.push_back(bn);
  }
  std::vector<c10::optional<double>> momentum;
  for (auto* bn : bns) {
    momentum.push_back(bn->options.momentum());
    bn->reset_running_stats();
    bn->options.momentum(c10::nullopt);  // cumulative average: 1 / batches seen
  }
  net->train();
  {
    torch::NoGradGuard no_grad;
    for (int64_t b = 0; b < batches; ++b) net->features(batch_at(b));
  }
  for (size_t i = 0; i < bns.size(); ++i) bns[i]->options.momentum(momentum[i]);
}

std::vector<metrics::ScoredItem> ToScored(const std::vector<Item>& items,
                                          const std::vector<double>& scores) {
  std::vector<metrics::ScoredItem> out(items.size());
  for (size_t i = 0; i < items.size(); ++i) {
    out[i].score = scores[i];
    out[i].label = items[i].label;
    out[i].depth_um = items[i].depth_um;
    out[i].path = items[i].name;
    out[i].types = items[i].types;
  }
  return out;
}

// Per-image scores and loss of `images`: with tiles (`loader` holds `tiles`),
// the maximum tile probability and its cross-entropy against the image's
// label (multiple-instance: an image is NG when any tile is); without, the
// loader holds the images themselves.
Scored ScoreImagesWith(ClassifierNet& net, BatchLoader& loader, int batch_size,
                       const std::vector<Item>& images, const std::vector<Item>& tiles) {
  Scored s = ScoreAll(net, loader, batch_size);
  if (tiles.empty()) return s;
  Scored out;
  out.scores = MaxOverTiles(images, tiles, s.scores);
  double loss = 0.0;
  for (size_t k = 0; k < images.size(); ++k) {
    const double p = images[k].label == 1 ? out.scores[k] : 1.0 - out.scores[k];
    loss -= std::log(std::max(p, 1e-12));
  }
  out.loss = images.empty() ? 0.0 : loss / static_cast<double>(images.size());
  return out;
}

json ToJson(const TileOptions& t) {
  if (!t.enabled()) return nullptr;
  return {{"size", t.size}, {"stride", t.step()}, {"ng_min_pixels", t.ng_min_pixels}};
}

std::string RuleText(const metrics::ThresholdRule& r) {
  if (r.kind == "max_f1") return "max_f1";
  char buf[64];
  std::snprintf(buf, sizeof(buf), "%s:%g", r.kind.c_str(), r.value);
  return buf;
}

// The options that must match for --resume.
json Fingerprint(const TrainOptions& o, const ModelSpec& spec, const InputSpec& in) {
  json f = {{"model", ToJson(spec)},
            {"input_size", in.size},
            {"normal_map", in.normal_map},
            {"epochs", o.epochs},
            {"batch_size", o.batch_size},
            {"lr", o.lr},
            {"optimizer", o.optimizer},
            {"weight_decay", o.weight_decay},
            {"warmup_epochs", o.warmup_epochs},
            {"seed", o.seed},
            {"balance", o.balance},
            {"augment", o.augment},
            {"val_fraction", o.val_fraction},
            {"patience", o.patience},
            {"precise_bn_batches", o.precise_bn_batches},
            {"epoch_items", o.epoch_items},
            {"tiles", ToJson(o.tiles)},
            {"backbone", o.backbone}};
  // Only when set, so that checkpoints from before these options still resume.
  if (o.shift > 0.0) f["shift"] = o.shift;
  if (o.jitter > 0.0) f["jitter"] = o.jitter;
  return f;
}

json ToJson(const EpochRecord& e) {
  return {{"epoch", e.epoch},
          {"lr", e.lr},
          {"train_loss", e.train_loss},
          {"val_loss", e.val_loss},
          {"val_auroc", NumberOrNull(e.val_auroc)},
          {"seconds", e.seconds},
          {"steps", e.steps}};
}

EpochRecord EpochFromJson(const json& j) {
  EpochRecord e;
  e.epoch = j.at("epoch").get<int>();
  e.lr = j.at("lr").get<double>();
  e.train_loss = j.at("train_loss").get<double>();
  e.val_loss = j.at("val_loss").get<double>();
  e.steps = j.value("steps", int64_t{0});
  e.val_auroc = j.at("val_auroc").is_null() ? std::nan("") : j.at("val_auroc").get<double>();
  e.seconds = j.at("seconds").get<double>();
  return e;
}

// Copies of a module's parameters and buffers (the best epoch so far).
void CopyState(const torch::nn::Module& from, torch::nn::Module& to) {
  torch::NoGradGuard no_grad;
  auto dst_p = to.named_parameters();
  for (const auto& p : from.named_parameters()) dst_p[p.key()].copy_(p.value());
  auto dst_b = to.named_buffers();
  for (const auto& b : from.named_buffers()) dst_b[b.key()].copy_(b.value());
}

std::unique_ptr<torch::optim::Optimizer> MakeOptimizer(const TrainOptions& o, ClassifierNet& net,
                                                       double lr) {
  if (o.optimizer == "sgd") {
    return std::make_unique<torch::optim::SGD>(
        net->parameters(),
        torch::optim::SGDOptions(lr).momentum(0.9).nesterov(true).weight_decay(o.weight_decay));
  }
  return std::make_unique<torch::optim::AdamW>(
      net->parameters(), torch::optim::AdamWOptions(lr).weight_decay(o.weight_decay));
}

// Learning rate at optimiser step `step` of `total`: linear warm-up, then cosine to 0.
double LrAt(double peak, int64_t step, int64_t warmup, int64_t total) {
  if (step < warmup) return peak * static_cast<double>(step + 1) / static_cast<double>(warmup);
  const double t = static_cast<double>(step - warmup) /
                   static_cast<double>(std::max<int64_t>(1, total - warmup));
  return peak * 0.5 * (1.0 + std::cos(M_PI * t));
}

// The training draws of one epoch: item indices and their augmentations.
void EpochDraws(const TrainOptions& o, const std::vector<Item>& train, int epoch,
                std::vector<int64_t>* order, std::vector<Augment>* augments) {
  const auto n = static_cast<int64_t>(train.size());
  const int64_t draws = o.epoch_items > 0 ? o.epoch_items : n;
  Rng rng(o.seed, static_cast<uint64_t>(epoch), kSamplerStream);
  order->clear();
  if (o.balance == "sampler") {
    std::vector<int64_t> by_class[2];
    for (int64_t i = 0; i < n; ++i) by_class[train[static_cast<size_t>(i)].label].push_back(i);
    for (int64_t k = 0; k < draws; ++k) {
      const auto& cls = by_class[rng.NextU32() & 1u];
      order->push_back(cls[rng.UniformInt(cls.size())]);
    }
  } else {
    // Shuffled passes, as many as the draws need; the last one cut short.
    std::vector<int64_t> pass(static_cast<size_t>(n));
    while (static_cast<int64_t>(order->size()) < draws) {
      std::iota(pass.begin(), pass.end(), 0);
      for (int64_t i = n - 1; i > 0; --i) {
        std::swap(pass[static_cast<size_t>(i)], pass[rng.UniformInt(static_cast<uint64_t>(i + 1))]);
      }
      const int64_t take = std::min<int64_t>(n, draws - static_cast<int64_t>(order->size()));
      order->insert(order->end(), pass.begin(), pass.begin() + take);
    }
  }
  Rng aug_rng(o.seed, static_cast<uint64_t>(epoch), Stream::kInput);
  augments->clear();
  for (int64_t k = 0; k < draws; ++k) {
    augments->push_back(DrawAugment(aug_rng, o.augment, o.shift > 0.0, o.jitter));
  }
}

struct LoadedModel {
  ModelSpec spec;
  InputSpec input;
  // As trained (model.json "tiles"; off for models from before tiling).
  TileOptions tiles;
  json meta;
  ClassifierNet net{nullptr};
};

LoadedModel LoadModel(const std::string& model_dir) {
  const fs::path dir(model_dir);
  const fs::path json_path = dir / "model.json";
  std::error_code ec;
  if (!fs::exists(json_path, ec) || !fs::exists(dir / "weights.pt", ec)) {
    throw Error("the folder holds no trained model (model.json and weights.pt)", model_dir,
                "give a folder written by flawforge train (-o)");
  }
  LoadedModel m;
  m.meta = ReadJsonFile(json_path);
  try {
    m.spec = ModelSpecFromJson(m.meta.at("model"), json_path.string());
    const json& in = m.meta.at("input");
    m.input = MakeInputSpec(in.at("size").get<int>(), in.at("channels").get<int>(),
                            in.at("normal_map").get<bool>());
    m.input.mean = in.at("mean").get<std::array<float, 3>>();
    m.input.std = in.at("std").get<std::array<float, 3>>();
    const json t = m.meta.value("tiles", json());
    if (!t.is_null()) {
      m.tiles.size = t.at("size").get<int>();
      m.tiles.stride = t.at("stride").get<int>();
      m.tiles.ng_min_pixels = t.at("ng_min_pixels").get<int64_t>();
    }
  } catch (const json::exception& e) {
    throw Error(std::string("bad model description: ") + e.what(), json_path.string(),
                "the model folder was not written by flawforge train, or is damaged");
  }
  if (m.input.channels != m.spec.in_channels) {
    throw Error("model.json's input channels differ from the model's", json_path.string());
  }
  m.net = ClassifierNet(m.spec);
  LoadWeights(m.net, (dir / "weights.pt").string());
  m.net->eval();
  return m;
}

// Scores of `images` under `m`: per image, the maximum over its tiles when
// `tiles` is on. `n_scored` (if given) receives the number of inputs scored.
std::vector<double> ScoreWithModel(LoadedModel& m, const std::vector<Item>& images,
                                   const TileOptions& tiles, int threads, int batch_size,
                                   int64_t* n_scored) {
  const std::vector<Item> tile_items = tiles.enabled() ? TileItems(images, tiles) : images;
  if (n_scored != nullptr) *n_scored = static_cast<int64_t>(tile_items.size());
  BatchLoader loader(tile_items, m.input, ThreadsOrAll(threads), 0);
  const std::vector<double> scores = ScoreAll(m.net, loader, batch_size).scores;
  return tiles.enabled() ? MaxOverTiles(images, tile_items, scores) : scores;
}

int DetectChannels(const Item& item) {
  const cv::Mat raw = image::Read(item.path);
  return raw.channels() == 1 ? 1 : 3;
}

}  // namespace

void TrainOptions::Check() const {
  FF_CHECK_OPTION(!dataset.empty(), "dataset", "name the training dataset");
  FF_CHECK_OPTION(!output_dir.empty(), "output", "name the model folder (-o)");
  ModelSpec s;
  s.arch = arch;
  s.width = width;
  s.Check();
  FF_CHECK_OPTION(input_size >= 16 && input_size <= 1024, "input-size", "use 16..1024 pixels");
  FF_CHECK_OPTION(channels == 0 || channels == 1 || channels == 3, "channels",
                  "use 0 (from the images), 1 or 3");
  FF_CHECK_OPTION(epochs >= 1, "epochs", "train for at least one epoch");
  FF_CHECK_OPTION(batch_size >= 2, "batch", "use a batch of at least 2 (batch norm)");
  FF_CHECK_OPTION(lr >= 0.0 && lr < 10.0, "lr", "use a learning rate in [0, 10), 0 = default");
  FF_CHECK_OPTION(optimizer == "adamw" || optimizer == "sgd", "optimizer", "use adamw or sgd");
  FF_CHECK_OPTION(weight_decay >= 0.0, "weight-decay", "use a non-negative weight decay");
  FF_CHECK_OPTION(warmup_epochs >= 0.0, "warmup-epochs", "use a non-negative warm-up");
  FF_CHECK_OPTION(threads >= 0, "threads", "use 0 (all cores) or a positive count");
  FF_CHECK_OPTION(balance == "sampler" || balance == "loss" || balance == "none", "balance",
                  "use sampler, loss or none");
  FF_CHECK_OPTION(augment == "flip_rot" || augment == "flip" || augment == "none", "augment",
                  "use flip_rot, flip or none");
  FF_CHECK_OPTION(shift >= 0.0 && shift <= 0.5, "shift",
                  "use a fraction of the tile's side in [0, 0.5], 0 = no shift");
  FF_CHECK_OPTION(shift == 0.0 || tiles.enabled(), "shift",
                  "--shift moves training tiles: give --tiles too, or leave --shift out");
  FF_CHECK_OPTION(jitter >= 0.0 && jitter < 1.0, "jitter", "use [0, 1), 0 = none");
  FF_CHECK_OPTION(normal_map == "auto" || normal_map == "yes" || normal_map == "no", "normal-map",
                  "use auto, yes or no");
  FF_CHECK_OPTION(val_fraction > 0.0 && val_fraction < 1.0, "val-fraction", "use (0, 1)");
  FF_CHECK_OPTION(patience >= 0, "patience", "use 0 (never stop early) or more epochs");
  FF_CHECK_OPTION(precise_bn_batches >= 0, "precise-bn",
                  "use 0 (keep the running averages) or a number of batches");
  FF_CHECK_OPTION(cache_mb >= 0, "cache-mb", "use a non-negative cache size");
  FF_CHECK_OPTION(max_epochs_this_run >= 0, "max-epochs-this-run", "use 0 (no limit) or more");
  FF_CHECK_OPTION(epoch_items >= 0, "epoch-items",
                  "use 0 (one pass over the training set) or a number of draws per epoch");
  tiles.Check();
  threshold_rule.Check();
}

TrainOptions ApplyPreset(const std::string& preset, TrainOptions o) {
  if (preset == "fast") {
    o.input_size = 128;
    o.width = 0.5;
    o.epochs = 15;
    return o;
  }
  if (preset == "paper") {
    o.input_size = 200;
    o.width = 1.0;
    return o;
  }
  throw Error("unknown preset '" + preset + "'", "--preset", "use fast or paper");
}

metrics::ThresholdRule ParseThresholdRule(const std::string& text) {
  metrics::ThresholdRule r;
  const auto colon = text.find(':');
  r.kind = text.substr(0, colon);
  if (colon != std::string::npos) {
    const std::string v = text.substr(colon + 1);
    char* end = nullptr;
    r.value = std::strtod(v.c_str(), &end);
    if (v.empty() || end == nullptr || *end != '\0') {
      throw Error("bad threshold rule value '" + v + "'", "--threshold-rule",
                  "use max_f1, target_tpr:0.9 or fixed:0.5");
    }
  } else if (r.kind != "max_f1") {
    throw Error("the threshold rule '" + text + "' needs a value", "--threshold-rule",
                "use max_f1, target_tpr:0.9 or fixed:0.5");
  }
  if (r.kind != "max_f1" && r.kind != "target_tpr" && r.kind != "fixed") {
    throw Error("unknown threshold rule '" + r.kind + "'", "--threshold-rule",
                "use max_f1, target_tpr:0.9 or fixed:0.5");
  }
  r.Check();
  return r;
}

TrainResult Train(const TrainOptions& opts) {
  opts.Check();
  TrainOptions o = opts;
  if (o.lr == 0.0) o.lr = o.optimizer == "sgd" ? 0.05 : 1e-3;
  const fs::path out(o.output_dir);
  EnsureDir(out);
  std::error_code ec;
  const bool has_checkpoint = fs::exists(out / "checkpoint.json", ec);
  if (!o.resume && (has_checkpoint || fs::exists(out / "model.json", ec))) {
    throw Error("the model folder already holds a model", o.output_dir,
                "pass --resume to continue its training, or choose another folder");
  }
  if (o.resume && !has_checkpoint) {
    throw Error("--resume: the model folder holds no checkpoint", o.output_dir,
                "start without --resume");
  }
  SetTorchThreads(o.threads);

  const Dataset ds = OpenDataset(o.dataset, /*whole_images=*/o.tiles.enabled());
  const TrainValSplit split = SplitTrainVal(ds, o.seed, o.val_fraction);
  // With tiles, training sees labelled tiles and validation scores images
  // by their tiles; the split is by image, so no image straddles the two.
  int64_t unlabelled_ng = 0;
  const std::vector<Item> train_items =
      o.tiles.enabled() ? LabelledTiles(split.train, o.tiles, &unlabelled_ng,
                                        static_cast<int>(std::lround(o.shift * o.tiles.size)))
                        : split.train;
  const std::vector<Item> val_tiles =
      o.tiles.enabled() ? TileItems(split.val, o.tiles) : std::vector<Item>();
  if (o.tiles.enabled()) {
    const auto n = ClassCounts(train_items);
    std::ostringstream os;
    os << "tiles " << TilesText(o.tiles) << ": " << train_items.size() << " training tiles ("
       << n[0] << " OK, " << n[1] << " NG) from " << split.train.size() << " images, "
       << val_tiles.size() << " validation tiles from " << split.val.size() << " images";
    if (unlabelled_ng > 0) {
      os << "; " << unlabelled_ng << " NG training image(s) without a mask left out";
    }
    if (o.input_size != o.tiles.size) {
      os << "; tiles resized from " << o.tiles.size << " to " << o.input_size << " px";
    }
    Info(os.str());
    if (n[0] == 0 || n[1] == 0) {
      throw Error("tiling left no " + std::string(n[1] == 0 ? "NG" : "OK") +
                      " training tile (NG tiles need defect masks: " +
                      std::to_string(unlabelled_ng) + " NG image(s) had none)",
                  o.dataset,
                  "train on a flawforge dataset (its manifest has the masks), an MVTec folder "
                  "with ground_truth/, or an ImageFolder with NAME_mask.png beside each NG "
                  "image; or train without --tiles");
    }
  }
  const bool normal_map = o.normal_map == "auto" ? ds.normal_map : o.normal_map == "yes";
  int channels = o.channels;
  if (channels == 0) channels = normal_map ? 3 : DetectChannels(train_items.front());
  ModelSpec spec;
  spec.arch = o.arch;
  spec.width = o.width;
  spec.in_channels = channels;
  spec.dropout = o.arch == "mobilenet_v2" ? 0.2 : 0.0;
  const InputSpec input = MakeInputSpec(o.input_size, channels, normal_map);
  const auto train_counts = ClassCounts(train_items);
  {
    std::ostringstream os;
    os << "training " << o.arch << " (width " << o.width << ", " << o.input_size << " px, "
       << channels << " channel(s)" << (normal_map ? ", normal maps" : "") << ") on "
       << train_items.size() << " items (" << train_counts[0] << " OK, " << train_counts[1]
       << " NG), validating on " << split.val.size() << " (" << split.how << ")";
    Info(os.str());
  }

  torch::manual_seed(o.seed);
  ClassifierNet net = MakeClassifier(spec);
  if (!o.backbone.empty()) InitFromBackbone(o.backbone, input.size, input.normal_map, *net);
  ClassifierNet best(spec);
  CopyState(*net, *best);
  auto optimizer = MakeOptimizer(o, net, o.lr);

  const int threads = ThreadsOrAll(o.threads);
  BatchLoader train_loader(train_items, input, threads, o.cache_mb << 20);
  BatchLoader val_loader(o.tiles.enabled() ? val_tiles : split.val, input, threads,
                         o.cache_mb << 20);
  const auto n_train = static_cast<int64_t>(train_items.size());
  const int64_t batch = std::min<int64_t>(o.batch_size, n_train);
  const int64_t epoch_draws = o.epoch_items > 0 ? o.epoch_items : n_train;
  const int64_t steps_per_epoch =
      std::max<int64_t>(1, epoch_draws / batch);  // drop the last partial batch
  const int64_t total_steps = steps_per_epoch * o.epochs;
  const auto warmup_steps = static_cast<int64_t>(std::llround(o.warmup_epochs * steps_per_epoch));
  torch::Tensor class_weights;
  if (o.balance == "loss") {
    class_weights = torch::tensor({static_cast<float>(n_train) / (2.0f * train_counts[0]),
                                   static_cast<float>(n_train) / (2.0f * train_counts[1])});
  }

  TrainResult result;
  result.train_items = n_train;
  result.val_items = static_cast<int64_t>(split.val.size());
  result.unlabelled_ng_images = unlabelled_ng;
  double best_val_loss = std::numeric_limits<double>::infinity();
  int first_epoch = 1;
  bool stopped = false;
  const json fingerprint = Fingerprint(o, spec, input);
  if (o.resume) {
    const json ck = ReadJsonFile(out / "checkpoint.json");
    if (ck.value("fingerprint", json()) != fingerprint) {
      throw Error("--resume: the options differ from those the checkpoint was trained with",
                  (out / "checkpoint.json").string(),
                  "resume with the same options (" + ck.value("fingerprint", json()).dump() + ")");
    }
    torch::serialize::InputArchive archive;
    archive.load_from((out / "checkpoint.pt").string());
    torch::serialize::InputArchive model_ar, best_ar, optim_ar;
    archive.read("model", model_ar);
    archive.read("best", best_ar);
    archive.read("optimizer", optim_ar);
    net->load(model_ar);
    best->load(best_ar);
    optimizer->load(optim_ar);
    for (const auto& e : ck.at("history")) result.history.push_back(EpochFromJson(e));
    result.best_epoch = ck.at("best_epoch").get<int>();
    best_val_loss = ck.at("best_val_loss").get<double>();
    stopped = ck.at("stopped").get<bool>();
    first_epoch = ck.at("epoch").get<int>() + 1;
    Info("resuming after epoch " + std::to_string(first_epoch - 1));
  }

  int epochs_this_run = 0;
  for (int epoch = first_epoch; epoch <= o.epochs && !stopped; ++epoch) {
    if (o.max_epochs_this_run > 0 && epochs_this_run == o.max_epochs_this_run) {
      result.finished = false;
      Info("stopping after " + std::to_string(epochs_this_run) +
           " epoch(s) as asked; continue with --resume");
      return result;
    }
    ++epochs_this_run;
    const auto t0 = std::chrono::steady_clock::now();
    // Reseeded per epoch, so dropout draws do not depend on where a run resumed.
    torch::manual_seed(MixSeed(o.seed, static_cast<uint64_t>(epoch)));
    std::vector<int64_t> order;
    std::vector<Augment> augments;
    EpochDraws(o, train_items, epoch, &order, &augments);
    // Loader seconds (decoding, augmenting, filling, on the loader's own threads beside the
    // training step) and seconds the step waited for a batch: data loading is the bottleneck
    // only when the wait is a sizeable share of the epoch.
    double load_seconds = 0.0, wait_seconds = 0.0;
    auto make_batch = [&](int64_t step) {
      const auto load_start = std::chrono::steady_clock::now();
      torch::Tensor x = torch::empty({batch, input.channels, input.size, input.size});
      std::vector<int64_t> idx(order.begin() + step * batch, order.begin() + (step + 1) * batch);
      std::vector<Augment> aug(augments.begin() + step * batch,
                               augments.begin() + (step + 1) * batch);
      train_loader.Fill(idx, aug, x.data_ptr<float>());
      std::vector<int64_t> labels;
      for (const int64_t i : idx) labels.push_back(train_items[static_cast<size_t>(i)].label);
      // One batch is loaded at a time (the next starts after this one was taken).
      load_seconds +=
          std::chrono::duration<double>(std::chrono::steady_clock::now() - load_start).count();
      // Channels-last (NHWC) batches: oneDNN's convolutions then run without reordering
      // every activation to and from its blocked layout; the arithmetic is the same.
      return std::make_pair(x.contiguous(torch::MemoryFormat::ChannelsLast),
                            torch::tensor(labels, torch::kLong));
    };
    net->train();
    double loss_sum = 0.0;
    double lr = o.lr;
    // Decoding of the next batch overlaps the current step.
    std::future<std::pair<torch::Tensor, torch::Tensor>> next =
        std::async(std::launch::async, make_batch, int64_t{0});
    for (int64_t step = 0; step < steps_per_epoch; ++step) {
      const auto wait_start = std::chrono::steady_clock::now();
      auto [x, y] = next.get();
      wait_seconds +=
          std::chrono::duration<double>(std::chrono::steady_clock::now() - wait_start).count();
      if (step + 1 < steps_per_epoch) next = std::async(std::launch::async, make_batch, step + 1);
      lr = LrAt(o.lr, (epoch - 1) * steps_per_epoch + step, warmup_steps, total_steps);
      for (auto& group : optimizer->param_groups()) group.options().set_lr(lr);
      optimizer->zero_grad();
      auto ce = torch::nn::functional::CrossEntropyFuncOptions();
      if (class_weights.defined()) ce.weight(class_weights);
      const torch::Tensor loss = torch::nn::functional::cross_entropy(net->forward(x), y, ce);
      loss.backward();
      optimizer->step();
      loss_sum += loss.item<double>();
    }
    const double epoch_load_seconds = load_seconds;
    RecalibrateBatchNorm(net, std::min<int64_t>(o.precise_bn_batches, steps_per_epoch),
                         [&](int64_t b) { return make_batch(b).first; });
    const Scored val = ScoreImagesWith(net, val_loader, o.batch_size, split.val, val_tiles);
    EpochRecord rec;
    rec.epoch = epoch;
    rec.lr = lr;
    rec.train_loss = loss_sum / static_cast<double>(steps_per_epoch);
    rec.steps = steps_per_epoch;
    rec.val_loss = val.loss;
    rec.val_auroc = metrics::Auroc(ToScored(split.val, val.scores));
    rec.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    result.history.push_back(rec);
    if (val.loss < best_val_loss) {
      best_val_loss = val.loss;
      result.best_epoch = epoch;
      CopyState(*net, *best);
    } else if (o.patience > 0 && epoch - result.best_epoch >= o.patience) {
      stopped = true;
      Info("early stop: no better validation loss for " + std::to_string(o.patience) + " epochs");
    }
    char line[200];
    std::snprintf(line, sizeof(line),
                  "epoch %d/%d: lr %.3g, train loss %.4f, val loss %.4f, val AUROC %.4f (%.1f s)",
                  epoch, o.epochs, lr, rec.train_loss, rec.val_loss, rec.val_auroc, rec.seconds);
    Info(line);
    std::snprintf(line, sizeof(line),
                  "  data: loader %.0f images/s (beside training), training waited %.2f s for it",
                  static_cast<double>(steps_per_epoch * batch) / std::max(epoch_load_seconds, 1e-9),
                  wait_seconds);
    Info(line);

    // Checkpoint: archive first, then the JSON that points at it.
    torch::serialize::OutputArchive archive, model_ar, best_ar, optim_ar;
    net->save(model_ar);
    best->save(best_ar);
    optimizer->save(optim_ar);
    archive.write("model", model_ar);
    archive.write("best", best_ar);
    archive.write("optimizer", optim_ar);
    SaveArchiveAtomic(archive, out / "checkpoint.pt");
    json hist = json::array();
    for (const auto& e : result.history) hist.push_back(ToJson(e));
    const json ck = {{"epoch", epoch},
                     {"history", hist},
                     {"best_epoch", result.best_epoch},
                     {"best_val_loss", best_val_loss},
                     {"stopped", stopped},
                     {"fingerprint", fingerprint}};
    WriteFileAtomic(out / "checkpoint.json", ck.dump(2) + "\n");
  }

  // The kept model: the epoch with the lowest validation loss.
  CopyState(*best, *net);
  net->eval();
  const Scored val = ScoreImagesWith(net, val_loader, o.batch_size, split.val, val_tiles);
  const std::vector<metrics::ScoredItem> val_items = ToScored(split.val, val.scores);
  result.threshold = metrics::SelectThreshold(val_items, o.threshold_rule);
  result.val_auroc = metrics::Auroc(val_items);
  if (auto w = metrics::VisibilityWarning(result.val_auroc, o.tiles.enabled())) {
    result.warnings.push_back(*w);
  }

  {
    torch::serialize::OutputArchive archive;
    net->save(archive);
    SaveArchiveAtomic(archive, out / "weights.pt");
  }
  {
    const fs::path tmp = out / "model.pt.ff-tmp";
    ExportTorchScript(net).save(tmp.string());
    fs::rename(tmp, out / "model.pt");
  }
  json scores = json::array();
  for (const auto& s : val_items) {
    scores.push_back({{"name", s.path},
                      {"label", s.label},
                      {"score", s.score},
                      {"depth_um", NumberOrNull(s.depth_um)}});
  }
  WriteFileAtomic(out / "val_scores.json", scores.dump(1) + "\n");
  json hist = json::array();
  for (const auto& e : result.history) hist.push_back(ToJson(e));
  const auto val_counts = ClassCounts(split.val);
  const json meta = {{"format", "flawforge-classifier"},
                     {"format_version", 1},
                     {"model", ToJson(spec)},
                     {"input",
                      {{"size", input.size},
                       {"channels", input.channels},
                       {"normal_map", input.normal_map},
                       {"mean", input.mean},
                       {"std", input.std},
                       {"layout",
                        "N x C x H x W float, RGB order, (v - mean) / std with v = pixel / max "
                        "(255 for 8-bit, 65535 for 16-bit), resized to size x size"}}},
                     {"tiles", ToJson(o.tiles)},
                     {"warnings", result.warnings},
                     {"class_names", {"OK", "NG"}},
                     {"score", "softmax probability of class 1 (NG)"},
                     {"threshold", result.threshold},
                     {"threshold_rule", RuleText(o.threshold_rule) + " on validation"},
                     {"validation",
                      {{"items", split.val.size()},
                       {"ok", val_counts[0]},
                       {"ng", val_counts[1]},
                       {"auroc", NumberOrNull(result.val_auroc)},
                       {"loss", val.loss},
                       {"split", split.how},
                       {"per", o.tiles.enabled() ? "image, the maximum over its tiles" : "item"}}},
                     {"training",
                      {{"dataset", fs::path(o.dataset).filename().string()},
                       {"dataset_layout", ds.layout},
                       {"items", n_train},
                       {"ok", train_counts[0]},
                       {"ng", train_counts[1]},
                       {"images", split.train.size()},
                       {"unlabelled_ng_images", unlabelled_ng},
                       {"options", fingerprint},
                       {"threads", threads},
                       {"best_epoch", result.best_epoch},
                       {"history", hist}}},
                     {"files", {{"weights", "weights.pt"}, {"torchscript", "model.pt"}}}};
  WriteFileAtomic(out / "model.json", meta.dump(2) + "\n");
  return result;
}

void EvaluateOptions::Check() const {
  FF_CHECK_OPTION(!model_dir.empty(), "model", "name the model folder");
  FF_CHECK_OPTION(!dataset.empty(), "dataset", "name the test dataset");
  FF_CHECK_OPTION(!output_dir.empty(), "output", "name the output folder (-o)");
  FF_CHECK_OPTION(normal_map == "auto" || normal_map == "yes" || normal_map == "no", "normal-map",
                  "use auto, yes or no");
  FF_CHECK_OPTION(threads >= 0, "threads", "use 0 (all cores) or a positive count");
  FF_CHECK_OPTION(batch_size >= 1, "batch", "use a positive batch size");
  FF_CHECK_OPTION(gallery_per_outcome >= 0, "gallery", "use a non-negative count");
  for (size_t i = 1; i < depth_edges_um.size(); ++i) {
    FF_CHECK_OPTION(depth_edges_um[i] > depth_edges_um[i - 1], "depth-bins",
                    "give increasing depth edges in µm");
  }
  if (!threshold_rule.empty()) ParseThresholdRule(threshold_rule);
  if (!tiles.empty()) ParseTiles(tiles);
}

EvaluateResult Evaluate(const EvaluateOptions& o) {
  o.Check();
  SetTorchThreads(o.threads);
  LoadedModel m = LoadModel(o.model_dir);
  const TileOptions tiles = o.tiles.empty() ? m.tiles : ParseTiles(o.tiles);
  const Dataset ds = OpenDataset(o.dataset, /*whole_images=*/tiles.enabled());
  const std::vector<Item> items = TestItems(ds);
  InputSpec input = m.input;
  if (o.normal_map != "auto" && (o.normal_map == "yes") != input.normal_map) {
    throw Error(
        "the model was trained on " +
            std::string(input.normal_map ? "normal maps" : "images that are not normal maps"),
        o.model_dir, "evaluate it on the same kind of images (or leave --normal-map auto)");
  }
  int64_t n_tiles = 0;
  const std::vector<double> scores =
      ScoreWithModel(m, items, tiles, o.threads, o.batch_size, &n_tiles);
  EvaluateResult result;
  result.items = ToScored(items, scores);
  for (const auto& w : m.meta.value("warnings", json::array())) {
    result.warnings.push_back(w.get<std::string>());
  }

  double threshold = m.meta.at("threshold").get<double>();
  std::string rule_text = m.meta.value("threshold_rule", std::string("model's"));
  if (!o.threshold_rule.empty()) {
    const metrics::ThresholdRule rule = ParseThresholdRule(o.threshold_rule);
    if (rule.kind == "fixed") {
      threshold = rule.value;
      rule_text = RuleText(rule);
    } else {
      std::vector<metrics::ScoredItem> val;
      const fs::path vs = fs::path(o.model_dir) / "val_scores.json";
      for (const auto& j : ReadJsonFile(vs)) {
        metrics::ScoredItem s;
        s.score = j.at("score").get<double>();
        s.label = j.at("label").get<int>();
        val.push_back(s);
      }
      threshold = metrics::SelectThreshold(val, rule);
      rule_text = RuleText(rule) + " on the model's validation set";
    }
  }
  const std::vector<double> edges = o.depth_edges_um.empty() ? ds.depth_edges_um : o.depth_edges_um;
  result.report = metrics::EvaluateScores(result.items, threshold, edges);
  result.report.threshold_rule = rule_text;

  const fs::path out(o.output_dir);
  EnsureDir(out);
  json mj = metrics::ToJson(result.report);
  mj["test_items"] = items.size();
  mj["model"] = fs::path(o.model_dir).filename().string();
  mj["dataset_layout"] = ds.layout;
  mj["tiles"] = TilesText(tiles);
  mj["test_tiles"] = tiles.enabled() ? json(n_tiles) : json(nullptr);
  mj["scores"] = tiles.enabled() ? "per image: the maximum over its tiles" : "per item";
  mj["validation_auroc"] =
      m.meta.contains("validation") ? m.meta["validation"].value("auroc", json()) : json(nullptr);
  mj["warnings"] = result.warnings;
  WriteFileAtomic(out / "metrics.json", mj.dump(2) + "\n");
  std::string csv = "name,label,score,predicted,depth_um\n";
  for (const auto& s : result.items) {
    char buf[128];
    std::snprintf(buf, sizeof(buf), ",%d,%.6f,%d,", s.label, s.score, s.score >= threshold ? 1 : 0);
    csv += s.path + buf + (std::isfinite(s.depth_um) ? std::to_string(s.depth_um) : "") + "\n";
  }
  WriteFileAtomic(out / "scores.csv", csv);

  // The gallery: the most confident mistakes and the least confident hits.
  report::ReportInput page;
  page.title =
      o.title.empty() ? "flawforge evaluate: " + fs::path(o.dataset).filename().string() : o.title;
  page.provenance = o.provenance;
  page.provenance.emplace_back("model", o.model_dir);
  page.provenance.emplace_back("architecture", m.spec.arch + " (width " +
                                                   std::to_string(m.spec.width).substr(0, 4) +
                                                   ", " + std::to_string(input.size) + " px)");
  page.provenance.emplace_back(
      "test set", o.dataset + " (" + ds.layout + ", " + std::to_string(items.size()) + " items)");
  page.provenance.emplace_back("threshold", std::to_string(threshold) + " (" + rule_text + ")");
  page.provenance.emplace_back(
      "tiles", tiles.enabled() ? TilesText(tiles) +
                                     " (SIZE:STRIDE px at the images' own "
                                     "resolution; " +
                                     std::to_string(n_tiles) +
                                     " tiles; an image's score is the maximum over its tiles)"
                               : std::string("none (whole images resized to the input)"));
  page.warnings = result.warnings;
  page.classification = result.report;
  for (const std::string outcome : {"TP", "FP", "FN", "TN"}) {
    std::vector<size_t> idx;
    for (size_t i = 0; i < result.items.size(); ++i) {
      const bool pred = result.items[i].score >= threshold;
      const bool ng = result.items[i].label == 1;
      const std::string oc = ng ? (pred ? "TP" : "FN") : (pred ? "FP" : "TN");
      if (oc == outcome) idx.push_back(i);
    }
    // FP: highest scores first; FN: lowest; TP / TN: closest to the threshold.
    std::stable_sort(idx.begin(), idx.end(), [&](size_t a, size_t b) {
      const double sa = result.items[a].score, sb = result.items[b].score;
      if (outcome == "FP") return sa > sb;
      if (outcome == "FN") return sa < sb;
      if (outcome == "TP") return sa < sb;
      return sa > sb;
    });
    for (size_t k = 0; k < idx.size() && k < static_cast<size_t>(o.gallery_per_outcome); ++k) {
      report::GalleryItem g;
      g.image = GalleryImage(items[idx[k]], 160);
      g.outcome = outcome;
      g.score = result.items[idx[k]].score;
      g.path = result.items[idx[k]].path;
      g.depth_um = result.items[idx[k]].depth_um;
      page.gallery.push_back(std::move(g));
    }
  }
  report::WriteReportHtml(page, (out / "report.html").string());
  return result;
}

void TstrOptions::Check() const {
  FF_CHECK_OPTION(!synthetic.empty(), "synthetic", "name the synthetic dataset (--synthetic)");
  FF_CHECK_OPTION(!real.empty(), "real", "name the real dataset (--real)");
  FF_CHECK_OPTION(!output_dir.empty(), "output", "name the output folder (-o)");
  FF_CHECK_OPTION(protocol == "tstr" || protocol == "trts", "protocol", "use tstr or trts");
}

TstrResult RunTstr(const TstrOptions& o) {
  o.Check();
  const bool tstr = o.protocol == "tstr";
  TrainOptions t = o.train;
  t.dataset = tstr ? o.synthetic : o.real;
  t.output_dir = (fs::path(o.output_dir) / "model").string();
  TstrResult r;
  r.train = Train(t);
  if (!r.train.finished) return r;
  EvaluateOptions e;
  e.model_dir = t.output_dir;
  e.dataset = tstr ? o.real : o.synthetic;
  e.output_dir = o.output_dir;
  e.threads = t.threads;
  e.title = tstr ? "TSTR: trained on synthetic, tested on real"
                 : "TRTS: trained on real, tested on synthetic";
  e.provenance = {{"protocol", o.protocol},
                  {"trained on", t.dataset},
                  {"threshold", RuleText(t.threshold_rule) + " on the training set's validation"}};
  r.evaluate = Evaluate(e);
  return r;
}

std::vector<double> ScoreImages(const std::string& model_dir, const std::vector<Item>& images,
                                const std::string& tiles, int threads) {
  SetTorchThreads(threads);
  LoadedModel m = LoadModel(model_dir);
  return ScoreWithModel(m, images, tiles.empty() ? m.tiles : ParseTiles(tiles), threads, 64,
                        nullptr);
}

std::vector<std::vector<float>> ExtractFeatures(const std::string& model_dir,
                                                const std::vector<std::string>& image_paths,
                                                int threads) {
  SetTorchThreads(threads);
  LoadedModel m = LoadModel(model_dir);
  std::vector<Item> items;
  for (const auto& p : image_paths) {
    Item it;
    it.path = p;
    it.name = p;
    items.push_back(it);
  }
  BatchLoader loader(items, m.input, ThreadsOrAll(threads), 0);
  std::vector<std::vector<float>> out;
  c10::InferenceMode inference;
  const FoldedBatchNorm folded(*m.net);
  const auto n = static_cast<int64_t>(items.size());
  for (int64_t begin = 0; begin < n; begin += 64) {
    const int64_t end = std::min<int64_t>(n, begin + 64);
    std::vector<int64_t> idx(static_cast<size_t>(end - begin));
    std::iota(idx.begin(), idx.end(), begin);
    torch::Tensor x = torch::empty({end - begin, m.input.channels, m.input.size, m.input.size});
    loader.Fill(idx, {}, x.data_ptr<float>());
    const torch::Tensor f =
        m.net->features(x.contiguous(torch::MemoryFormat::ChannelsLast)).contiguous();
    const float* p = f.data_ptr<float>();
    for (int64_t i = 0; i < end - begin; ++i) {
      out.emplace_back(p + i * f.size(1), p + (i + 1) * f.size(1));
    }
  }
  return out;
}

}  // namespace flawforge::learn
