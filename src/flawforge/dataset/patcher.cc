#include "flawforge/dataset/patcher.h"

#include <algorithm>
#include <cmath>
#include <set>

#include "flawforge/util/rng.h"

namespace flawforge::dataset {

std::vector<int> PatchOrigins(int extent, int size, int stride, bool cover_edges) {
  std::vector<int> origins;
  if (extent < size) return origins;
  for (int o = 0; o + size <= extent; o += stride) origins.push_back(o);
  if (cover_edges && origins.back() + size < extent) origins.push_back(extent - size);
  return origins;
}

int DepthBin(double depth_um, const std::vector<double>& edges_um) {
  return static_cast<int>(std::upper_bound(edges_um.begin(), edges_um.end(), depth_um) -
                          edges_um.begin());
}

std::vector<PatchRecord> CutPatches(const Sample& sample, const PatchOptions& options,
                                    uint64_t seed) {
  std::vector<PatchRecord> out;
  if (!options.enabled) return out;
  const cv::Mat mask = UnionMask(sample);
  const bool has_depth = !sample.depth_um.empty();
  // Instances without a depth (stains, chips: NaN in their record) are NG
  // wherever they are, whatever the depth layer says there.
  cv::Mat depthless;
  for (size_t k = 0; k < sample.masks.size(); ++k) {
    if (has_depth && std::isnan(sample.defects[k].max_depth_um)) {
      if (depthless.empty()) depthless = cv::Mat::zeros(mask.size(), CV_8UC1);
      depthless |= sample.masks[k];
    }
  }
  const auto xs = PatchOrigins(mask.cols, options.size, options.stride, options.cover_edges);
  const auto ys = PatchOrigins(mask.rows, options.size, options.stride, options.cover_edges);
  Rng rng(seed, static_cast<uint64_t>(sample.index), Stream::kPatch);
  int number = 0;
  for (int y0 : ys) {
    for (int x0 : xs) {
      PatchRecord p;
      p.index = number++;
      p.rect = cv::Rect(x0, y0, options.size, options.size);
      double max_depth = 0.0;
      for (int y = y0; y < y0 + options.size; ++y) {
        const uint8_t* m = mask.ptr<uint8_t>(y);
        const float* d = has_depth ? sample.depth_um.ptr<float>(y) : nullptr;
        const uint8_t* dl = depthless.empty() ? nullptr : depthless.ptr<uint8_t>(y);
        for (int x = x0; x < x0 + options.size; ++x) {
          if (m[x] == 0) continue;
          ++p.defect_px;
          if (d == nullptr || (dl != nullptr && dl[x] != 0)) {
            ++p.ng_px;
          } else {
            max_depth = std::max(max_depth, static_cast<double>(d[x]));
            if (d[x] > options.ng_min_depth_um) ++p.ng_px;
          }
        }
      }
      // Drawn for every patch, kept or not, so that the draw of one patch never
      // depends on the labels of the others.
      const bool keep_if_ok = rng.Uniform() < options.keep_ok;
      if (p.defect_px == 0) {
        if (!keep_if_ok) continue;
        p.label = "OK";
        p.max_depth_um = 0.0;
        p.depth_bin = -1;
      } else if (p.ng_px >= options.ng_min_pixels) {
        p.label = "NG";
        p.max_depth_um = has_depth ? max_depth : std::numeric_limits<double>::quiet_NaN();
        p.depth_bin = has_depth ? DepthBin(max_depth, options.depth_bins_um) : -1;
        std::set<std::string> types;
        for (size_t k = 0; k < sample.masks.size(); ++k) {
          const cv::Rect overlap = sample.defects[k].bbox & p.rect;
          if (overlap.area() > 0 && cv::countNonZero(sample.masks[k](overlap)) > 0) {
            types.insert(sample.defects[k].type);
          }
        }
        p.types.assign(types.begin(), types.end());
      } else {
        continue;  // a few shallow defect pixels: neither clearly OK nor NG
      }
      out.push_back(std::move(p));
    }
  }
  return out;
}

}  // namespace flawforge::dataset
