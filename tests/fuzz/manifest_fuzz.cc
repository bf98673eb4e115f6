// A finished dataset's manifest.sqlite, as `merge`, `export`, `review`,
// `info` and the judge read it: its meta, its records (JSON per sample) and
// the experts' reviews. The input is the database file.
#include <cstddef>
#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "flawforge/dataset/manifest.h"
#include "tests/fuzz/fuzz_util.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace flawforge;
  const fuzz::fs::path path = fuzz::FreshDir() / "manifest.sqlite";
  fuzz::WriteBytes(path, fuzz::AsText(data, size));
  fuzz::Parse([&] { const dataset::DatasetMeta meta = dataset::ReadManifestMeta(path); });
  fuzz::Parse([&] {
    const std::vector<dataset::SampleRecord> records = dataset::ReadManifestRecords(path);
  });
  fuzz::Parse([&] { const std::map<int64_t, std::string> r = dataset::ReadReviews(path); });
  return 0;
}
