// The dataset's records: the run journal (what a run has committed so far)
// and the final manifest (manifest.sqlite + manifest.jsonl).
//
// A sample is committed to the journal only after all its files exist, so a
// run killed at any point loses at most the samples in flight, and `--resume`
// continues from the journal. Finalising writes the manifest from the records
// sorted by sample index, so it is byte-identical whatever the thread count,
// the order samples finished in, or how the run was sharded and merged.
#pragma once

#include <cstdint>
#include <filesystem>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <set>
#include <string>
#include <vector>

#include "flawforge/dataset/record.h"

namespace flawforge::dataset {

namespace fs = std::filesystem;

class SqliteDb;

// What identifies a dataset (and must match for resume and merge).
struct DatasetMeta {
  std::string flawforge_version;
  // File name of the recipe (never a full path), its exact text and SHA-256.
  std::string recipe_name;
  std::string recipe_text;
  std::string recipe_sha256;
  std::string generator;
  uint64_t seed = 0;
  // Samples in the whole dataset (all shards).
  int64_t count = 0;
  // This part's shard: samples i with i % shard_count == shard_index.
  int shard_index = 0;
  int shard_count = 1;
  // Names of the writers that ran, in the order they ran (so that `merge`
  // finalises with those, not with the current build's); nullopt in a
  // manifest or journal written before flawforge recorded them.
  std::optional<std::vector<std::string>> writers;
  // Whether `index` belongs to this shard.
  bool Owns(int64_t index) const { return index % shard_count == shard_index; }
  // Number of samples this shard holds when complete.
  int64_t ShardSize() const;
};

// Paths inside a dataset folder.
fs::path JournalPath(const fs::path& root);   // root/.flawforge/journal.sqlite
fs::path ManifestPath(const fs::path& root);  // root/manifest.sqlite

class Journal {
 public:
  // Creates a new journal (the folder must not hold one).
  static std::unique_ptr<Journal> Create(const fs::path& root, const DatasetMeta& meta);
  // Opens an existing journal.
  static std::unique_ptr<Journal> Open(const fs::path& root);
  ~Journal();

  const DatasetMeta& meta() const { return meta_; }
  // Indices committed so far.
  std::set<int64_t> Committed();
  // Commits one sample (its files must already exist). Thread-safe.
  void Commit(const SampleRecord& record);
  // Forgets a sample (e.g. one whose files went missing). Thread-safe.
  void Forget(int64_t index);
  // All committed records, sorted by index.
  std::vector<SampleRecord> Records();

 private:
  Journal(std::unique_ptr<SqliteDb> db, DatasetMeta meta);
  std::unique_ptr<SqliteDb> db_;
  DatasetMeta meta_;
  std::mutex mu_;
};

// Writes manifest.jsonl and manifest.sqlite (each atomically) under `root`
// from `records` sorted by index. `extra_files` are dataset-level files
// (annotations.json ...) to list in the files table.
void WriteManifest(const fs::path& root, const DatasetMeta& meta,
                   const std::vector<SampleRecord>& records,
                   const std::vector<FileRecord>& extra_files);

// The experts' review of a finished dataset (flawforge review): "accept" or
// "reject" per sample index, in manifest.sqlite's table `reviews` (created on
// first use). Each decision is its own SQLite transaction, so a server killed
// at any moment keeps every decision it answered.
std::map<int64_t, std::string> ReadReviews(const fs::path& manifest_path);
// Records `decision` ("accept", "reject", or "" to clear) for sample `index`.
// Throws flawforge::Error for another decision or an unwritable manifest.
void WriteReview(const fs::path& manifest_path, int64_t index, const std::string& decision);

// Reads a finished manifest.sqlite.
DatasetMeta ReadManifestMeta(const fs::path& manifest_path);
std::vector<SampleRecord> ReadManifestRecords(const fs::path& manifest_path);

}  // namespace flawforge::dataset
