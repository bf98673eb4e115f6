#include "flawforge/dataset/sqlite.h"

#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <filesystem>
#include <string>

#include "flawforge/testing/test_util.h"
#include "flawforge/util/error.h"

namespace flawforge::dataset {
namespace {

namespace fs = std::filesystem;

// A database whose writer died in the middle of a large transaction, after
// SQLite had spilled changed pages into the file: a hot rollback journal.
void MakeHotJournal(const std::string& path) {
  {
    SqliteDb db(path, /*create=*/true);
    db.Exec("PRAGMA journal_mode=DELETE; CREATE TABLE t(k INTEGER PRIMARY KEY, v BLOB);");
    db.Exec("INSERT INTO t VALUES (1, 'kept');");
  }
  const pid_t pid = fork();
  if (pid == 0) {
    SqliteDb db(path, /*create=*/false);
    db.Exec("PRAGMA journal_mode=DELETE; PRAGMA cache_size=2; BEGIN;");
    for (int i = 2; i < 400; ++i) {
      db.Exec("INSERT INTO t VALUES (" + std::to_string(i) + ", zeroblob(4000));");
    }
    _exit(0);  // no COMMIT, no close: as a kill -9 would leave it
  }
  int status = 0;
  waitpid(pid, &status, 0);
  ASSERT_TRUE(WIFEXITED(status));
  ASSERT_GT(fs::file_size(path + "-journal"), 0u) << "no hot journal was left";
}

int64_t Rows(SqliteDb& db) {
  SqliteStatement q(db, "SELECT count(*) FROM t");
  EXPECT_TRUE(q.Step());
  return q.ColumnInt(0);
}

TEST(Sqlite, ReadOnlyOpenRollsBackWhatAKilledWriterLeft) {
  testing::ScratchDir dir;
  const std::string path = (dir / "m.sqlite").string();
  MakeHotJournal(path);
  SqliteDb db(path, /*create=*/false, /*read_only=*/true);
  EXPECT_EQ(Rows(db), 1);  // the killed transaction is gone
  EXPECT_FALSE(fs::exists(path + "-journal"));
  // Still a reader: writing is refused.
  EXPECT_THROW(db.Exec("INSERT INTO t VALUES (5, 'x');"), Error);
}

}  // namespace
}  // namespace flawforge::dataset
