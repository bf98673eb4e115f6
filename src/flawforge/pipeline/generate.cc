#include "flawforge/pipeline/generate.h"

#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cstdio>
#include <map>
#include <opencv2/core/utility.hpp>
#include <set>

#include "flawforge/dataset/patcher.h"
#include "flawforge/dataset/rle.h"
#include "flawforge/pipeline/output_folder.h"
#include "flawforge/util/error.h"
#include "flawforge/util/file.h"
#include "flawforge/util/log.h"
#include "flawforge/util/progress.h"
#include "flawforge/util/registry.h"
#include "flawforge/util/strings.h"
#include "flawforge/util/thread_pool.h"
#include "flawforge/version.h"

namespace flawforge::pipeline {
namespace {

using dataset::DatasetMeta;
using dataset::Journal;
using dataset::SampleRecord;

std::string Bucket(int64_t index) {
  char buf[32];
  std::snprintf(buf, sizeof(buf), "%05lld", static_cast<long long>(index / 1000));
  return buf;
}

// Where a sample's full-size files go, relative to the dataset root, less
// their "_image.png"-style suffixes.
std::string SampleFileStem(int64_t index) {
  return "samples/" + Bucket(index) + "/" + dataset::SampleStem(index);
}

bool FolderIsEmpty(const fs::path& p) {
  std::error_code ec;
  return !fs::exists(p, ec) || (fs::is_directory(p, ec) && fs::is_empty(p, ec));
}

// Removes temporary files left by a killed run.
int RemoveTempFiles(const fs::path& root) {
  int removed = 0;
  std::error_code ec;
  for (auto it = fs::recursive_directory_iterator(root, ec); !ec && it != fs::end(it);
       it.increment(ec)) {
    if (it->is_regular_file(ec) && IsTempFileName(it->path().filename().string())) {
      fs::remove(it->path(), ec);
      ++removed;
    }
  }
  return removed;
}

// Whether every file of a committed record is present with its size.
bool FilesPresent(const fs::path& root, const SampleRecord& r) {
  std::error_code ec;
  for (const auto& f : r.files) {
    const auto size = fs::file_size(root / f.path, ec);
    if (ec || static_cast<int64_t>(size) != f.bytes) return false;
  }
  return true;
}

void CheckSameRun(const DatasetMeta& have, const DatasetMeta& want, const fs::path& root) {
  auto mismatch = [&](const std::string& what, const std::string& a, const std::string& b) {
    throw Error(
        "cannot resume: the run in this folder used " + what + " " + a + ", this one " + b,
        root.string(),
        "resume with the same recipe, --seed, --count and --shard, or write to a new folder");
  };
  if (have.recipe_sha256 != want.recipe_sha256) {
    mismatch("a recipe with SHA-256", have.recipe_sha256.substr(0, 12),
             want.recipe_sha256.substr(0, 12));
  }
  if (have.seed != want.seed)
    mismatch("seed", std::to_string(have.seed), std::to_string(want.seed));
  if (have.count != want.count) {
    mismatch("count", std::to_string(have.count), std::to_string(want.count));
  }
  if (have.shard_index != want.shard_index || have.shard_count != want.shard_count) {
    mismatch("shard", std::to_string(have.shard_index) + "/" + std::to_string(have.shard_count),
             std::to_string(want.shard_index) + "/" + std::to_string(want.shard_count));
  }
  // A run from before writers were recorded resumes with this build's.
  if (have.writers && want.writers && *have.writers != *want.writers) {
    mismatch("writers", JoinOr(*have.writers), JoinOr(*want.writers));
  }
}

std::vector<std::string> NamesOf(const std::vector<std::unique_ptr<dataset::Writer>>& writers) {
  std::vector<std::string> names;
  names.reserve(writers.size());
  for (const auto& w : writers) names.push_back(w->name());
  return names;
}

}  // namespace

std::string SplitOf(uint64_t seed, int64_t index, const dataset::SplitOptions& options) {
  Rng rng(seed, static_cast<uint64_t>(index), Stream::kSplit);
  const double u = rng.Uniform();
  if (u < options.test_fraction) return "test";
  if (u < options.test_fraction + options.val_fraction) return "val";
  return "train";
}

Plan BuildPlan(recipe::Recipe recipe) {
  Plan plan;
  const recipe::Dict& root = recipe.root;
  dataset::GeneratorContext context;
  context.seed = recipe.seed;
  context.base_dir = recipe.base_dir;
  context.recipe = &root;
  const auto names = dataset::GeneratorNames();
  if (std::find(names.begin(), names.end(), recipe.generator) == names.end()) {
    const Error unknown = dataset::UnknownGeneratorError(recipe.generator);
    root.Fail("generator", unknown.what_text(), unknown.fix());
  }
  plan.generator = dataset::MakeGenerator(recipe.generator, root.Child(recipe.generator), context);
  plan.dataset = dataset::ParseDatasetOptions(root);
  plan.writers = dataset::MakeWriters(root);
  for (const auto& w : plan.writers) {
    if (plan.dataset.patches.enabled || !w->writes_patches()) continue;
    // A layout of patches in a dataset without them would be written empty.
    const std::string fix =
        "write whole samples with writers: {" + w->name() + ": {unit: sample}}, or enable patches";
    const std::string what =
        "the " + w->name() + " layout is made of patches (unit: patch), and patches are disabled";
    if (root.Has("writers")) {
      root.Child("writers").Fail(w->name(), what, fix);
    }
    root.Fail("patches",
              what + " (writers: absent, so the default layouts, " + w->name() + " among them)",
              fix + ", or name the layouts in writers:");
  }
  root.ReportUnused();
  plan.recipe = std::move(recipe);
  return plan;
}

void GenerateOptions::Check() const {
  FF_CHECK_OPTION(!recipe_path.empty(), "recipe", "give the recipe file");
  CheckRunOptions();
}

void GenerateOptions::CheckRunOptions() const {
  FF_CHECK_OPTION(!output_dir.empty(), "output", "give the output folder with -o");
  FF_CHECK_OPTION(threads >= 0 && threads <= 1024, "threads", "use --threads 1..1024 (0 = all)");
  FF_CHECK_OPTION(shard_count >= 1 && shard_index >= 0 && shard_index < shard_count, "shard",
                  "write --shard k/n with 0 <= k < n");
  FF_CHECK_OPTION(!count || (*count >= 1 && *count <= 1'000'000'000), "count",
                  "use --count between 1 and 1e9");
}

dataset::SampleRecord DescribeSample(const Plan& plan, const dataset::Sample& sample) {
  SampleRecord r;
  r.index = sample.index;
  r.split = SplitOf(plan.recipe.seed, sample.index, plan.dataset.split);
  r.source = sample.source;
  r.width = sample.image.cols;
  r.height = sample.image.rows;
  r.channels = sample.image.channels();
  r.bit_depth = sample.bit_depth;
  r.pixel_size_um = sample.pixel_size_um;
  r.defects = sample.defects;
  r.params = sample.params;
  const std::string stem = SampleFileStem(sample.index);
  r.image_path = stem + "_image.png";
  for (const cv::Mat& mask : sample.masks)
    r.rle.push_back(dataset::RleToString(dataset::RleCounts(mask)));
  r.patches = dataset::CutPatches(sample, plan.dataset.patches, plan.recipe.seed);
  for (const dataset::Layer& layer : sample.layers)
    r.layer_paths.emplace_back(layer.name, stem + "_" + layer.name + layer.Extension());
  return r;
}

dataset::SampleRecord WriteSample(const fs::path& root, const Plan& plan,
                                  const dataset::Sample& sample) {
  FF_CHECK_MSG(sample.masks.size() == sample.defects.size(), "one mask per defect record");
  SampleRecord r = DescribeSample(plan, sample);
  const cv::Mat image_fixed = image::ToFixed(sample.image, sample.bit_depth, sample.encoding);
  const cv::Mat union_mask = dataset::UnionMask(sample);
  dataset::WriteImageFile(root, r.image_path, image_fixed, &r);
  for (size_t k = 0; k < sample.masks.size(); ++k)
    dataset::WriteImageFile(root, dataset::SampleMaskPath(r, k), sample.masks[k], &r);
  if (!sample.depth_um.empty())
    dataset::WriteImageFile(root, SampleFileStem(sample.index) + "_depth.exr", sample.depth_um, &r);
  const dataset::SampleView view(sample, image_fixed, union_mask, r.patches);
  for (size_t k = 0; k < sample.layers.size(); ++k) {
    const dataset::Layer& layer = sample.layers[k];
    FF_CHECK_MSG(layer.image.size() == sample.image.size(), "a layer has the image's size");
    FF_CHECK_MSG(!layer.name.empty() && layer.name != "image" && layer.name != "depth" &&
                     layer.name.rfind("mask", 0) != 0 &&
                     layer.name.find_first_not_of("abcdefghijklmnopqrstuvwxyz0123456789_") ==
                         std::string::npos,
                 "layer names are [a-z0-9_] and not image, depth or mask*");
    dataset::WriteEncodedFile(root, r.layer_paths[k].second, view.LayerBytes(k), &r);
  }
  for (const auto& w : plan.writers) w->WriteSample(root, view, &r);
  std::sort(r.files.begin(), r.files.end(),
            [](const FileRecord& a, const FileRecord& b) { return a.path < b.path; });
  return r;
}

void FinalizeDataset(const fs::path& root, const DatasetMeta& meta,
                     const std::vector<SampleRecord>& records,
                     const std::vector<std::unique_ptr<dataset::Writer>>& writers) {
  std::vector<FileRecord> extra;
  for (const auto& w : writers) w->Finalize(root, records, &extra);
  dataset::WriteManifest(root, meta, records, extra);
}

Plan BuildGeneratePlan(const GenerateOptions& options, recipe::Recipe recipe) {
  if (options.count) recipe.count = *options.count;
  if (options.seed) recipe.seed = *options.seed;
  return BuildPlan(std::move(recipe));
}

GenerateRun StartGenerate(const GenerateOptions& options) {
  options.Check();
  return StartGenerate(options, recipe::LoadRecipe(options.recipe_path));
}

GenerateRun StartGenerate(const GenerateOptions& options, recipe::Recipe recipe) {
  options.CheckRunOptions();
  GenerateRun run;
  run.plan = BuildGeneratePlan(options, std::move(recipe));
  const recipe::Recipe& rc = run.plan.recipe;

  DatasetMeta& meta = run.meta;
  meta.flawforge_version = FLAWFORGE_VERSION;
  meta.recipe_name = fs::path(rc.path).filename().string();
  meta.recipe_text = rc.text;
  meta.recipe_sha256 = rc.sha256;
  meta.generator = rc.generator;
  meta.seed = rc.seed;
  meta.count = rc.count;
  meta.shard_index = options.shard_index;
  meta.shard_count = options.shard_count;
  meta.writers = NamesOf(run.plan.writers);

  run.root = fs::path(options.output_dir);
  const fs::path& root = run.root;
  GenerateResult& result = run.result;
  result.total = meta.ShardSize();
  std::error_code ec;
  const bool has_journal = fs::exists(dataset::JournalPath(root), ec);
  const bool has_manifest = fs::exists(dataset::ManifestPath(root), ec);
  if (fs::exists(root, ec) && !fs::is_directory(root, ec)) {
    throw Error("the output path exists and is not a folder", root.string(),
                "choose a folder for -o");
  }
  std::unique_ptr<Journal>& journal = run.journal;
  if (options.resume) {
    if (!has_journal && has_manifest) {
      CheckSameRun(dataset::ReadManifestMeta(dataset::ManifestPath(root)), meta, root);
      result.already_complete = true;
      result.reused = result.total;
      return run;
    }
    if (!has_journal) {
      if (!FolderIsEmpty(root)) {
        throw Error("cannot resume: the folder holds no flawforge run", root.string(),
                    "give the folder of the interrupted run, or an empty folder");
      }
      journal = Journal::Create(root, meta);
    } else {
      journal = Journal::Open(root);
      CheckSameRun(journal->meta(), meta, root);
      const int removed = RemoveTempFiles(root);
      if (removed > 0)
        FF_LOG(Info) << "removed " << removed << " partial file(s) of the interrupted run";
    }
  } else {
    if (has_journal) {
      throw Error("the output folder holds an unfinished run", root.string(),
                  "add --resume to continue it, or choose another folder");
    }
    if (has_manifest) {
      throw Error("the output folder already holds a dataset", root.string(),
                  "choose another folder (-o), or delete this one first");
    }
    if (!FolderIsEmpty(root)) {
      throw Error("the output folder is not empty", root.string(),
                  "choose a new or empty folder for -o so that nothing in it is overwritten");
    }
    fs::create_directories(root, ec);
    if (ec || ::access(root.c_str(), W_OK) != 0) {
      throw Error("cannot write to the output folder: " +
                      (ec ? ec.message() : std::string("permission denied")),
                  root.string(), "choose an output folder you can write to (-o)");
    }
    journal = Journal::Create(root, meta);
  }

  // What is left to make.
  std::set<int64_t> committed = journal->Committed();
  if (!committed.empty()) {
    for (const auto& r : journal->Records()) {
      if (!FilesPresent(root, r)) {
        FF_LOG(Warning) << "sample " << r.index
                        << " lost a file since it was committed; remaking it";
        journal->Forget(r.index);
        committed.erase(r.index);
      }
    }
  }
  for (int64_t i = options.shard_index; i < rc.count; i += options.shard_count) {
    if (!committed.count(i)) run.todo.push_back(i);
  }
  result.reused = result.total - static_cast<int64_t>(run.todo.size());
  if (result.reused > 0) FF_LOG(Info) << "resuming: " << result.reused << " sample(s) already done";
  return run;
}

dataset::SampleRecord MakeSample(const fs::path& root, const Plan& plan, int64_t index) {
  const dataset::Sample sample = plan.generator->Generate(index);
  FF_CHECK_MSG(sample.index == index, "generator returned the wrong index");
  return WriteSample(root, plan, sample);
}

Error KeptSamplesError(const Error& e, int64_t kept, const fs::path& root) {
  return Error(e.what_text(), e.where(),
               (e.fix().empty() ? std::string() : e.fix() + "; ") + "the " + std::to_string(kept) +
                   " sample(s) already written in " + root.string() +
                   " are kept, and --resume continues from them");
}

void FinishGenerate(GenerateRun& run) {
  FinalizeDataset(run.root, run.meta, run.journal->Records(), run.plan.writers);
  run.journal.reset();
  std::error_code ec;
  fs::remove_all(run.root / ".flawforge", ec);
}

GenerateResult RunGenerate(const GenerateOptions& options) {
  options.Check();
  return RunGenerate(options, recipe::LoadRecipe(options.recipe_path));
}

GenerateResult RunGenerate(const GenerateOptions& options, recipe::Recipe recipe) {
  GenerateRun run = StartGenerate(options, std::move(recipe));
  if (run.result.already_complete) return run.result;

  // Samples run in parallel; OpenCV's own pool competing with ours only slows both.
  cv::setNumThreads(1);
  ThreadPool pool(options.threads);
  std::atomic<int64_t> done{0};
  {
    std::unique_ptr<Progress> progress;
    if (options.progress) progress = std::make_unique<Progress>("samples", run.result.total);
    if (progress && run.result.reused) progress->Add(run.result.reused);
    try {
      ParallelFor(pool, 0, static_cast<int64_t>(run.todo.size()), [&](int64_t k) {
        run.journal->Commit(MakeSample(run.root, run.plan, run.todo[static_cast<size_t>(k)]));
        const int64_t finished = done.fetch_add(1) + 1;
        if (progress) progress->Add(1);
        if (options.on_progress)
          options.on_progress(run.result.reused + finished, run.result.total);
      });
    } catch (const Error& e) {
      if (progress) progress->Finish();
      throw KeptSamplesError(e, run.result.reused + done.load(), run.root);
    }
  }
  run.result.generated = done.load();
  FinishGenerate(run);
  return run.result;
}

std::vector<std::unique_ptr<dataset::Writer>> WritersOfDataset(dataset::DatasetMeta& meta,
                                                               const std::string& where) {
  // The aggregate files are made by the writers that wrote the dataset, as
  // their manifests record, not by whatever this build would run for the
  // recipe. Datasets from before the record ran what the recipe names, or,
  // without `writers:`, every writer of their build: the default set.
  const recipe::Recipe recipe = recipe::ParseRecipe(meta.recipe_text, meta.recipe_name, "");
  if (!meta.writers) meta.writers = dataset::RecipeWriterNames(recipe.root);
  const auto known = dataset::WriterNames();
  for (const auto& name : *meta.writers) {
    if (std::find(known.begin(), known.end(), name) == known.end()) {
      throw UnknownNameError("writer", name, known, where,
                             "use a flawforge build that has the writer '" + name +
                                 "', as the one that wrote the dataset had");
    }
  }
  return dataset::MakeWriters(recipe.root, *meta.writers);
}

MergeResult RunMerge(const std::vector<std::string>& shard_dirs, const std::string& output_dir) {
  if (shard_dirs.empty())
    throw Error("no shard folders given", {}, "list the shard folders to merge");
  const fs::path out(output_dir);
  std::vector<DatasetMeta> metas;
  for (const auto& dir : shard_dirs) {
    std::error_code ec;
    if (fs::exists(dataset::JournalPath(dir), ec)) {
      throw Error("this shard is unfinished", dir,
                  "finish it with flawforge generate --resume first");
    }
    if (!fs::exists(dataset::ManifestPath(dir), ec)) {
      throw Error("not a flawforge dataset (no manifest.sqlite)", dir,
                  "give the shards' output folders");
    }
    metas.push_back(dataset::ReadManifestMeta(dataset::ManifestPath(dir)));
  }
  DatasetMeta merged = metas[0];
  std::set<int> shard_ids;
  for (size_t i = 0; i < metas.size(); ++i) {
    const auto& m = metas[i];
    if (m.recipe_sha256 != merged.recipe_sha256 || m.seed != merged.seed ||
        m.count != merged.count || m.shard_count != merged.shard_count ||
        m.writers != merged.writers) {
      throw Error(
          "this shard comes from a different run (recipe, seed, count, shard count or writers "
          "differ)",
          shard_dirs[i], "merge only shards generated with the same recipe and options");
    }
    if (!shard_ids.insert(m.shard_index).second) {
      throw Error("shard " + std::to_string(m.shard_index) + " is given twice", shard_dirs[i],
                  "give each shard once");
    }
  }
  if (static_cast<int>(shard_ids.size()) != merged.shard_count) {
    std::string missing;
    for (int k = 0; k < merged.shard_count; ++k) {
      if (!shard_ids.count(k)) missing += (missing.empty() ? "" : ", ") + std::to_string(k);
    }
    throw Error(
        "shards " + missing + " of " + std::to_string(merged.shard_count) + " are missing", {},
        "generate them with --shard k/" + std::to_string(merged.shard_count) + " and list them");
  }
  merged.shard_index = 0;
  merged.shard_count = 1;

  std::vector<SampleRecord> records;
  MergeResult result;
  const auto writers = WritersOfDataset(merged, shard_dirs[0]);
  OutputFolder folder(out, "merge");
  if (folder.started_over())
    FF_LOG(Info) << "merge: starting the unfinished merge in " << out.string() << " over";
  for (const auto& dir : shard_dirs) {
    for (auto& r : dataset::ReadManifestRecords(dataset::ManifestPath(dir))) {
      for (const auto& f : r.files) {
        const std::string bytes = ReadFile(fs::path(dir) / f.path);
        if (Sha256Hex(bytes) != f.sha256) {
          throw Error("file does not match its checksum in the manifest",
                      (fs::path(dir) / f.path).string(), "the shard is damaged; regenerate it");
        }
        WriteFileAtomic(out / f.path, bytes);
        ++result.files;
      }
      records.push_back(std::move(r));
    }
  }
  std::sort(records.begin(), records.end(),
            [](const SampleRecord& a, const SampleRecord& b) { return a.index < b.index; });
  for (size_t i = 1; i < records.size(); ++i) {
    if (records[i].index == records[i - 1].index) {
      throw Error("sample " + std::to_string(records[i].index) + " appears in two shards", {},
                  "merge shards of one run");
    }
  }
  if (static_cast<int64_t>(records.size()) != merged.count) {
    throw Error("the shards hold " + std::to_string(records.size()) + " samples, expected " +
                    std::to_string(merged.count),
                {}, "regenerate the incomplete shard with --resume");
  }
  FinalizeDataset(out, merged, records, writers);
  folder.Done();
  result.samples = static_cast<int64_t>(records.size());
  return result;
}

}  // namespace flawforge::pipeline
