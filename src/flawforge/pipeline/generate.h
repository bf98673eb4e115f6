// `flawforge generate`: recipe -> samples -> writers and manifest, in
// parallel, resumable, shardable; and `flawforge merge` of shards.
#pragma once

#include <cstdint>
#include <filesystem>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "flawforge/dataset/generator.h"
#include "flawforge/dataset/manifest.h"
#include "flawforge/dataset/options.h"
#include "flawforge/dataset/writer.h"
#include "flawforge/recipe/recipe.h"
#include "flawforge/util/error.h"

namespace flawforge::pipeline {

namespace fs = std::filesystem;

// Everything a recipe implies, built and checked (what `validate` reports).
struct Plan {
  recipe::Recipe recipe;
  dataset::DatasetOptions dataset;
  std::unique_ptr<dataset::Generator> generator;
  std::vector<std::unique_ptr<dataset::Writer>> writers;
};

// Builds the plan of a recipe (seed and count as given); every key of the
// recipe must have been read, else flawforge::Error with file:line:column.
Plan BuildPlan(recipe::Recipe recipe);

struct GenerateOptions {
  // Recipe file.
  std::string recipe_path;
  // Output folder (created; must be empty unless resuming).
  std::string output_dir;
  // Overrides of the recipe's count and seed.
  std::optional<int64_t> count;
  std::optional<uint64_t> seed;
  // Worker threads (0 = all hardware threads).
  int threads = 0;
  // This run makes samples i with i % shard_count == shard_index.
  int shard_index = 0;
  int shard_count = 1;
  // Continue an interrupted run in output_dir.
  bool resume = false;
  // Show progress on stderr.
  bool progress = true;
  // Called after each sample this run commits, from the worker that made it,
  // with (samples of the shard done, including reused ones; shard size);
  // calls may come from several threads at once. May be empty.
  std::function<void(int64_t done, int64_t total)> on_progress;
  // Check() is CheckRunOptions() plus a recipe path.
  void Check() const;
  void CheckRunOptions() const;
};

struct GenerateResult {
  int64_t generated = 0;  // made by this run
  int64_t reused = 0;     // already committed by an earlier run (resume)
  int64_t total = 0;      // samples in this shard
  bool already_complete = false;
};

// Runs a generation. On a flawforge::Error mid-run, the samples committed so
// far stay intact and `--resume` continues from them.
GenerateResult RunGenerate(const GenerateOptions& options);
// The same for a recipe already loaded (options.recipe_path is not read; the
// recipe's count and seed are overridden by the options' where they are set).
GenerateResult RunGenerate(const GenerateOptions& options, recipe::Recipe recipe);

// The record WriteSample would return for `sample`, without writing a file:
// split, defects (with their RLE), patches, params, and the paths the files
// would have; `files` stays empty (their bytes exist only once written).
dataset::SampleRecord DescribeSample(const Plan& plan, const dataset::Sample& sample);

// The plan of `recipe` with the count and seed of `options` applied (what
// every process of a distributed run builds from the same recipe text).
Plan BuildGeneratePlan(const GenerateOptions& options, recipe::Recipe recipe);

// A generation as RunGenerate runs it, in its three steps (StartGenerate,
// MakeSample for each of `todo`, FinishGenerate), for a driver that spreads
// the samples over processes (cluster/).
struct GenerateRun {
  Plan plan;
  dataset::DatasetMeta meta;
  fs::path root;
  // Null when the folder already holds the finished dataset
  // (result.already_complete).
  std::unique_ptr<dataset::Journal> journal;
  // The samples of this shard not yet committed, ascending.
  std::vector<int64_t> todo;
  // total and reused are set; generated counts what the driver commits.
  GenerateResult result;
};

// Loads the recipe and checks the output folder (new and empty, or the
// interrupted run of the same recipe and options when resuming), then
// opens or creates its journal and lists what is left to make. Throws
// flawforge::Error naming the folder or the recipe.
GenerateRun StartGenerate(const GenerateOptions& options);
// The same for a recipe already loaded (options.recipe_path is not read).
GenerateRun StartGenerate(const GenerateOptions& options, recipe::Recipe recipe);

// Generates sample `index` and writes its files under `root`; its record
// (not yet committed).
dataset::SampleRecord MakeSample(const fs::path& root, const Plan& plan, int64_t index);

// The error a run stopped by `e` ends with: `e`, and that the `kept`
// samples in `root` stay and --resume continues from them.
Error KeptSamplesError(const Error& e, int64_t kept, const fs::path& root);

// Writes the aggregate files and the manifest from the journal's records,
// then removes the journal.
void FinishGenerate(GenerateRun& run);

// Writes the per-sample files of one sample (full-size layers, patches,
// writer items) under `root` and returns its record; a pure function of
// (plan, sample).
dataset::SampleRecord WriteSample(const fs::path& root, const Plan& plan,
                                  const dataset::Sample& sample);

// Writes the aggregate files and the manifest from all records.
void FinalizeDataset(const fs::path& root, const dataset::DatasetMeta& meta,
                     const std::vector<dataset::SampleRecord>& records,
                     const std::vector<std::unique_ptr<dataset::Writer>>& writers);

// Merges finished shard folders into one dataset at `output_dir`, byte-identical
// to the unsharded run. Throws flawforge::Error if the shards disagree (recipe,
// seed, count), overlap, or leave samples missing.
struct MergeResult {
  int64_t samples = 0;
  int64_t files = 0;
};
MergeResult RunMerge(const std::vector<std::string>& shard_dirs, const std::string& output_dir);

// The writers a finished dataset was written with (its manifest's record; a
// dataset from before the record: what its recipe names, else the default
// set, which is then stored in `meta`), to finalise a dataset made from its
// files. Throws flawforge::Error naming `where` for a writer this build lacks.
std::vector<std::unique_ptr<dataset::Writer>> WritersOfDataset(dataset::DatasetMeta& meta,
                                                               const std::string& where);

// "train", "val" or "test" for a sample.
std::string SplitOf(uint64_t seed, int64_t index, const dataset::SplitOptions& options);

}  // namespace flawforge::pipeline
