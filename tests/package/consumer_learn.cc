// Uses flawforge::learn through the installed package: the judge's network
// is built, and route 3's generators are registered beside the others.
#include <algorithm>
#include <cstdio>

#include "flawforge/dataset/generator.h"
#include "flawforge/learn/model_spec.h"
#include "flawforge/learn/models.h"

int main() {
  using namespace flawforge;
  const auto names = dataset::GeneratorNames();
  if (std::find(names.begin(), names.end(), "diffusion") == names.end() ||
      std::find(names.begin(), names.end(), "surface") == names.end()) {
    std::fprintf(stderr, "consumer_learn: route 3 or route 1 is not registered\n");
    return 1;
  }
  learn::ModelSpec spec;
  spec.width = 0.5;
  const learn::ClassifierNet net = learn::MakeClassifier(spec);
  const int64_t params = learn::CountParameters(*net);
  if (params <= 0) {
    std::fprintf(stderr, "consumer_learn: the classifier has no parameters\n");
    return 1;
  }
  std::printf("consumer_learn: mobilenet_v2 x0.5 has %lld parameters\n",
              static_cast<long long>(params));
  return 0;
}
