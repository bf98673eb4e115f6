// Training a classifier (Train): the data and the model set up, the epochs
// (optimiser steps, precise batch norm, validation), model selection on the
// validation loss with early stopping, checkpoints for --resume, and the
// model folder. Scoring and evaluation are in evaluate.cc.
#include "flawforge/learn/train.h"

#include <torch/script.h>
#include <torch/torch.h>

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <functional>
#include <future>
#include <limits>
#include <memory>
#include <nlohmann/json.hpp>
#include <numeric>
#include <sstream>

#include "flawforge/image/io.h"
#include "flawforge/learn/data.h"
#include "flawforge/learn/models.h"
#include "flawforge/learn/pretrain.h"
#include "flawforge/learn/train_internal.h"
#include "flawforge/metrics/visibility.h"
#include "flawforge/util/error.h"
#include "flawforge/util/file.h"
#include "flawforge/util/log.h"
#include "flawforge/util/rng.h"

namespace flawforge::learn {

void train_internal::ReadCheckpoint(const std::filesystem::path& out,
                                    const std::function<void()>& read) {
  const std::string fix =
      "restore the file, or delete checkpoint.json and checkpoint.pt and train again without "
      "--resume";
  try {
    read();
  } catch (const c10::Error& e) {
    throw Error(
        "--resume: the checkpoint is damaged (" + std::string(e.what_without_backtrace()) + ")",
        (out / "checkpoint.pt").string(), fix);
  } catch (const nlohmann::json::exception& e) {
    throw Error("--resume: the checkpoint is damaged (" + std::string(e.what()) + ")",
                (out / "checkpoint.json").string(), fix);
  }
}

namespace {

using nlohmann::json;
using train_internal::EnsureDir;
using train_internal::NumberOrNull;
using train_internal::ReadCheckpoint;
using train_internal::ReadJsonFile;
using train_internal::RuleText;
using train_internal::ScoreAll;
using train_internal::Scored;
using train_internal::SetTorchThreads;
using train_internal::ThreadsOrAll;
using train_internal::ToScored;

constexpr uint32_t kSamplerStream = static_cast<uint32_t>(Stream::kUser) + 1;

void Info(const std::string& s) { LogLine(LogLevel::kInfo, s); }

// torch archives written to a temporary name and renamed, as every flawforge file.
void SaveArchiveAtomic(torch::serialize::OutputArchive& archive, const fs::path& path) {
  WriteTorchFileAtomic([&](std::ostream& os) { archive.save_to(os); }, path);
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
  if (o.normalize != "dataset") f["normalize"] = o.normalize;
  if (o.select != "val_loss") f["select"] = o.select;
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

int DetectChannels(const Item& item) {
  const cv::Mat raw = image::Read(item.path);
  return raw.channels() == 1 ? 1 : 3;
}

// ------------------------------------------------------------------ setup ----

// The model folder: created; holding no model unless resuming, and a
// checkpoint when resuming.
void CheckModelFolder(const TrainOptions& o, const fs::path& out) {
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
}

// What is trained on and validated on, and the model that learns it.
struct TrainingData {
  Dataset dataset;
  TrainValSplit split;
  // The training items: split.train, or its labelled tiles when tiling.
  std::vector<Item> train_items;
  // The validation images' tiles (tiling only; validation scores images by them).
  std::vector<Item> val_tiles;
  // NG training images left out of tiling for want of a mask.
  int64_t unlabelled_ng = 0;
  std::array<int64_t, 2> train_counts{};
  ModelSpec spec;
  InputSpec input;
};

// Logs the tiles of training and validation; throws when a class has none.
void CheckTiles(const TrainOptions& o, const TrainingData& d) {
  const auto n = ClassCounts(d.train_items);
  std::ostringstream os;
  os << "tiles " << TilesText(o.tiles) << ": " << d.train_items.size() << " training tiles ("
     << n[0] << " OK, " << n[1] << " NG) from " << d.split.train.size() << " images, "
     << d.val_tiles.size() << " validation tiles from " << d.split.val.size() << " images";
  if (d.unlabelled_ng > 0) {
    os << "; " << d.unlabelled_ng << " NG training image(s) without a mask left out";
  }
  if (o.input_size != o.tiles.size) {
    os << "; tiles resized from " << o.tiles.size << " to " << o.input_size << " px";
  }
  Info(os.str());
  if (n[0] == 0 || n[1] == 0) {
    throw Error("tiling left no " + std::string(n[1] == 0 ? "NG" : "OK") +
                    " training tile (NG tiles need defect masks: " +
                    std::to_string(d.unlabelled_ng) + " NG image(s) had none)",
                o.dataset,
                "train on a flawforge dataset (its manifest has the masks), an MVTec folder "
                "with ground_truth/, or an ImageFolder with NAME_mask.png beside each NG "
                "image; or train without --tiles");
  }
}

// Opens the dataset, splits it into training and validation (by image, so
// that with tiles no image straddles the two), and chooses the model and
// its input (channels from the first training image unless given).
TrainingData LoadTrainingData(const TrainOptions& o) {
  TrainingData d;
  d.dataset = OpenDataset(o.dataset, /*whole_images=*/o.tiles.enabled());
  d.split = SplitTrainVal(d.dataset, o.seed, o.val_fraction);
  d.train_items = o.tiles.enabled()
                      ? LabelledTiles(d.split.train, o.tiles, &d.unlabelled_ng,
                                      static_cast<int>(std::lround(o.shift * o.tiles.size)))
                      : d.split.train;
  if (o.tiles.enabled()) {
    d.val_tiles = TileItems(d.split.val, o.tiles);
    CheckTiles(o, d);
  }
  const bool normal_map = o.normal_map == "auto" ? d.dataset.normal_map : o.normal_map == "yes";
  int channels = o.channels;
  if (channels == 0) channels = normal_map ? 3 : DetectChannels(d.train_items.front());
  d.spec.arch = o.arch;
  d.spec.width = o.width;
  d.spec.in_channels = channels;
  d.spec.dropout = o.arch == "mobilenet_v2" ? 0.2 : 0.0;
  d.input = MakeInputSpec(o.input_size, channels, normal_map, o.normalize == "image");
  d.train_counts = ClassCounts(d.train_items);
  std::ostringstream os;
  os << "training " << o.arch << " (width " << o.width << ", " << o.input_size << " px, "
     << channels << " channel(s)" << (normal_map ? ", normal maps" : "") << ") on "
     << d.train_items.size() << " items (" << d.train_counts[0] << " OK, " << d.train_counts[1]
     << " NG), validating on " << d.split.val.size() << " (" << d.split.how << ")";
  Info(os.str());
  return d;
}

// The optimiser steps of a run.
struct StepSchedule {
  // Images per step (at most the training set).
  int64_t batch = 0;
  // Steps per epoch: the epoch's draws in whole batches (the last partial one dropped).
  int64_t steps_per_epoch = 0;
  // Steps of the whole run and of the learning rate's warm-up.
  int64_t total_steps = 0, warmup_steps = 0;
};

StepSchedule MakeSchedule(const TrainOptions& o, int64_t n_train) {
  StepSchedule s;
  s.batch = std::min<int64_t>(o.batch_size, n_train);
  const int64_t epoch_draws = o.epoch_items > 0 ? o.epoch_items : n_train;
  s.steps_per_epoch = std::max<int64_t>(1, epoch_draws / s.batch);
  s.total_steps = s.steps_per_epoch * o.epochs;
  s.warmup_steps = static_cast<int64_t>(std::llround(o.warmup_epochs * s.steps_per_epoch));
  return s;
}

// ------------------------------------------------------------ checkpoints ----

// Where training stands between epochs, besides the weights and the history.
struct Progress {
  // Epochs finished (the next one is epochs_done + 1).
  int epochs_done = 0;
  double best_val_loss = std::numeric_limits<double>::infinity();
  // Early stopping ended training.
  bool stopped = false;
};

// Restores the weights, the kept (best) weights, the optimiser, the history
// and the progress from the model folder's checkpoint, which must have been
// trained with the same options (`fingerprint`).
void LoadCheckpoint(const fs::path& out, const json& fingerprint, ClassifierNet& net,
                    ClassifierNet& best, torch::optim::Optimizer& optimizer, TrainResult* result,
                    Progress* progress) {
  const json ck = ReadJsonFile(out / "checkpoint.json");
  if (ck.value("fingerprint", json()) != fingerprint) {
    throw Error("--resume: the options differ from those the checkpoint was trained with",
                (out / "checkpoint.json").string(),
                "resume with the same options (" + ck.value("fingerprint", json()).dump() + ")");
  }
  ReadCheckpoint(out, [&] {
    torch::serialize::InputArchive archive;
    archive.load_from((out / "checkpoint.pt").string());
    torch::serialize::InputArchive model_ar, best_ar, optim_ar;
    archive.read("model", model_ar);
    archive.read("best", best_ar);
    archive.read("optimizer", optim_ar);
    net->load(model_ar);
    best->load(best_ar);
    optimizer.load(optim_ar);
    for (const auto& e : ck.at("history")) result->history.push_back(EpochFromJson(e));
    result->best_epoch = ck.at("best_epoch").get<int>();
    progress->best_val_loss = ck.at("best_val_loss").get<double>();
    progress->stopped = ck.at("stopped").get<bool>();
    progress->epochs_done = ck.at("epoch").get<int>();
  });
  Info("resuming after epoch " + std::to_string(progress->epochs_done));
}

// Checkpoint after an epoch: archive first, then the JSON that points at it.
void SaveCheckpoint(const fs::path& out, const json& fingerprint, ClassifierNet& net,
                    ClassifierNet& best, torch::optim::Optimizer& optimizer,
                    const TrainResult& result, const Progress& progress) {
  torch::serialize::OutputArchive archive, model_ar, best_ar, optim_ar;
  net->save(model_ar);
  best->save(best_ar);
  optimizer.save(optim_ar);
  archive.write("model", model_ar);
  archive.write("best", best_ar);
  archive.write("optimizer", optim_ar);
  SaveArchiveAtomic(archive, out / "checkpoint.pt");
  json hist = json::array();
  for (const auto& e : result.history) hist.push_back(ToJson(e));
  const json ck = {{"epoch", progress.epochs_done},   {"history", hist},
                   {"best_epoch", result.best_epoch}, {"best_val_loss", progress.best_val_loss},
                   {"stopped", progress.stopped},     {"fingerprint", fingerprint}};
  WriteFileAtomic(out / "checkpoint.json", ck.dump(2) + "\n");
}

// ------------------------------------------------------------------ epoch ----

// What every epoch trains and validates with.
struct EpochContext {
  const TrainOptions& o;
  const TrainingData& data;
  const StepSchedule& schedule;
  BatchLoader& train_loader;
  BatchLoader& val_loader;
  // Per-class loss weights (balance: loss); undefined otherwise.
  const torch::Tensor& class_weights;
};

// One epoch's record and where its time went.
struct EpochRun {
  EpochRecord record;
  // Loader seconds (decoding, augmenting, filling, on the loader's own threads beside the
  // training step) and seconds the step waited for a batch: data loading is the bottleneck
  // only when the wait is a sizeable share of the epoch.
  double load_seconds = 0.0, wait_seconds = 0.0;
};

// Epoch `epoch`: the optimiser steps over its draws, the precise-BN
// recalibration, and the validation scores.
EpochRun RunEpoch(const EpochContext& c, int epoch, ClassifierNet& net,
                  torch::optim::Optimizer& optimizer) {
  const TrainOptions& o = c.o;
  const StepSchedule& sched = c.schedule;
  const InputSpec& input = c.data.input;
  const std::vector<Item>& train_items = c.data.train_items;
  const int64_t batch = sched.batch;
  const auto t0 = std::chrono::steady_clock::now();
  // Reseeded per epoch, so dropout draws do not depend on where a run resumed.
  torch::manual_seed(MixSeed(o.seed, static_cast<uint64_t>(epoch)));
  std::vector<int64_t> order;
  std::vector<Augment> augments;
  EpochDraws(o, train_items, epoch, &order, &augments);
  double load_seconds = 0.0, wait_seconds = 0.0;
  auto make_batch = [&](int64_t step) {
    const auto load_start = std::chrono::steady_clock::now();
    torch::Tensor x = torch::empty({batch, input.channels, input.size, input.size});
    std::vector<int64_t> idx(order.begin() + step * batch, order.begin() + (step + 1) * batch);
    std::vector<Augment> aug(augments.begin() + step * batch,
                             augments.begin() + (step + 1) * batch);
    c.train_loader.Fill(idx, aug, x.data_ptr<float>());
    std::vector<int64_t> labels;
    labels.reserve(idx.size());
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
  for (int64_t step = 0; step < sched.steps_per_epoch; ++step) {
    const auto wait_start = std::chrono::steady_clock::now();
    auto [x, y] = next.get();
    wait_seconds +=
        std::chrono::duration<double>(std::chrono::steady_clock::now() - wait_start).count();
    if (step + 1 < sched.steps_per_epoch) {
      next = std::async(std::launch::async, make_batch, step + 1);
    }
    lr = LrAt(o.lr, (epoch - 1) * sched.steps_per_epoch + step, sched.warmup_steps,
              sched.total_steps);
    for (auto& group : optimizer.param_groups()) group.options().set_lr(lr);
    optimizer.zero_grad();
    auto ce = torch::nn::functional::CrossEntropyFuncOptions();
    if (c.class_weights.defined()) ce.weight(c.class_weights);
    const torch::Tensor loss = torch::nn::functional::cross_entropy(net->forward(x), y, ce);
    loss.backward();
    optimizer.step();
    loss_sum += loss.item<double>();
  }
  EpochRun run;
  // The training steps' loading only (the recalibration below loads too).
  run.load_seconds = load_seconds;
  run.wait_seconds = wait_seconds;
  RecalibrateBatchNorm(net, std::min<int64_t>(o.precise_bn_batches, sched.steps_per_epoch),
                       [&](int64_t b) { return make_batch(b).first; });
  const Scored val =
      ScoreImagesWith(net, c.val_loader, o.batch_size, c.data.split.val, c.data.val_tiles);
  EpochRecord& rec = run.record;
  rec.epoch = epoch;
  rec.lr = lr;
  rec.train_loss = loss_sum / static_cast<double>(sched.steps_per_epoch);
  rec.steps = sched.steps_per_epoch;
  rec.val_loss = val.loss;
  rec.val_auroc = metrics::Auroc(ToScored(c.data.split.val, val.scores));
  rec.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return run;
}

// Model selection after an epoch: with select "last", keeps every epoch's
// weights (the last one stays); else keeps them in `best` when its
// validation loss is the lowest so far, and stops after `patience` epochs
// without one.
void SelectModel(const TrainOptions& o, const EpochRecord& rec, ClassifierNet& net,
                 ClassifierNet& best, TrainResult* result, Progress* progress) {
  if (o.select == "last") {
    progress->best_val_loss = std::min(progress->best_val_loss, rec.val_loss);
    result->best_epoch = rec.epoch;
    CopyState(*net, *best);
    return;
  }
  if (rec.val_loss < progress->best_val_loss) {
    progress->best_val_loss = rec.val_loss;
    result->best_epoch = rec.epoch;
    CopyState(*net, *best);
  } else if (o.patience > 0 && rec.epoch - result->best_epoch >= o.patience) {
    progress->stopped = true;
    Info("early stop: no better validation loss for " + std::to_string(o.patience) + " epochs");
  }
}

void LogEpoch(const TrainOptions& o, const StepSchedule& sched, const EpochRun& run) {
  const EpochRecord& rec = run.record;
  char line[200];
  std::snprintf(line, sizeof(line),
                "epoch %d/%d: lr %.3g, train loss %.4f, val loss %.4f, val AUROC %.4f (%.1f s)",
                rec.epoch, o.epochs, rec.lr, rec.train_loss, rec.val_loss, rec.val_auroc,
                rec.seconds);
  Info(line);
  std::snprintf(
      line, sizeof(line),
      "  data: loader %.0f images/s (beside training), training waited %.2f s for it",
      static_cast<double>(sched.steps_per_epoch * sched.batch) / std::max(run.load_seconds, 1e-9),
      run.wait_seconds);
  Info(line);
}

// ----------------------------------------------------------- model folder ----

// Writes the kept model: weights.pt, model.pt (TorchScript), val_scores.json
// and model.json (`val`: its validation scores).
void WriteModelFolder(const fs::path& out, const TrainOptions& o, const TrainingData& d,
                      const json& fingerprint, int threads, const ClassifierNet& net,
                      const Scored& val, const std::vector<metrics::ScoredItem>& val_items,
                      const TrainResult& result) {
  {
    torch::serialize::OutputArchive archive;
    net->save(archive);
    SaveArchiveAtomic(archive, out / "weights.pt");
  }
  {
    const torch::jit::Module script = ExportTorchScript(net);
    WriteTorchFileAtomic([&](std::ostream& os) { script.save(os); }, out / "model.pt");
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
  const InputSpec& input = d.input;
  const auto val_counts = ClassCounts(d.split.val);
  const json meta = {
      {"format", "flawforge-classifier"},
      {"format_version", 1},
      {"model", ToJson(d.spec)},
      {"input",
       {{"size", input.size},
        {"channels", input.channels},
        {"normal_map", input.normal_map},
        {"mean", input.mean},
        {"std", input.std},
        {"normalize", input.per_image ? "image" : "dataset"},
        {"layout", input.per_image
                       ? "N x C x H x W float, RGB order, (v - m) / (s + 0.05) with v = "
                         "pixel / max (255 for 8-bit, 65535 for 16-bit) and m, s the mean "
                         "and standard deviation of v over the whole image, per channel, "
                         "then cropped and resized to size x size"
                       : "N x C x H x W float, RGB order, (v - mean) / std with v = pixel / "
                         "max (255 for 8-bit, 65535 for 16-bit), resized to size x size"}}},
      {"tiles", ToJson(o.tiles)},
      {"warnings", result.warnings},
      {"class_names", {"OK", "NG"}},
      {"score", "softmax probability of class 1 (NG)"},
      {"threshold", result.threshold},
      {"threshold_rule", RuleText(o.threshold_rule) + " on validation"},
      {"validation",
       {{"items", d.split.val.size()},
        {"ok", val_counts[0]},
        {"ng", val_counts[1]},
        {"auroc", NumberOrNull(result.val_auroc)},
        {"loss", val.loss},
        {"split", d.split.how},
        {"per", o.tiles.enabled() ? "image, the maximum over its tiles" : "item"}}},
      {"training",
       {{"dataset", fs::path(o.dataset).filename().string()},
        {"dataset_layout", d.dataset.layout},
        {"items", result.train_items},
        {"ok", d.train_counts[0]},
        {"ng", d.train_counts[1]},
        {"images", d.split.train.size()},
        {"unlabelled_ng_images", d.unlabelled_ng},
        {"options", fingerprint},
        {"threads", threads},
        {"best_epoch", result.best_epoch},
        {"history", hist}}},
      {"files", {{"weights", "weights.pt"}, {"torchscript", "model.pt"}}}};
  WriteFileAtomic(out / "model.json", meta.dump(2) + "\n");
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
  FF_CHECK_OPTION(normalize == "dataset" || normalize == "image", "normalize",
                  "use dataset (a fixed mean and std) or image (each image by its own)");
  FF_CHECK_OPTION(normal_map == "auto" || normal_map == "yes" || normal_map == "no", "normal-map",
                  "use auto, yes or no");
  FF_CHECK_OPTION(val_fraction > 0.0 && val_fraction < 1.0, "val-fraction", "use (0, 1)");
  FF_CHECK_OPTION(select == "val_loss" || select == "last", "select",
                  "use val_loss (the lowest validation loss) or last (the final epoch)");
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
  if (preset == "cpu") {
    // The CPU judge (docs/judge.md, "The CPU judge"): 15 epochs of 3200
    // draws of 96-px tiles, moved by up to a quarter of their side.
    o.arch = "resnet_small";
    o.width = 1.0;
    o.tiles = ParseTiles("96:64");
    o.input_size = 96;
    o.shift = 0.25;
    o.jitter = 0.1;
    o.normalize = "image";
    o.epochs = 15;
    o.epoch_items = 3200;
    o.lr = 2e-3;
    o.select = "last";
    return o;
  }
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
  throw Error("unknown preset '" + preset + "'", "--preset", "use cpu, fast or paper");
}

TrainResult Train(const TrainOptions& opts) {
  opts.Check();
  TrainOptions o = opts;
  if (o.lr == 0.0) o.lr = o.optimizer == "sgd" ? 0.05 : 1e-3;
  const fs::path out(o.output_dir);
  CheckModelFolder(o, out);
  SetTorchThreads(o.threads);
  const TrainingData data = LoadTrainingData(o);

  torch::manual_seed(o.seed);
  ClassifierNet net = MakeClassifier(data.spec);
  if (!o.backbone.empty()) {
    InitFromBackbone(o.backbone, data.input, *net);
  }
  ClassifierNet best(data.spec);
  CopyState(*net, *best);
  auto optimizer = MakeOptimizer(o, net, o.lr);

  const int threads = ThreadsOrAll(o.threads);
  BatchLoader train_loader(data.train_items, data.input, threads, o.cache_mb << 20);
  BatchLoader val_loader(o.tiles.enabled() ? data.val_tiles : data.split.val, data.input, threads,
                         o.cache_mb << 20);
  const auto n_train = static_cast<int64_t>(data.train_items.size());
  const StepSchedule schedule = MakeSchedule(o, n_train);
  torch::Tensor class_weights;
  if (o.balance == "loss") {
    class_weights = torch::tensor({static_cast<float>(n_train) / (2.0f * data.train_counts[0]),
                                   static_cast<float>(n_train) / (2.0f * data.train_counts[1])});
  }

  TrainResult result;
  result.train_items = n_train;
  result.val_items = static_cast<int64_t>(data.split.val.size());
  result.unlabelled_ng_images = data.unlabelled_ng;
  Progress progress;
  const json fingerprint = Fingerprint(o, data.spec, data.input);
  if (o.resume) LoadCheckpoint(out, fingerprint, net, best, *optimizer, &result, &progress);

  const EpochContext context{o, data, schedule, train_loader, val_loader, class_weights};
  int epochs_this_run = 0;
  for (int epoch = progress.epochs_done + 1; epoch <= o.epochs && !progress.stopped; ++epoch) {
    if (o.max_epochs_this_run > 0 && epochs_this_run == o.max_epochs_this_run) {
      result.finished = false;
      Info("stopping after " + std::to_string(epochs_this_run) +
           " epoch(s) as asked; continue with --resume");
      return result;
    }
    ++epochs_this_run;
    const EpochRun run = RunEpoch(context, epoch, net, *optimizer);
    result.history.push_back(run.record);
    SelectModel(o, run.record, net, best, &result, &progress);
    LogEpoch(o, schedule, run);
    progress.epochs_done = epoch;
    SaveCheckpoint(out, fingerprint, net, best, *optimizer, result, progress);
  }

  // The kept model (TrainOptions::select).
  CopyState(*best, *net);
  net->eval();
  const Scored val = ScoreImagesWith(net, val_loader, o.batch_size, data.split.val, data.val_tiles);
  const std::vector<metrics::ScoredItem> val_items = ToScored(data.split.val, val.scores);
  result.threshold = metrics::SelectThreshold(val_items, o.threshold_rule);
  result.val_auroc = metrics::Auroc(val_items);
  if (auto w = metrics::VisibilityWarning(result.val_auroc, o.tiles.enabled())) {
    result.warnings.push_back(*w);
  }
  WriteModelFolder(out, o, data, fingerprint, threads, net, val, val_items, result);
  return result;
}

}  // namespace flawforge::learn
