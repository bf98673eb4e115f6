// Uses flawforge through its installed headers and archive: builds a plan
// from a recipe (every generator and writer registered), makes a sample,
// and shows that bad input is a flawforge::Error. Prints what it checked;
// exits 1 on any mismatch.
#include <algorithm>
#include <cstdio>

#include "flawforge/dataset/generator.h"
#include "flawforge/pipeline/generate.h"
#include "flawforge/recipe/recipe.h"
#include "flawforge/util/error.h"
#include "flawforge/version.h"

namespace {

int Fail(const char* what) {
  std::fprintf(stderr, "consumer: %s\n", what);
  return 1;
}

}  // namespace

int main() {
  using namespace flawforge;
  const auto names = dataset::GeneratorNames();
  for (const char* want : {"surface", "optical", "draem", "cutpaste"}) {
    if (std::find(names.begin(), names.end(), want) == names.end())
      return Fail("a generator is not registered (the archive was not linked whole)");
  }
  const char* text =
      "version: 1\nseed: 3\ncount: 4\n"
      "input: {builtin: {finish: brushed, width: 96, height: 96}, pixel_size_um: 40}\n"
      "generator: surface\n"
      "surface:\n  defects:\n    - {type: pit, count: 2, depth_um: 80, radius_mm: 0.6}\n"
      "patches: {size: 48, stride: 48}\n";
  const pipeline::Plan plan = pipeline::BuildPlan(recipe::ParseRecipe(text, "consumer.yaml", "."));
  const dataset::Sample sample = plan.generator->Generate(1);
  if (sample.image.cols != 96 || sample.image.rows != 96) return Fail("wrong image size");
  if (sample.defects.empty() || sample.defects[0].type != "pit") return Fail("expected pits");
  const dataset::SampleRecord record = pipeline::DescribeSample(plan, sample);
  if (record.patches.empty()) return Fail("no patches");
  try {
    (void)pipeline::BuildPlan(recipe::ParseRecipe("version: 1\ncount: -1\n", "bad.yaml", "."));
    return Fail("a negative count was accepted");
  } catch (const Error& e) {
    if (e.where().rfind("bad.yaml", 0) != 0) return Fail("the error does not say where");
  }
  std::printf("consumer: flawforge %s, %zu generators, sample 1 has %zu defects and %zu patches\n",
              FLAWFORGE_VERSION, names.size(), sample.defects.size(), record.patches.size());
  return 0;
}
