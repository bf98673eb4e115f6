#include "flawforge/dataset/sqlite.h"

#include <unistd.h>

#include <cmath>
#include <filesystem>

#include "flawforge/util/error.h"

namespace flawforge::dataset {

namespace {

// Whether a process writing `path` died mid-transaction, leaving a hot
// rollback journal beside it (a killed `review` server, say).
bool HasHotJournal(const std::string& path) {
  std::error_code ec;
  const std::filesystem::path journal(path + "-journal");
  return std::filesystem::is_regular_file(journal, ec) &&
         std::filesystem::file_size(journal, ec) > 0 && !ec;
}

}  // namespace

SqliteDb::SqliteDb(const std::string& path, bool create, bool read_only) : path_(path) {
  // SQLite rolls a hot journal back on the first read, which a read-only
  // connection may not do (SQLITE_READONLY_ROLLBACK): a reader that may
  // write the folder opens it writable, then promises not to write.
  const std::string folder = std::filesystem::path(path).parent_path().string();
  const bool recover = read_only && HasHotJournal(path) && ::access(path.c_str(), W_OK) == 0 &&
                       ::access(folder.empty() ? "." : folder.c_str(), W_OK) == 0;
  int flags = read_only && !recover ? SQLITE_OPEN_READONLY : SQLITE_OPEN_READWRITE;
  if (create && !read_only) flags |= SQLITE_OPEN_CREATE;
  if (sqlite3_open_v2(path.c_str(), &db_, flags | SQLITE_OPEN_FULLMUTEX, nullptr) != SQLITE_OK) {
    const std::string msg = db_ ? sqlite3_errmsg(db_) : "out of memory";
    sqlite3_close(db_);
    db_ = nullptr;
    throw Error("could not open database: " + msg, path,
                create ? "check that the output folder is writable"
                       : "check the path; a dataset folder holds manifest.sqlite");
  }
  sqlite3_busy_timeout(db_, 10000);
  if (recover) Exec("PRAGMA query_only = ON;");
}

SqliteDb::~SqliteDb() { sqlite3_close(db_); }

void SqliteDb::Fail(const std::string& context) const {
  const int code = sqlite3_extended_errcode(db_) & 0xff;
  std::string fix = "check the database file";
  if (sqlite3_extended_errcode(db_) == SQLITE_READONLY_ROLLBACK) {
    fix =
        "a process writing it was killed mid-transaction; give write access to its folder "
        "once, so that the transaction can be rolled back";
  } else if (code == SQLITE_FULL) {
    fix = "free space on the disk, then rerun with --resume";
  } else if (code == SQLITE_READONLY || code == SQLITE_PERM || code == SQLITE_CANTOPEN) {
    fix = "make the output folder writable";
  } else if (code == SQLITE_CORRUPT || code == SQLITE_NOTADB) {
    fix = "the database is damaged; regenerate the dataset";
  }
  throw Error(context + ": " + sqlite3_errmsg(db_), path_, fix);
}

void SqliteDb::Exec(const std::string& sql) {
  char* err = nullptr;
  if (sqlite3_exec(db_, sql.c_str(), nullptr, nullptr, &err) != SQLITE_OK) {
    sqlite3_free(err);
    Fail("database statement failed");
  }
}

SqliteStatement::SqliteStatement(SqliteDb& db, const std::string& sql) : db_(db) {
  if (sqlite3_prepare_v2(db.handle(), sql.c_str(), -1, &stmt_, nullptr) != SQLITE_OK) {
    db.Fail("could not prepare a database statement");
  }
}

SqliteStatement::~SqliteStatement() { sqlite3_finalize(stmt_); }

SqliteStatement& SqliteStatement::Bind(int i, int64_t v) {
  sqlite3_bind_int64(stmt_, i, v);
  return *this;
}
SqliteStatement& SqliteStatement::Bind(int i, double v) {
  if (std::isfinite(v)) {
    sqlite3_bind_double(stmt_, i, v);
  } else {
    sqlite3_bind_null(stmt_, i);
  }
  return *this;
}
SqliteStatement& SqliteStatement::Bind(int i, const std::string& v) {
  sqlite3_bind_text(stmt_, i, v.data(), static_cast<int>(v.size()), SQLITE_TRANSIENT);
  return *this;
}
SqliteStatement& SqliteStatement::BindNull(int i) {
  sqlite3_bind_null(stmt_, i);
  return *this;
}

bool SqliteStatement::Step() {
  const int rc = sqlite3_step(stmt_);
  if (rc == SQLITE_ROW) return true;
  if (rc == SQLITE_DONE) return false;
  db_.Fail("database step failed");
}

void SqliteStatement::Run() {
  while (Step()) {
  }
  Reset();
}

void SqliteStatement::Reset() {
  sqlite3_reset(stmt_);
  sqlite3_clear_bindings(stmt_);
}

int64_t SqliteStatement::ColumnInt(int i) const { return sqlite3_column_int64(stmt_, i); }
double SqliteStatement::ColumnDouble(int i) const { return sqlite3_column_double(stmt_, i); }
std::string SqliteStatement::ColumnText(int i) const {
  const auto* t = sqlite3_column_text(stmt_, i);
  return t ? std::string(reinterpret_cast<const char*>(t), sqlite3_column_bytes(stmt_, i)) : "";
}
bool SqliteStatement::ColumnIsNull(int i) const {
  return sqlite3_column_type(stmt_, i) == SQLITE_NULL;
}

}  // namespace flawforge::dataset
