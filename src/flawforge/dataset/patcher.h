// Cuts a sample into labelled patches (OK / NG / skipped) with a severity index.
#pragma once

#include <vector>

#include "flawforge/dataset/options.h"
#include "flawforge/dataset/record.h"
#include "flawforge/dataset/sample.h"

namespace flawforge::dataset {

// Origins of patches along one axis of length `extent`.
std::vector<int> PatchOrigins(int extent, int size, int stride, bool cover_edges);

// Severity index of a depth: the number of bin edges <= depth_um.
int DepthBin(double depth_um, const std::vector<double>& edges_um);

// The OK and NG patches of `sample` (in-between patches are skipped, and OK
// patches are kept with probability keep_ok, drawn per patch from (seed, index)).
std::vector<PatchRecord> CutPatches(const Sample& sample, const PatchOptions& options,
                                    uint64_t seed);

}  // namespace flawforge::dataset
