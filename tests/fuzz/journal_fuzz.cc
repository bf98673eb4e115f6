// A run's journal (.flawforge/journal.sqlite), as `generate --resume` and
// `merge` of unfinished shards read it: its meta, the committed indices and
// their records. The input is the database file.
#include <cstddef>
#include <cstdint>
#include <memory>
#include <set>
#include <vector>

#include "flawforge/dataset/manifest.h"
#include "tests/fuzz/fuzz_util.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace flawforge;
  const fuzz::fs::path root = fuzz::FreshDir();
  fuzz::WriteBytes(dataset::JournalPath(root), fuzz::AsText(data, size));
  fuzz::Parse([&] {
    const std::unique_ptr<dataset::Journal> journal = dataset::Journal::Open(root);
    const std::set<int64_t> committed = journal->Committed();
    const std::vector<dataset::SampleRecord> records = journal->Records();
  });
  return 0;
}
