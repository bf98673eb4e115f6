// Whether the judge can see a dataset's defects at all: a classifier that
// does not separate its own synthetic validation set learns nothing that
// could transfer to real parts, whatever it scores on them. Header-only and
// free of libtorch, so that any command (train, tstr, fit-defects) can give
// the same warning from a validation AUROC.
#pragma once

#include <cmath>
#include <cstdio>
#include <optional>
#include <string>

namespace flawforge::metrics {

// Below this validation AUROC the defects count as invisible to the judge.
inline constexpr double kVisibleValAuroc = 0.7;

// The warning for a classifier whose AUROC on its own (synthetic) validation
// set is `val_auroc`, or nothing when it is at least kVisibleValAuroc (or NaN:
// a validation set without both classes says nothing). `tiled`: the judge
// already sees tiles at the images' own resolution (--tiles), so the advice
// is smaller tiles or stronger defects rather than tiles.
inline std::optional<std::string> VisibilityWarning(double val_auroc, bool tiled = false) {
  if (std::isnan(val_auroc) || val_auroc >= kVisibleValAuroc) return std::nullopt;
  char auroc[32];
  std::snprintf(auroc, sizeof(auroc), "%.3f", val_auroc);
  return std::string("the judge cannot see the defects on the synthetic validation set (AUROC ") +
         auroc +
         " < 0.7 on the classifier's own validation split): they are probably too faint or too "
         "small at the judge's input resolution, and a test on real images says little; " +
         (tiled ? "use smaller tiles (--tiles SIZE) or make the defects bigger, deeper or of "
                  "stronger contrast"
                : "cut the images into tiles at their own resolution (--tiles SIZE, e.g. --tiles "
                  "128) or make the defects bigger, deeper or of stronger contrast");
}

}  // namespace flawforge::metrics
