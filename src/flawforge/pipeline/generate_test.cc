#include "flawforge/pipeline/generate.h"

#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <fstream>
#include <optional>
#include <set>
#include <thread>

#include "flawforge/dataset/manifest.h"
#include "flawforge/dataset/rle.h"
#include "flawforge/dataset/sqlite.h"
#include "flawforge/image/io.h"
#include "flawforge/pipeline/info.h"
#include "flawforge/testing/disc_generator.h"
#include "flawforge/testing/test_util.h"

namespace flawforge::pipeline {
namespace {

FF_REGISTER_PHOTO_GENERATOR("test_discs", testing::MakeDiscGenerator);

using testing::ErrorOf;
using testing::ErrorOnFullDisk;
using testing::ScratchDir;
using testing::TreeHashes;

std::string WriteRecipe(const ScratchDir& dir, const std::string& body,
                        const std::string& name = "r.yaml") {
  const auto path = dir / name;
  std::ofstream(path) << body;
  return path.string();
}

const char* kRecipe =
    "version: 1\n"
    "seed: 11\n"
    "count: 24\n"
    "input:\n"
    "  builtin: {finish: brushed, width: 96, height: 64}\n"
    "  pixel_size_um: 20\n"
    "generator: test_discs\n"
    "test_discs: {discs: {choice: [0, 1, 2]}, radius_px: {uniform: [4, 12]}}\n"
    "patches: {size: 32, stride: 32, ng_min_pixels: 10, ng_min_depth_um: 5}\n"
    "split: {val_fraction: 0.25, test_fraction: 0.25}\n";

GenerateOptions Options(const std::string& recipe, const fs::path& out, int threads = 1) {
  GenerateOptions o;
  o.recipe_path = recipe;
  o.output_dir = out.string();
  o.threads = threads;
  o.progress = false;
  return o;
}

TEST(Generate, WritesEveryLayoutAndManifest) {
  ScratchDir dir;
  const auto out = dir / "out";
  const auto r = RunGenerate(Options(WriteRecipe(dir, kRecipe), out));
  EXPECT_EQ(r.generated, 24);
  EXPECT_TRUE(fs::exists(out / "manifest.sqlite"));
  EXPECT_TRUE(fs::exists(out / "manifest.jsonl"));
  EXPECT_TRUE(fs::exists(out / "coco" / "annotations.json"));
  EXPECT_TRUE(fs::exists(out / "imagefolder" / "train"));
  EXPECT_TRUE(fs::exists(out / "mvtec" / "train" / "good"));
  EXPECT_FALSE(fs::exists(out / ".flawforge"));

  const auto records = dataset::ReadManifestRecords(out / "manifest.sqlite");
  ASSERT_EQ(records.size(), 24u);
  int64_t ng = 0;
  for (const auto& rec : records) {
    // Every file listed exists with its checksum.
    for (const auto& f : rec.files) {
      ASSERT_EQ(Sha256Hex(ReadFile(out / f.path)), f.sha256) << f.path;
    }
    // Masks on disk match the RLE and the records.
    for (size_t k = 0; k < rec.defects.size(); ++k) {
      char name[32];
      std::snprintf(name, sizeof(name), "_mask_%02zu.png", k);
      const std::string stem =
          rec.image_path.substr(0, rec.image_path.size() - std::string("_image.png").size());
      const cv::Mat mask = image::Read((out / (stem + name)).string());
      const cv::Mat decoded =
          dataset::RleDecode(dataset::RleFromString(rec.rle[k]), rec.height, rec.width);
      EXPECT_EQ(cv::countNonZero(mask != decoded), 0);
      EXPECT_EQ(cv::countNonZero(mask), rec.defects[k].area_px);
    }
    for (const auto& p : rec.patches) {
      if (p.label == "NG") {
        ++ng;
        EXPECT_TRUE(fs::exists(out / "mvtec" / "test" / p.Category() /
                               (dataset::PatchStem(rec.index, p.index) + ".png")));
        EXPECT_TRUE(fs::exists(out / "mvtec" / "ground_truth" / p.Category() /
                               (dataset::PatchStem(rec.index, p.index) + "_mask.png")));
        EXPECT_TRUE(fs::exists(out / "imagefolder" / rec.split / "NG" /
                               (dataset::PatchStem(rec.index, p.index) + ".png")));
      }
    }
  }
  EXPECT_GT(ng, 0);
  const auto meta = dataset::ReadManifestMeta(out / "manifest.sqlite");
  EXPECT_EQ(meta.recipe_name, "r.yaml");
  EXPECT_EQ(meta.seed, 11u);
  EXPECT_EQ(meta.recipe_text, std::string(kRecipe));

  const auto info = ReadDatasetInfo(out);
  EXPECT_TRUE(info.complete);
  EXPECT_EQ(info.samples, 24);
  EXPECT_EQ(info.patches_by_label.at("NG"), ng);
}

TEST(Generate, SameBytesOnOneOrTwoThreads) {
  ScratchDir dir;
  const auto recipe = WriteRecipe(dir, kRecipe);
  RunGenerate(Options(recipe, dir / "t1", 1));
  RunGenerate(Options(recipe, dir / "t2", 2));
  const auto a = TreeHashes(dir / "t1"), b = TreeHashes(dir / "t2");
  EXPECT_GT(a.size(), 50u);
  EXPECT_EQ(a, b);
}

TEST(Generate, ShardsMergeToTheSameBytes) {
  ScratchDir dir;
  const auto recipe = WriteRecipe(dir, kRecipe);
  RunGenerate(Options(recipe, dir / "full", 2));
  for (int k = 0; k < 2; ++k) {
    auto o = Options(recipe, dir / ("shard" + std::to_string(k)), 1);
    o.shard_index = k;
    o.shard_count = 2;
    const auto r = RunGenerate(o);
    EXPECT_EQ(r.generated, 12);
  }
  // Merging an incomplete set of shards is refused.
  EXPECT_THROW(RunMerge({(dir / "shard0").string()}, (dir / "partial").string()), Error);
  const auto m =
      RunMerge({(dir / "shard1").string(), (dir / "shard0").string()}, (dir / "merged").string());
  EXPECT_EQ(m.samples, 24);
  EXPECT_EQ(TreeHashes(dir / "full"), TreeHashes(dir / "merged"));
}

// Generates kRecipe as shards 0/2 and 1/2 under dir.
void GenerateTwoShards(const ScratchDir& dir, const std::string& recipe) {
  for (int k = 0; k < 2; ++k) {
    auto o = Options(recipe, dir / ("shard" + std::to_string(k)), 1);
    o.shard_index = k;
    o.shard_count = 2;
    RunGenerate(o);
  }
}

// Replaces the writers record of a finished dataset's manifest with
// `json_names`, or removes it (as in a manifest from before the record).
void SetRecordedWriters(const fs::path& root, const std::optional<std::string>& json_names) {
  dataset::SqliteDb db(dataset::ManifestPath(root).string(), /*create=*/false);
  db.Exec("DELETE FROM meta WHERE key = 'writers'");
  if (json_names) db.Exec("INSERT INTO meta(key, value) VALUES ('writers', '" + *json_names + "')");
}

TEST(Generate, ManifestRecordsTheWritersThatRan) {
  ScratchDir dir;
  RunGenerate(Options(WriteRecipe(dir, kRecipe), dir / "default"));
  EXPECT_EQ(dataset::ReadManifestMeta(dir / "default" / "manifest.sqlite").writers,
            (std::vector<std::string>{"coco", "imagefolder", "mvtec"}));
  const std::string only_mvtec = std::string(kRecipe) + "writers: {mvtec: {unit: sample}}\n";
  RunGenerate(Options(WriteRecipe(dir, only_mvtec, "m.yaml"), dir / "mvtec"));
  EXPECT_EQ(dataset::ReadManifestMeta(dir / "mvtec" / "manifest.sqlite").writers,
            (std::vector<std::string>{"mvtec"}));
  EXPECT_FALSE(fs::exists(dir / "mvtec" / "coco"));
}

TEST(Generate, MergeFinalisesWithTheRecordedWriters) {
  ScratchDir dir;
  GenerateTwoShards(dir, WriteRecipe(dir, kRecipe));
  // The recipe has no `writers:`, so this build would run the default set,
  // coco included; the shards' record says coco did not run.
  for (int k = 0; k < 2; ++k) {
    SetRecordedWriters(dir / ("shard" + std::to_string(k)), R"(["imagefolder","mvtec"])");
  }
  RunMerge({(dir / "shard0").string(), (dir / "shard1").string()}, (dir / "merged").string());
  EXPECT_FALSE(fs::exists(dir / "merged" / "coco" / "annotations.json"));
  EXPECT_TRUE(fs::exists(dir / "merged" / "mvtec" / "train" / "good"));
  EXPECT_EQ(dataset::ReadManifestMeta(dir / "merged" / "manifest.sqlite").writers,
            (std::vector<std::string>{"imagefolder", "mvtec"}));
}

TEST(Generate, MergeOfShardsWithoutTheRecordUsesTheDefaultSet) {
  ScratchDir dir;
  const auto recipe = WriteRecipe(dir, kRecipe);
  RunGenerate(Options(recipe, dir / "full", 2));
  GenerateTwoShards(dir, recipe);
  for (int k = 0; k < 2; ++k) SetRecordedWriters(dir / ("shard" + std::to_string(k)), {});
  EXPECT_FALSE(dataset::ReadManifestMeta(dir / "shard0" / "manifest.sqlite").writers);
  RunMerge({(dir / "shard0").string(), (dir / "shard1").string()}, (dir / "merged").string());
  // Default set: coco's annotations are made, and the merge records the set,
  // so the result is byte for byte the unsharded run.
  EXPECT_EQ(TreeHashes(dir / "full"), TreeHashes(dir / "merged"));
}

TEST(Generate, MergeRefusesARecordedWriterThisBuildLacks) {
  ScratchDir dir;
  GenerateTwoShards(dir, WriteRecipe(dir, kRecipe));
  for (int k = 0; k < 2; ++k) {
    SetRecordedWriters(dir / ("shard" + std::to_string(k)), R"(["coco","mvtecc"])");
  }
  try {
    RunMerge({(dir / "shard0").string(), (dir / "shard1").string()}, (dir / "merged").string());
    FAIL() << "a writer this build lacks must be an error";
  } catch (const Error& e) {
    EXPECT_EQ(e.what_text(), "unknown writer 'mvtecc' (did you mean 'mvtec'?)") << e.Format();
    EXPECT_NE(e.fix().find("has the writer 'mvtecc'"), std::string::npos) << e.Format();
  }
}

// A merge stopped by a full disk or killed outright leaves its folder marked
// unfinished (no manifest); rerunning the same merge starts it over and gives
// the bytes of an uninterrupted one. Any other non-empty folder is refused.
TEST(Generate, InterruptedMergeContinuesByRerunning) {
  ScratchDir dir;
  const auto recipe = WriteRecipe(dir, kRecipe);
  RunGenerate(Options(recipe, dir / "full", 2));
  GenerateTwoShards(dir, recipe);
  const std::vector<std::string> shards = {(dir / "shard0").string(), (dir / "shard1").string()};
  const auto full = TreeHashes(dir / "full");

  EXPECT_NE(ErrorOnFullDisk(100000, [&] { RunMerge(shards, (dir / "m1").string()); })
                .what_text()
                .find("No space left"),
            std::string::npos);
  EXPECT_FALSE(fs::exists(dir / "m1" / "manifest.sqlite"));
  EXPECT_TRUE(fs::exists(dir / "m1" / ".flawforge" / "unfinished.json"));
  // Not an unfinished merge of ours: refused, not cleared.
  EXPECT_NE(ErrorOf([&] { RunMerge(shards, (dir / "shard0").string()); }).find("not empty"),
            std::string::npos);
  RunMerge(shards, (dir / "m1").string());
  EXPECT_EQ(TreeHashes(dir / "m1"), full);
  EXPECT_NE(ErrorOf([&] { RunMerge(shards, (dir / "m1").string()); }).find("not empty"),
            std::string::npos);  // finished: refused as any dataset

  // SIGKILL once some files are in place (a few tries, in case one merge
  // finishes before the kill lands).
  bool caught_midway = false;
  for (int attempt = 0; attempt < 4 && !caught_midway; ++attempt) {
    const fs::path out = dir / ("k" + std::to_string(attempt));
    const pid_t child = fork();
    ASSERT_GE(child, 0);
    if (child == 0) {
      try {
        RunMerge(shards, out.string());
      } catch (...) {
      }
      _exit(0);
    }
    for (int i = 0; i < 20000; ++i) {
      std::error_code ec;
      if (fs::exists(out / "samples" / "00000" / "00000003_image.png", ec)) break;
      std::this_thread::sleep_for(std::chrono::microseconds(100));
    }
    kill(child, SIGKILL);
    int status = 0;
    waitpid(child, &status, 0);
    caught_midway = !fs::exists(out / "manifest.sqlite");
    if (caught_midway) {
      RunMerge(shards, out.string());
      EXPECT_EQ(TreeHashes(out), full);
    }
  }
  EXPECT_TRUE(caught_midway) << "every merge finished before the kill";
}

// A layout of patches in a dataset without patches would be written empty:
// an error at the writer (or at patches:, for the default layouts) saying how
// to write whole samples instead.
TEST(Generate, PatchLayoutsWithoutPatchesAreErrors) {
  ScratchDir dir;
  std::string text = kRecipe;
  const std::string patches =
      "patches: {size: 32, stride: 32, ng_min_pixels: 10, ng_min_depth_um: 5}\n";
  text.replace(text.find(patches), patches.size(), "patches: {enabled: false}\n");
  const std::string named = ErrorOf([&] {
    RunGenerate(Options(WriteRecipe(dir, text + "writers: {mvtec: {}}\n", "a.yaml"), dir / "a"));
  });
  EXPECT_NE(named.find("mvtec layout is made of patches"), std::string::npos) << named;
  EXPECT_NE(named.find("a.yaml:"), std::string::npos) << named;
  EXPECT_NE(named.find("unit: sample"), std::string::npos) << named;
  const std::string defaults =
      ErrorOf([&] { RunGenerate(Options(WriteRecipe(dir, text, "b.yaml"), dir / "b")); });
  EXPECT_NE(defaults.find("default layouts"), std::string::npos) << defaults;
  EXPECT_FALSE(fs::exists(dir / "a" / "manifest.sqlite"));
  const auto ok = RunGenerate(
      Options(WriteRecipe(dir, text + "writers: {mvtec: {unit: sample}, coco: {}}\n", "c.yaml"),
              dir / "c"));
  EXPECT_EQ(ok.generated, 24);
  EXPECT_FALSE(fs::is_empty(dir / "c" / "mvtec"));
}

TEST(Generate, UnknownGeneratorSuggestsTheClosest) {
  ScratchDir dir;
  std::string text = kRecipe;
  text.replace(text.find("generator: test_discs"), std::string("generator: test_discs").size(),
               "generator: surfac");
  try {
    RunGenerate(Options(WriteRecipe(dir, text), dir / "out"));
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(e.what_text().find("unknown generator 'surfac' (did you mean 'surface'?)"),
              std::string::npos)
        << e.Format();
    EXPECT_NE(e.where().find("r.yaml:7:"), std::string::npos) << e.Format();
  }
}

TEST(Generate, SeedChangesOutput) {
  ScratchDir dir;
  const auto recipe = WriteRecipe(dir, kRecipe);
  RunGenerate(Options(recipe, dir / "a"));
  auto o = Options(recipe, dir / "b");
  o.seed = 12;
  RunGenerate(o);
  EXPECT_NE(TreeHashes(dir / "a"), TreeHashes(dir / "b"));
}

TEST(Generate, RefusesToOverwrite) {
  ScratchDir dir;
  const auto recipe = WriteRecipe(dir, kRecipe);
  RunGenerate(Options(recipe, dir / "out"));
  EXPECT_THROW(RunGenerate(Options(recipe, dir / "out")), Error);
  fs::create_directories(dir / "other");
  std::ofstream(dir / "other" / "keep.txt") << "mine";
  EXPECT_THROW(RunGenerate(Options(recipe, dir / "other")), Error);
  EXPECT_EQ(ReadFile(dir / "other" / "keep.txt"), "mine");
  // Resuming a finished dataset is a no-op; with another seed it is refused.
  auto resume = Options(recipe, dir / "out");
  resume.resume = true;
  EXPECT_TRUE(RunGenerate(resume).already_complete);
  resume.seed = 99;
  EXPECT_THROW(RunGenerate(resume), Error);
}

TEST(Generate, OutputUnderAFileIsAClearError) {
  ScratchDir dir;
  std::ofstream(dir / "file") << "x";
  try {
    RunGenerate(Options(WriteRecipe(dir, kRecipe), dir / "file" / "out"));
    FAIL();
  } catch (const Error& e) {
    EXPECT_FALSE(e.fix().empty());
  }
}

TEST(Generate, UnknownKeyIsReportedWithLocation) {
  ScratchDir dir;
  std::string text = kRecipe;
  text += "patchez: {size: 3}\n";
  try {
    RunGenerate(Options(WriteRecipe(dir, text), dir / "out"));
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(e.where().find("r.yaml:11:1"), std::string::npos) << e.Format();
    EXPECT_NE(e.fix().find("patches"), std::string::npos) << e.Format();
  }
  EXPECT_FALSE(fs::exists(dir / "out"));
}

// A full disk mid-run: a clear error, committed samples intact, and --resume
// afterwards gives exactly the bytes of an uninterrupted run.
TEST(Generate, FullDiskKeepsCommittedSamplesAndResumes) {
  ScratchDir dir;
  const auto recipe = WriteRecipe(dir, kRecipe);
  RunGenerate(Options(recipe, dir / "clean"));
  const Error e = ErrorOnFullDisk(60000, [&] { RunGenerate(Options(recipe, dir / "out")); });
  EXPECT_NE(e.what_text().find("No space left on device"), std::string::npos) << e.Format();
  EXPECT_NE(e.fix().find("--resume"), std::string::npos) << e.Format();
  {
    auto journal = dataset::Journal::Open(dir / "out");
    const auto records = journal->Records();
    EXPECT_GT(records.size(), 0u);
    EXPECT_LT(records.size(), 24u);
    for (const auto& rec : records) {
      for (const auto& f : rec.files) {
        ASSERT_EQ(Sha256Hex(ReadFile(dir / "out" / f.path)), f.sha256) << f.path;
      }
    }
  }
  auto resume = Options(recipe, dir / "out", 2);
  resume.resume = true;
  const auto r = RunGenerate(resume);
  EXPECT_GT(r.reused, 0);
  EXPECT_EQ(r.reused + r.generated, 24);
  EXPECT_EQ(TreeHashes(dir / "clean"), TreeHashes(dir / "out"));
}

// A full disk wherever it strikes — the samples' own files, each writer's
// per-sample files (extra layers included), the aggregate files at the end —
// is a clear error, and --resume then gives the bytes of an uninterrupted run.
TEST(Generate, FullDiskInEveryWriterResumes) {
  ScratchDir dir;
  std::string text = kRecipe;
  text.replace(text.find("test_discs: {"), 13, "test_discs: {layers: true, ");
  const auto recipe = WriteRecipe(dir, text);
  RunGenerate(Options(recipe, dir / "clean"));
  const auto clean = TreeHashes(dir / "clean");
  int64_t total = 0;
  for (const auto& [path, hash] : clean) {
    if (path.rfind("manifest.sqlite", 0) != 0)
      total += static_cast<int64_t>(fs::file_size(dir / "clean" / path));
  }
  // Spread over the run, then the last byte of the COCO annotations and of
  // the manifest, written last.
  std::vector<int64_t> budgets;
  for (int k = 0; k < 14; ++k) budgets.push_back(total * (2 * k + 1) / 28);
  budgets.push_back(total - static_cast<int64_t>(fs::file_size(dir / "clean" / "manifest.jsonl")) -
                    1);
  budgets.push_back(total - 1);
  std::set<std::string> hit;
  for (size_t k = 0; k < budgets.size(); ++k) {
    const int64_t budget = budgets[k];
    SCOPED_TRACE("fault after " + std::to_string(budget) + " of " + std::to_string(total) +
                 " bytes");
    const fs::path out = dir / ("out" + std::to_string(k));
    const Error e = ErrorOnFullDisk(budget, [&] { RunGenerate(Options(recipe, out)); });
    EXPECT_NE(e.what_text().find("No space left on device"), std::string::npos) << e.Format();
    EXPECT_NE(e.fix().find("--resume"), std::string::npos) << e.Format();
    if (e.where().empty()) continue;  // no error (a failure above): nothing to resume
    const std::string where = fs::relative(e.where(), out).string();
    hit.insert(where.substr(0, where.find('/')));
    auto resume = Options(recipe, out);
    resume.resume = true;
    RunGenerate(resume);
    EXPECT_EQ(TreeHashes(out), clean);
  }
  for (const char* folder : {"samples", "coco", "imagefolder", "mvtec", "manifest.jsonl"}) {
    EXPECT_TRUE(hit.count(folder))
        << folder << " never hit; hit: " << ::testing::PrintToString(hit);
  }
}

// SIGKILL mid-run (in a child process), then --resume: complete, no duplicate,
// missing or corrupt file.
TEST(Generate, KilledRunResumesToIdenticalOutput) {
  ScratchDir dir;
  std::string text = kRecipe;
  // Slow enough samples (24 x 150 ms on 2 threads) that the kill below lands
  // mid-run even when a loaded machine delays this process's polling.
  text.replace(text.find("test_discs: {"), 13, "test_discs: {sleep_ms: 150, ");
  const auto recipe = WriteRecipe(dir, text);
  RunGenerate(Options(recipe, dir / "clean", 2));
  const pid_t child = fork();
  ASSERT_GE(child, 0);
  if (child == 0) {
    try {
      RunGenerate(Options(recipe, dir / "out", 2));
    } catch (...) {
    }
    _exit(0);
  }
  // Kill it once a few samples are committed.
  for (int i = 0; i < 500; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
    std::error_code ec;
    if (!fs::exists(dataset::JournalPath(dir / "out"), ec)) continue;
    try {
      if (dataset::Journal::Open(dir / "out")->Committed().size() >= 5) break;
    } catch (const Error&) {
    }
  }
  kill(child, SIGKILL);
  int status = 0;
  waitpid(child, &status, 0);
  ASSERT_TRUE(WIFSIGNALED(status));
  ASSERT_TRUE(fs::exists(dataset::JournalPath(dir / "out")));
  auto resume = Options(recipe, dir / "out", 1);
  resume.resume = true;
  const auto r = RunGenerate(resume);
  EXPECT_GE(r.reused, 5);
  EXPECT_LT(r.reused, 24);
  EXPECT_EQ(TreeHashes(dir / "clean"), TreeHashes(dir / "out"));
}

TEST(Generate, CorruptInputImageIsNamedAndWorkKept) {
  ScratchDir dir;
  fs::create_directories(dir / "photos");
  for (int i = 0; i < 3; ++i) {
    cv::Mat img(64, 96, CV_8UC1, cv::Scalar(100 + 20 * i));
    image::Write((dir / ("photos/good" + std::to_string(i) + ".png")).string(), img);
  }
  std::ofstream(dir / "photos" / "good3.png") << "not a png at all";
  std::string text = kRecipe;
  text.replace(text.find("  builtin: {finish: brushed, width: 96, height: 64}\n"),
               std::string("  builtin: {finish: brushed, width: 96, height: 64}\n").size(),
               "  images: photos\n");
  const auto recipe = WriteRecipe(dir, text);
  try {
    RunGenerate(Options(recipe, dir / "out"));
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(e.where().find("good3.png"), std::string::npos) << e.Format();
    EXPECT_NE(e.fix().find("--resume"), std::string::npos) << e.Format();
  }
  auto journal = dataset::Journal::Open(dir / "out");
  EXPECT_EQ(journal->Committed().size(), 3u);  // samples 0..2 (1 thread, in order)
}

// A journal damaged on disk (a torn copy, a bad sector, a hand edit) is a
// clear error naming it when --resume reads it, never a crash or a garbage
// record; the fuzz target tests/fuzz/journal_fuzz.cc searches the rest.
TEST(Generate, DamagedJournalIsAClearErrorOnResume) {
  ScratchDir dir;
  const auto recipe = WriteRecipe(dir, kRecipe);
  ErrorOnFullDisk(60000, [&] { RunGenerate(Options(recipe, dir / "out")); });
  const fs::path journal = dataset::JournalPath(dir / "out");
  const std::string intact = ReadFile(journal);
  auto resume = Options(recipe, dir / "out");
  resume.resume = true;
  const std::vector<std::pair<std::string, std::string>> damages = {
      {"UPDATE meta SET value = '0' WHERE key = 'shard_count'", "shard_count"},
      {"UPDATE meta SET value = 'x12' WHERE key = 'seed'", "seed"},
      {"UPDATE meta SET value = '3' WHERE key = 'shard_index'", "shard_index"},
      {"UPDATE records SET record = '{\"index\": 0, \"split\"' WHERE sample_index = 0",
       "record of sample 0"},
      {"UPDATE records SET record = replace(record, '\"width\":96', '\"width\":1e40') "
       "WHERE sample_index = 0",
       "width"},
      {"UPDATE records SET sample_index = 1000 WHERE sample_index = 0", "sample 1000"},
  };
  for (const auto& [sql, named] : damages) {
    WriteFileAtomic(journal, intact);
    {
      dataset::SqliteDb db(journal.string(), /*create=*/false);
      db.Exec(sql);
    }
    const std::string message = ErrorOf([&] { RunGenerate(resume); });
    EXPECT_NE(message.find(named), std::string::npos) << sql << "\n" << message;
    EXPECT_NE(message.find("journal.sqlite"), std::string::npos) << sql << "\n" << message;
  }
  // Cut short: SQLite's own check.
  WriteFileAtomic(journal, intact.substr(0, 3000));
  EXPECT_NE(ErrorOf([&] { RunGenerate(resume); }).find("journal.sqlite"), std::string::npos);
}

}  // namespace
}  // namespace flawforge::pipeline
