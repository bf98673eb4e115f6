// Measured BRDF files: a MERL binary table or a CSV of samples. The first
// byte picks the format (even: .binary, odd: .csv); the rest is the file.
// MERL tables are read whole and sampled at a few cells, so that a valid
// table costs a bounded time.
#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "flawforge/render/brdf_measurement.h"
#include "tests/fuzz/fuzz_util.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace flawforge;
  if (size == 0) return 0;
  const bool csv = (data[0] & 1) != 0;
  const fuzz::fs::path path = fuzz::FreshDir() / (csv ? "brdf.csv" : "brdf.binary");
  fuzz::WriteBytes(path, fuzz::AsText(data + 1, size - 1));
  fuzz::Parse([&] {
    const std::vector<render::BrdfMeasurement> m = render::ReadBrdfMeasurements(path.string(), 64);
  });
  return 0;
}
