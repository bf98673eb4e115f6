// A trained model at work: loading a model folder, scoring images with it,
// and Evaluate (metrics.json, scores.csv and report.html of a test set).
#include <torch/torch.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <nlohmann/json.hpp>
#include <numeric>
#include <set>

#include "flawforge/learn/data.h"
#include "flawforge/learn/models.h"
#include "flawforge/learn/train.h"
#include "flawforge/learn/train_internal.h"
#include "flawforge/metrics/compare.h"
#include "flawforge/report/report.h"
#include "flawforge/util/error.h"
#include "flawforge/util/file.h"

namespace flawforge::learn {
namespace train_internal {

void SetTorchThreads(int threads) { torch::set_num_threads(ThreadsOrAll(threads)); }

std::string RuleText(const metrics::ThresholdRule& r) {
  if (r.kind == "max_f1") return "max_f1";
  char buf[64];
  std::snprintf(buf, sizeof(buf), "%s:%g", r.kind.c_str(), r.value);
  return buf;
}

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
    labels.reserve(idx.size());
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

}  // namespace train_internal

namespace {

using nlohmann::json;
using train_internal::EnsureDir;
using train_internal::ReadJsonFile;
using train_internal::RuleText;
using train_internal::ScoreAll;
using train_internal::SetTorchThreads;
using train_internal::ThreadsOrAll;
using train_internal::ToScored;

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
                            in.at("normal_map").get<bool>(),
                            in.value("normalize", std::string("dataset")) == "image");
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

// The operating threshold of an evaluation and how it was chosen.
struct ChosenThreshold {
  double value = 0.5;
  std::string rule_text;
  // With --calibrate: how many good photos set it and the share of them
  // flagged at it; calibration_images 0 otherwise.
  int64_t calibration_images = 0;
  double calibration_fpr = 0.0;
};

// The threshold set on good photos held out from training and testing
// (`o.calibrate`): the rule (target_fpr:0.05 unless given; rules that need NG
// items are refused) applied to their scores. Refuses photos that are also
// test items: a threshold set on the test set would flatter every figure.
ChosenThreshold CalibrateThreshold(const EvaluateOptions& o, LoadedModel& m,
                                   const TileOptions& tiles, const std::vector<Item>& test) {
  const metrics::ThresholdRule rule =
      ParseThresholdRule(o.threshold_rule.empty() ? "target_fpr:0.05" : o.threshold_rule);
  if (rule.kind == "max_f1" || rule.kind == "target_tpr") {
    throw Error("the threshold rule " + RuleText(rule) + " needs defect images, but the " +
                    "calibration photos are all good",
                o.calibrate,
                "use --threshold-rule target_fpr:0.05 (or fixed:VALUE) with --calibrate");
  }
  const metrics::ImageSet set = metrics::ListImages(o.calibrate);
  std::set<std::string> test_files;
  std::error_code ec;
  for (const auto& it : test) test_files.insert(fs::weakly_canonical(it.path, ec).string());
  std::vector<Item> good;
  for (size_t k = 0; k < set.paths.size(); ++k) {
    if (test_files.count(fs::weakly_canonical(set.paths[k], ec).string()) != 0) {
      throw Error("the calibration photo " + set.relative[k] + " is also a test image", o.calibrate,
                  "calibrate on good photos kept out of both the training data and the test set");
    }
    Item it;
    it.path = set.paths[k];
    it.name = set.relative[k];
    good.push_back(std::move(it));
  }
  const std::vector<double> scores =
      ScoreWithModel(m, good, tiles, o.threads, o.batch_size, nullptr);
  std::vector<metrics::ScoredItem> scored(scores.size());
  for (size_t k = 0; k < scores.size(); ++k) scored[k].score = scores[k];
  ChosenThreshold t;
  t.value = metrics::SelectThreshold(scored, rule);
  t.calibration_images = static_cast<int64_t>(scores.size());
  const auto flagged =
      std::count_if(scores.begin(), scores.end(), [&](double v) { return v >= t.value; });
  t.calibration_fpr = static_cast<double>(flagged) / static_cast<double>(scores.size());
  t.rule_text = RuleText(rule) + " on " + std::to_string(scores.size()) + " good photos (" +
                fs::path(o.calibrate).filename().string() + ")";
  return t;
}

// The model's threshold, or `o.threshold_rule`'s: fixed, or re-selected on
// the model's validation scores (val_scores.json).
ChosenThreshold ChooseThreshold(const EvaluateOptions& o, const json& meta) {
  ChosenThreshold t;
  t.value = meta.at("threshold").get<double>();
  t.rule_text = meta.value("threshold_rule", std::string("model's"));
  if (o.threshold_rule.empty()) return t;
  const metrics::ThresholdRule rule = ParseThresholdRule(o.threshold_rule);
  if (rule.kind == "fixed") {
    t.value = rule.value;
    t.rule_text = RuleText(rule);
    return t;
  }
  std::vector<metrics::ScoredItem> val;
  const fs::path vs = fs::path(o.model_dir) / "val_scores.json";
  for (const auto& j : ReadJsonFile(vs)) {
    metrics::ScoredItem s;
    s.score = j.at("score").get<double>();
    s.label = j.at("label").get<int>();
    val.push_back(s);
  }
  t.value = metrics::SelectThreshold(val, rule);
  t.rule_text = RuleText(rule) + " on the model's validation set";
  return t;
}

// What the files of an evaluation are written from.
struct EvaluationRun {
  const EvaluateOptions& options;
  const LoadedModel& model;
  const Dataset& dataset;
  const std::vector<Item>& items;
  const TileOptions& tiles;
  // Tiles scored (tiling only).
  int64_t n_tiles = 0;
  ChosenThreshold threshold;
};

void WriteMetricsJson(const EvaluationRun& run, const EvaluateResult& result,
                      const fs::path& path) {
  json mj = metrics::ToJson(result.report);
  mj["test_items"] = run.items.size();
  mj["model"] = fs::path(run.options.model_dir).filename().string();
  mj["dataset_layout"] = run.dataset.layout;
  mj["tiles"] = TilesText(run.tiles);
  mj["test_tiles"] = run.tiles.enabled() ? json(run.n_tiles) : json(nullptr);
  mj["scores"] = run.tiles.enabled() ? "per image: the maximum over its tiles" : "per item";
  const json& meta = run.model.meta;
  mj["validation_auroc"] =
      meta.contains("validation") ? meta["validation"].value("auroc", json()) : json(nullptr);
  mj["warnings"] = result.warnings;
  if (run.threshold.calibration_images > 0) {
    mj["calibration"] = {{"images", run.threshold.calibration_images},
                         {"fpr_at_threshold", run.threshold.calibration_fpr}};
  }
  WriteFileAtomic(path, mj.dump(2) + "\n");
}

void WriteScoresCsv(const std::vector<metrics::ScoredItem>& items, double threshold,
                    const fs::path& path) {
  std::string csv = "name,label,score,predicted,depth_um\n";
  for (const auto& s : items) {
    char buf[128];
    std::snprintf(buf, sizeof(buf), ",%d,%.6f,%d,", s.label, s.score, s.score >= threshold ? 1 : 0);
    csv += s.path + buf + (std::isfinite(s.depth_um) ? std::to_string(s.depth_um) : "") + "\n";
  }
  WriteFileAtomic(path, csv);
}

// report.html: provenance, the metrics, and a gallery of the most confident
// mistakes and the least confident hits.
void WriteReport(const EvaluationRun& run, const EvaluateResult& result, const fs::path& path) {
  const EvaluateOptions& o = run.options;
  const double threshold = run.threshold.value;
  report::ReportInput page;
  page.title =
      o.title.empty() ? "flawforge evaluate: " + fs::path(o.dataset).filename().string() : o.title;
  page.provenance = o.provenance;
  page.provenance.emplace_back("model", o.model_dir);
  page.provenance.emplace_back("architecture",
                               run.model.spec.arch + " (width " +
                                   std::to_string(run.model.spec.width).substr(0, 4) + ", " +
                                   std::to_string(run.model.input.size) + " px)");
  page.provenance.emplace_back("test set", o.dataset + " (" + run.dataset.layout + ", " +
                                               std::to_string(run.items.size()) + " items)");
  page.provenance.emplace_back("threshold",
                               std::to_string(threshold) + " (" + run.threshold.rule_text + ")");
  page.provenance.emplace_back(
      "tiles", run.tiles.enabled() ? TilesText(run.tiles) +
                                         " (SIZE:STRIDE px at the images' own "
                                         "resolution; " +
                                         std::to_string(run.n_tiles) +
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
      g.image = GalleryImage(run.items[idx[k]], 160);
      g.outcome = outcome;
      g.score = result.items[idx[k]].score;
      g.path = result.items[idx[k]].path;
      g.depth_um = result.items[idx[k]].depth_um;
      page.gallery.push_back(std::move(g));
    }
  }
  report::WriteReportHtml(page, path.string());
}

}  // namespace

metrics::ThresholdRule ParseThresholdRule(const std::string& text) {
  static const char* const kFix = "use max_f1, target_tpr:0.9, target_fpr:0.05 or fixed:0.5";
  metrics::ThresholdRule r;
  const auto colon = text.find(':');
  r.kind = text.substr(0, colon);
  if (colon != std::string::npos) {
    const std::string v = text.substr(colon + 1);
    char* end = nullptr;
    r.value = std::strtod(v.c_str(), &end);
    if (v.empty() || end == nullptr || *end != '\0') {
      throw Error("bad threshold rule value '" + v + "'", "--threshold-rule", kFix);
    }
  } else if (r.kind != "max_f1") {
    throw Error("the threshold rule '" + text + "' needs a value", "--threshold-rule", kFix);
  }
  if (r.kind != "max_f1" && r.kind != "target_tpr" && r.kind != "target_fpr" && r.kind != "fixed") {
    throw Error("unknown threshold rule '" + r.kind + "'", "--threshold-rule", kFix);
  }
  r.Check();
  return r;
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
  if (o.normal_map != "auto" && (o.normal_map == "yes") != m.input.normal_map) {
    throw Error(
        "the model was trained on " +
            std::string(m.input.normal_map ? "normal maps" : "images that are not normal maps"),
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
  const ChosenThreshold threshold =
      o.calibrate.empty() ? ChooseThreshold(o, m.meta) : CalibrateThreshold(o, m, tiles, items);
  const EvaluationRun run{o, m, ds, items, tiles, n_tiles, threshold};
  const std::vector<double> edges = o.depth_edges_um.empty() ? ds.depth_edges_um : o.depth_edges_um;
  result.report = metrics::EvaluateScores(result.items, run.threshold.value, edges);
  result.report.threshold_rule = run.threshold.rule_text;

  const fs::path out(o.output_dir);
  EnsureDir(out);
  WriteMetricsJson(run, result, out / "metrics.json");
  WriteScoresCsv(result.items, run.threshold.value, out / "scores.csv");
  WriteReport(run, result, out / "report.html");
  return result;
}

std::vector<double> ScoreImages(const std::string& model_dir, const std::vector<Item>& images,
                                const std::string& tiles, int threads) {
  SetTorchThreads(threads);
  LoadedModel m = LoadModel(model_dir);
  return ScoreWithModel(m, images, tiles.empty() ? m.tiles : ParseTiles(tiles), threads, 64,
                        nullptr);
}

double ModelThreshold(const std::string& model_dir) {
  const fs::path json_path = fs::path(model_dir) / "model.json";
  std::error_code ec;
  if (!fs::exists(json_path, ec)) {
    throw Error("the folder holds no trained model (model.json and weights.pt)", model_dir,
                "give a folder written by flawforge train (-o)");
  }
  const json meta = ReadJsonFile(json_path);
  if (!meta.contains("threshold") || !meta["threshold"].is_number()) {
    throw Error("model.json has no threshold", json_path.string(),
                "the model folder was not written by flawforge train, or is damaged");
  }
  return meta["threshold"].get<double>();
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
