#include "flawforge/dataset/manifest.h"

#include <algorithm>
#include <charconv>
#include <cstdint>
#include <map>
#include <nlohmann/json.hpp>

#include "flawforge/dataset/sqlite.h"
#include "flawforge/util/error.h"
#include "flawforge/util/file.h"

namespace flawforge::dataset {
namespace {

std::map<std::string, std::string> MetaMap(const DatasetMeta& m) {
  std::map<std::string, std::string> kv = {{"flawforge_version", m.flawforge_version},
                                           {"recipe_name", m.recipe_name},
                                           {"recipe_text", m.recipe_text},
                                           {"recipe_sha256", m.recipe_sha256},
                                           {"generator", m.generator},
                                           {"seed", std::to_string(m.seed)},
                                           {"count", std::to_string(m.count)},
                                           {"shard_index", std::to_string(m.shard_index)},
                                           {"shard_count", std::to_string(m.shard_count)}};
  // A JSON array of names, e.g. ["coco","imagefolder","mvtec"].
  if (m.writers) kv["writers"] = nlohmann::json(*m.writers).dump();
  return kv;
}

constexpr const char* kDamagedFix =
    "the database is not a flawforge manifest or journal, or is damaged: regenerate the "
    "dataset (a run's journal: delete the output folder and generate again)";

// A whole decimal number in [lo, hi], else flawforge::Error naming `key`.
template <typename T>
T MetaNumber(const std::string& text, const char* key, T lo, T hi, const std::string& where) {
  T value{};
  const char* end = text.data() + text.size();
  const auto [ptr, ec] = std::from_chars(text.data(), end, value);
  if (ec != std::errc() || ptr != end || value < lo || value > hi) {
    throw Error(std::string("dataset metadata '") + key + "' is '" + text.substr(0, 40) +
                    "', not a whole number in " + std::to_string(lo) + ".." + std::to_string(hi),
                where, kDamagedFix);
  }
  return value;
}

DatasetMeta MetaFromMap(const std::map<std::string, std::string>& kv, const std::string& where) {
  auto get = [&](const char* key) {
    const auto it = kv.find(key);
    if (it == kv.end()) {
      throw Error(std::string("dataset metadata lacks '") + key + "'", where, kDamagedFix);
    }
    return it->second;
  };
  DatasetMeta m;
  m.flawforge_version = get("flawforge_version");
  m.recipe_name = get("recipe_name");
  m.recipe_text = get("recipe_text");
  m.recipe_sha256 = get("recipe_sha256");
  m.generator = get("generator");
  m.seed = MetaNumber<uint64_t>(get("seed"), "seed", 0, UINT64_MAX, where);
  m.count = MetaNumber<int64_t>(get("count"), "count", 0, INT64_MAX, where);
  m.shard_count = MetaNumber<int>(get("shard_count"), "shard_count", 1, INT32_MAX, where);
  m.shard_index = MetaNumber<int>(get("shard_index"), "shard_index", 0, m.shard_count - 1, where);
  if (const auto it = kv.find("writers"); it != kv.end()) {
    const nlohmann::json names =
        nlohmann::json::parse(it->second, nullptr, /*allow_exceptions=*/false);
    if (!names.is_array() ||
        !std::all_of(names.begin(), names.end(), [](const auto& n) { return n.is_string(); })) {
      throw Error("dataset metadata 'writers' is not a list of names", where,
                  "the manifest is damaged; regenerate the dataset");
    }
    m.writers = names.get<std::vector<std::string>>();
  }
  return m;
}

void WriteMeta(SqliteDb& db, const DatasetMeta& meta) {
  SqliteStatement insert(db, "INSERT INTO meta(key, value) VALUES (?, ?)");
  for (const auto& [k, v] : MetaMap(meta)) {
    insert.Bind(1, k).Bind(2, v);
    insert.Run();
  }
}

// A sample's record as a journal or manifest stores it (JSON text) in the
// row of `row_index`; flawforge::Error naming the database when it is not one.
SampleRecord StoredRecord(const std::string& text, int64_t row_index, const std::string& where) {
  SampleRecord r;
  try {
    r = SampleRecordFromJson(nlohmann::json::parse(text));
  } catch (const nlohmann::json::exception& e) {
    throw Error(
        "the record of sample " + std::to_string(row_index) + " is damaged (" + e.what() + ")",
        where, kDamagedFix);
  } catch (const Error& e) {
    throw Error(
        "the record of sample " + std::to_string(row_index) + " is damaged (" + e.what_text() + ")",
        where, kDamagedFix);
  }
  if (r.index != row_index) {
    throw Error("the record in the row of sample " + std::to_string(row_index) + " is sample " +
                    std::to_string(r.index) + "'s",
                where, kDamagedFix);
  }
  return r;
}

std::map<std::string, std::string> ReadMeta(SqliteDb& db) {
  std::map<std::string, std::string> kv;
  SqliteStatement q(db, "SELECT key, value FROM meta");
  while (q.Step()) kv[q.ColumnText(0)] = q.ColumnText(1);
  return kv;
}

}  // namespace

int64_t DatasetMeta::ShardSize() const {
  if (shard_index >= count) return 0;
  return (count - shard_index + shard_count - 1) / shard_count;
}

fs::path JournalPath(const fs::path& root) { return root / ".flawforge" / "journal.sqlite"; }
fs::path ManifestPath(const fs::path& root) { return root / "manifest.sqlite"; }

Journal::Journal(std::unique_ptr<SqliteDb> db, DatasetMeta meta)
    : db_(std::move(db)), meta_(std::move(meta)) {}
Journal::~Journal() = default;

std::unique_ptr<Journal> Journal::Create(const fs::path& root, const DatasetMeta& meta) {
  const fs::path path = JournalPath(root);
  std::error_code ec;
  fs::create_directories(path.parent_path(), ec);
  if (ec) {
    throw Error("could not create the output folder: " + ec.message(), path.parent_path().string(),
                "choose an output folder you can write to (-o)");
  }
  auto db = std::make_unique<SqliteDb>(path.string(), /*create=*/true);
  db->Exec(
      "PRAGMA journal_mode=WAL; PRAGMA synchronous=NORMAL;"
      "CREATE TABLE meta(key TEXT PRIMARY KEY, value TEXT NOT NULL);"
      "CREATE TABLE records(sample_index INTEGER PRIMARY KEY, record TEXT NOT NULL);");
  db->Exec("BEGIN");
  WriteMeta(*db, meta);
  db->Exec("COMMIT");
  return std::unique_ptr<Journal>(new Journal(std::move(db), meta));
}

std::unique_ptr<Journal> Journal::Open(const fs::path& root) {
  const fs::path path = JournalPath(root);
  auto db = std::make_unique<SqliteDb>(path.string(), /*create=*/false);
  db->Exec("PRAGMA journal_mode=WAL; PRAGMA synchronous=NORMAL;");
  DatasetMeta meta = MetaFromMap(ReadMeta(*db), path.string());
  return std::unique_ptr<Journal>(new Journal(std::move(db), std::move(meta)));
}

std::set<int64_t> Journal::Committed() {
  std::lock_guard<std::mutex> lock(mu_);
  std::set<int64_t> out;
  SqliteStatement q(*db_, "SELECT sample_index FROM records");
  while (q.Step()) out.insert(q.ColumnInt(0));
  return out;
}

void Journal::Commit(const SampleRecord& record) {
  const std::string text = ToJson(record).dump();
  std::lock_guard<std::mutex> lock(mu_);
  SqliteStatement insert(*db_,
                         "INSERT OR REPLACE INTO records(sample_index, record) VALUES (?, ?)");
  insert.Bind(1, record.index).Bind(2, text);
  insert.Run();
}

void Journal::Forget(int64_t index) {
  std::lock_guard<std::mutex> lock(mu_);
  SqliteStatement del(*db_, "DELETE FROM records WHERE sample_index = ?");
  del.Bind(1, index);
  del.Run();
}

std::vector<SampleRecord> Journal::Records() {
  std::lock_guard<std::mutex> lock(mu_);
  std::vector<SampleRecord> out;
  SqliteStatement q(*db_, "SELECT sample_index, record FROM records ORDER BY sample_index");
  while (q.Step()) out.push_back(StoredRecord(q.ColumnText(1), q.ColumnInt(0), db_->path()));
  return out;
}

void WriteManifest(const fs::path& root, const DatasetMeta& meta,
                   const std::vector<SampleRecord>& records,
                   const std::vector<FileRecord>& extra_files) {
  FF_CHECK(std::is_sorted(records.begin(), records.end(),
                          [](const auto& a, const auto& b) { return a.index < b.index; }));
  // manifest.jsonl: one sample per line.
  std::string jsonl;
  for (const auto& r : records) jsonl += ToJson(r).dump() + "\n";
  std::vector<FileRecord> dataset_files = extra_files;
  WriteFileAtomic(root / "manifest.jsonl", jsonl);
  dataset_files.push_back({"manifest.jsonl", Sha256Hex(jsonl), static_cast<int64_t>(jsonl.size())});

  // manifest.sqlite: built in a temporary file, then renamed over.
  const fs::path final_path = ManifestPath(root);
  const fs::path tmp = root / "manifest.sqlite.ff-build.tmp";
  std::error_code ec;
  fs::remove(tmp, ec);
  {
    SqliteDb db(tmp.string(), /*create=*/true);
    db.Exec(
        "PRAGMA journal_mode=OFF; PRAGMA synchronous=OFF;"
        "CREATE TABLE meta(key TEXT PRIMARY KEY, value TEXT NOT NULL);"
        "CREATE TABLE samples(sample_index INTEGER PRIMARY KEY, split TEXT NOT NULL,"
        " source TEXT NOT NULL, width INTEGER, height INTEGER, channels INTEGER,"
        " bit_depth INTEGER, pixel_size_um REAL, image TEXT, num_defects INTEGER,"
        " max_depth_um REAL, record TEXT NOT NULL);"
        "CREATE TABLE defects(sample_index INTEGER NOT NULL, instance INTEGER NOT NULL,"
        " type TEXT NOT NULL, max_depth_um REAL, mean_depth_um REAL, area_px INTEGER,"
        " area_mm2 REAL, bbox_x INTEGER, bbox_y INTEGER, bbox_w INTEGER, bbox_h INTEGER,"
        " params TEXT, PRIMARY KEY(sample_index, instance));"
        "CREATE TABLE patches(sample_index INTEGER NOT NULL, patch_index INTEGER NOT NULL,"
        " x INTEGER, y INTEGER, w INTEGER, h INTEGER, label TEXT NOT NULL, max_depth_um REAL,"
        " depth_bin INTEGER, defect_px INTEGER, ng_px INTEGER, types TEXT, split TEXT,"
        " PRIMARY KEY(sample_index, patch_index));"
        "CREATE TABLE files(path TEXT PRIMARY KEY, sha256 TEXT NOT NULL, bytes INTEGER NOT NULL,"
        " sample_index INTEGER);");
    db.Exec("BEGIN");
    WriteMeta(db, meta);
    SqliteStatement ins_sample(db, "INSERT INTO samples VALUES (?,?,?,?,?,?,?,?,?,?,?,?)");
    SqliteStatement ins_defect(db, "INSERT INTO defects VALUES (?,?,?,?,?,?,?,?,?,?,?,?)");
    SqliteStatement ins_patch(db, "INSERT INTO patches VALUES (?,?,?,?,?,?,?,?,?,?,?,?,?)");
    SqliteStatement ins_file(db, "INSERT INTO files VALUES (?,?,?,?)");
    for (const auto& r : records) {
      double max_depth = std::numeric_limits<double>::quiet_NaN();
      for (const auto& d : r.defects) {
        if (std::isfinite(d.max_depth_um)) {
          max_depth =
              std::isfinite(max_depth) ? std::max(max_depth, d.max_depth_um) : d.max_depth_um;
        }
      }
      if (r.defects.empty()) max_depth = 0.0;
      ins_sample.Bind(1, r.index).Bind(2, r.split).Bind(3, r.source).Bind(4, int64_t{r.width});
      ins_sample.Bind(5, int64_t{r.height})
          .Bind(6, int64_t{r.channels})
          .Bind(7, int64_t{r.bit_depth});
      ins_sample.Bind(8, r.pixel_size_um).Bind(9, r.image_path);
      ins_sample.Bind(10, static_cast<int64_t>(r.defects.size())).Bind(11, max_depth);
      ins_sample.Bind(12, ToJson(r).dump());
      ins_sample.Run();
      for (const auto& d : r.defects) {
        ins_defect.Bind(1, r.index).Bind(2, int64_t{d.instance}).Bind(3, d.type);
        ins_defect.Bind(4, d.max_depth_um).Bind(5, d.mean_depth_um).Bind(6, d.area_px);
        ins_defect.Bind(7, d.area_mm2).Bind(8, int64_t{d.bbox.x}).Bind(9, int64_t{d.bbox.y});
        ins_defect.Bind(10, int64_t{d.bbox.width}).Bind(11, int64_t{d.bbox.height});
        ins_defect.Bind(12, d.params.dump());
        ins_defect.Run();
      }
      for (const auto& p : r.patches) {
        std::string types;
        for (const auto& t : p.types) types += (types.empty() ? "" : ",") + t;
        ins_patch.Bind(1, r.index).Bind(2, int64_t{p.index}).Bind(3, int64_t{p.rect.x});
        ins_patch.Bind(4, int64_t{p.rect.y}).Bind(5, int64_t{p.rect.width});
        ins_patch.Bind(6, int64_t{p.rect.height}).Bind(7, p.label).Bind(8, p.max_depth_um);
        ins_patch.Bind(9, int64_t{p.depth_bin}).Bind(10, p.defect_px).Bind(11, p.ng_px);
        ins_patch.Bind(12, types).Bind(13, r.split);
        ins_patch.Run();
      }
      for (const auto& f : r.files) {
        ins_file.Bind(1, f.path).Bind(2, f.sha256).Bind(3, f.bytes).Bind(4, r.index);
        ins_file.Run();
      }
    }
    for (const auto& f : dataset_files) {
      ins_file.Bind(1, f.path).Bind(2, f.sha256).Bind(3, f.bytes).BindNull(4);
      ins_file.Run();
    }
    db.Exec("COMMIT");
  }
  if (::rename(tmp.c_str(), final_path.c_str()) != 0) {
    throw Error("could not move the manifest into place", final_path.string(),
                "check that the output folder is writable");
  }
}

DatasetMeta ReadManifestMeta(const fs::path& manifest_path) {
  SqliteDb db(manifest_path.string(), /*create=*/false, /*read_only=*/true);
  return MetaFromMap(ReadMeta(db), manifest_path.string());
}

std::vector<SampleRecord> ReadManifestRecords(const fs::path& manifest_path) {
  SqliteDb db(manifest_path.string(), /*create=*/false, /*read_only=*/true);
  std::vector<SampleRecord> out;
  SqliteStatement q(db, "SELECT sample_index, record FROM samples ORDER BY sample_index");
  while (q.Step())
    out.push_back(StoredRecord(q.ColumnText(1), q.ColumnInt(0), manifest_path.string()));
  return out;
}

namespace {
constexpr const char* kReviewsTable =
    "CREATE TABLE IF NOT EXISTS reviews (sample_index INTEGER PRIMARY KEY, decision TEXT NOT "
    "NULL, decided_at TEXT NOT NULL)";
}  // namespace

std::map<int64_t, std::string> ReadReviews(const fs::path& manifest_path) {
  SqliteDb db(manifest_path.string(), /*create=*/false, /*read_only=*/true);
  std::map<int64_t, std::string> out;
  {
    SqliteStatement has(db,
                        "SELECT count(*) FROM sqlite_master WHERE type='table' AND name='reviews'");
    if (!has.Step() || has.ColumnInt(0) == 0) return out;
  }
  SqliteStatement q(db, "SELECT sample_index, decision FROM reviews ORDER BY sample_index");
  while (q.Step()) out[q.ColumnInt(0)] = q.ColumnText(1);
  return out;
}

void WriteReview(const fs::path& manifest_path, int64_t index, const std::string& decision) {
  if (!decision.empty() && decision != "accept" && decision != "reject") {
    throw Error("unknown review decision '" + decision + "'", manifest_path.string(),
                "use accept, reject or an empty decision to clear");
  }
  SqliteDb db(manifest_path.string(), /*create=*/false);
  // The manifest was written without a journal; a decision is a durable,
  // all-or-nothing transaction.
  db.Exec("PRAGMA journal_mode=DELETE; PRAGMA synchronous=FULL;");
  db.Exec(kReviewsTable);
  if (decision.empty()) {
    SqliteStatement(db, "DELETE FROM reviews WHERE sample_index = ?").Bind(1, index).Run();
    return;
  }
  SqliteStatement(db,
                  "INSERT INTO reviews (sample_index, decision, decided_at) VALUES (?, ?, "
                  "strftime('%Y-%m-%dT%H:%M:%SZ', 'now')) ON CONFLICT(sample_index) DO UPDATE SET "
                  "decision = excluded.decision, decided_at = excluded.decided_at")
      .Bind(1, index)
      .Bind(2, decision)
      .Run();
}

}  // namespace flawforge::dataset
