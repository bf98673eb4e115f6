// A thin RAII wrapper of SQLite: a connection and prepared statements. SQLite
// failures become flawforge::Error naming the database and, for a full disk,
// how to recover.
#pragma once

#include <sqlite3.h>

#include <cstdint>
#include <string>

namespace flawforge::dataset {

class SqliteStatement;

class SqliteDb {
 public:
  // Opens (creating if `create`) the database at `path`.
  SqliteDb(const std::string& path, bool create, bool read_only = false);
  ~SqliteDb();
  SqliteDb(const SqliteDb&) = delete;
  SqliteDb& operator=(const SqliteDb&) = delete;

  // Runs one or more statements without results.
  void Exec(const std::string& sql);
  sqlite3* handle() const { return db_; }
  const std::string& path() const { return path_; }
  // Throws the Error for the last failure with `context`.
  [[noreturn]] void Fail(const std::string& context) const;

 private:
  sqlite3* db_ = nullptr;
  std::string path_;
};

class SqliteStatement {
 public:
  SqliteStatement(SqliteDb& db, const std::string& sql);
  ~SqliteStatement();
  SqliteStatement(const SqliteStatement&) = delete;
  SqliteStatement& operator=(const SqliteStatement&) = delete;

  // Binds by 1-based position.
  SqliteStatement& Bind(int i, int64_t v);
  SqliteStatement& Bind(int i, double v);  // NaN binds NULL
  SqliteStatement& Bind(int i, const std::string& v);
  SqliteStatement& BindNull(int i);
  // Steps once; true if a row is available.
  bool Step();
  // Runs to completion and resets for reuse.
  void Run();
  void Reset();
  int64_t ColumnInt(int i) const;
  double ColumnDouble(int i) const;
  std::string ColumnText(int i) const;
  bool ColumnIsNull(int i) const;

 private:
  SqliteDb& db_;
  sqlite3_stmt* stmt_ = nullptr;
};

}  // namespace flawforge::dataset
