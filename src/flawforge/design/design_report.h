// design-optics' report.html: one self-contained page (inline SVG and PNG, no
// scripts, no network): the best rig beside the scene's own, the score against
// each parameter, CNR against depth, and the best and baseline rigs' captures
// and maps of the same defects.
#pragma once

#include <string>
#include <vector>

#include "flawforge/design/optics_design.h"

namespace flawforge::design {

// What the page shows (pointers into RunDesignOptics' state).
struct DesignReportInput {
  std::string scene_path;
  const DesignSpace* space = nullptr;
  // designs.csv's rows; rows[0] is the baseline.
  const std::vector<DesignRow>* rows = nullptr;
  size_t best = 0;
  // Sample 0 under the baseline and the best rig.
  const RigImages* baseline_images = nullptr;
  const RigImages* best_images = nullptr;
};

// The page's HTML.
std::string DesignReportHtml(const DesignReportInput& input);

}  // namespace flawforge::design
