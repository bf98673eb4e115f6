#include "flawforge/dataset/options.h"

#include <algorithm>

#include "flawforge/util/error.h"

namespace flawforge::dataset {

void PatchOptions::Check() const {
  FF_CHECK_OPTION(size >= 8 && size <= 8192, "size", "use a patch size of 8..8192 pixels");
  FF_CHECK_OPTION(stride >= 1 && stride <= 8192, "stride", "use a stride of 1..8192 pixels");
  FF_CHECK_OPTION(ng_min_pixels >= 1, "ng_min_pixels", "use at least 1 pixel");
  FF_CHECK_OPTION(ng_min_depth_um >= 0, "ng_min_depth_um", "use a depth >= 0 µm");
  FF_CHECK_OPTION(keep_ok >= 0 && keep_ok <= 1, "keep_ok", "use a fraction in [0, 1]");
  FF_CHECK_OPTION(
      std::is_sorted(depth_bins_um.begin(), depth_bins_um.end()) &&
          std::adjacent_find(depth_bins_um.begin(), depth_bins_um.end()) == depth_bins_um.end(),
      "depth_bins_um", "list strictly increasing bin edges in µm, e.g. [10, 25, 50]");
}

void SplitOptions::Check() const {
  FF_CHECK_OPTION(val_fraction >= 0 && val_fraction < 1, "val_fraction",
                  "use a fraction in [0, 1)");
  FF_CHECK_OPTION(test_fraction >= 0 && test_fraction < 1, "test_fraction",
                  "use a fraction in [0, 1)");
  FF_CHECK_OPTION(val_fraction + test_fraction < 1, "val_fraction",
                  "leave some samples for training: val_fraction + test_fraction < 1");
}

DatasetOptions ParseDatasetOptions(const recipe::Dict& root) {
  DatasetOptions o;
  {
    const recipe::Dict d = root.Child("patches");
    auto& p = o.patches;
    p.enabled = d.GetBool("enabled", p.enabled);
    p.size = static_cast<int>(d.GetInt("size", p.size));
    p.stride = static_cast<int>(d.GetInt("stride", p.size));
    p.cover_edges = d.GetBool("cover_edges", p.cover_edges);
    p.ng_min_pixels = d.GetInt("ng_min_pixels", p.ng_min_pixels);
    p.ng_min_depth_um = d.GetDouble("ng_min_depth_um", p.ng_min_depth_um);
    p.keep_ok = d.GetDouble("keep_ok", p.keep_ok);
    p.depth_bins_um = d.GetDoubles("depth_bins_um", p.depth_bins_um);
    d.Checked([&] { p.Check(); });
  }
  {
    const recipe::Dict d = root.Child("split");
    auto& s = o.split;
    s.val_fraction = d.GetDouble("val_fraction", s.val_fraction);
    s.test_fraction = d.GetDouble("test_fraction", s.test_fraction);
    d.Checked([&] { s.Check(); });
  }
  return o;
}

}  // namespace flawforge::dataset
