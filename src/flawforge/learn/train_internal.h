// What the judge's workflow files share (internal to learn/): train.cc runs
// the training loop and writes the model folder, evaluate.cc loads a model
// and scores test sets with it (Evaluate, ScoreImages, ExtractFeatures);
// both score a loader's items with ScoreAll (evaluate.cc); tstr.cc runs the
// two in turn. The header does not include libtorch, so that tstr.cc compiles
// without it.
#pragma once

#include <cmath>
#include <filesystem>
#include <functional>
#include <nlohmann/json.hpp>
#include <string>
#include <system_error>
#include <vector>

#include "flawforge/learn/data.h"
#include "flawforge/learn/train.h"
#include "flawforge/metrics/classification.h"
#include "flawforge/util/error.h"
#include "flawforge/util/file.h"
#include "flawforge/util/thread_pool.h"

namespace flawforge::learn {
class ClassifierNet;  // learn/models.h
}  // namespace flawforge::learn

namespace flawforge::learn::train_internal {

inline int ThreadsOrAll(int threads) { return threads > 0 ? threads : HardwareThreads(); }

// Runs `read`, which loads OUT/checkpoint.pt and reads OUT/checkpoint.json
// for --resume, and turns what a checkpoint cut short or damaged on disk (a
// torn copy, a bad sector; a kill cannot do it, the files are replaced
// atomically) makes libtorch or the JSON reader throw into a user error
// naming the file (train.cc; the judge's and route 3's training share it).
void ReadCheckpoint(const std::filesystem::path& out, const std::function<void()>& read);

// libtorch's intra-op threads: `threads`, or all cores for 0 (evaluate.cc).
void SetTorchThreads(int threads);

inline void EnsureDir(const fs::path& dir) {
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec) {
    throw Error("could not create the folder: " + ec.message(), dir.string(),
                "choose an output folder you can write to (-o)");
  }
}

inline nlohmann::json ReadJsonFile(const fs::path& path) {
  try {
    return nlohmann::json::parse(ReadFile(path));
  } catch (const nlohmann::json::exception& e) {
    throw Error(std::string("bad JSON: ") + e.what(), path.string());
  }
}

inline nlohmann::json NumberOrNull(double v) {
  return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(nullptr);
}

// `items` with their scores, for the metrics (names as the item's name).
inline std::vector<metrics::ScoredItem> ToScored(const std::vector<Item>& items,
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

// The text of a threshold rule as ParseThresholdRule reads it (evaluate.cc).
std::string RuleText(const metrics::ThresholdRule& r);

// Scores (softmax probability of NG) and mean cross-entropy of `loader`'s items.
struct Scored {
  std::vector<double> scores;
  double loss = 0.0;
};

// Scores every item of `loader` in batches of `batch_size` with `net` in
// eval mode, its batch norm folded (evaluate.cc).
Scored ScoreAll(ClassifierNet& net, BatchLoader& loader, int batch_size);

}  // namespace flawforge::learn::train_internal
