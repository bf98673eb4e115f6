// The judge's dataset reader (`flawforge train` / `evaluate`) on a
// manifest.jsonl (one JSON record per sample; the recipe text in the meta
// gives the depth bins), then its train / val split and test items, and the
// tiling option's parser. The input is the manifest.jsonl, then a line "--"
// and a `--tiles` value. The samples' files are not there: the reader
// checks records, not pixels.
#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <string_view>
#include <vector>

#include "flawforge/learn/data.h"
#include "tests/fuzz/fuzz_util.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace flawforge;
  const std::vector<std::string_view> parts = fuzz::SplitParts(fuzz::AsText(data, size), 2);
  const fuzz::fs::path dir = fuzz::FreshDir();
  fuzz::WriteBytes(dir / "manifest.jsonl", parts[0]);
  fuzz::Parse([&] {
    const learn::Dataset ds = learn::OpenDataset(dir.string());
    const learn::TrainValSplit split = learn::SplitTrainVal(ds, 7, 0.2);
    const std::vector<learn::Item> test = learn::TestItems(ds);
  });
  fuzz::Parse([&] {
    // What parses prints back as text that parses to the same tiling.
    const learn::TileOptions tiles = learn::ParseTiles(std::string(parts[1]));
    const learn::TileOptions again = learn::ParseTiles(learn::TilesText(tiles));
    if (again.size != tiles.size || again.step() != tiles.step()) {
      std::fprintf(stderr, "fuzz: --tiles '%s' does not round-trip\n",
                   learn::TilesText(tiles).c_str());
      std::abort();
    }
  });
  return 0;
}
