// The route-1 generator as a library: the placement, type mix, defect-free
// share and records of `generator: surface`, for routes that draw their
// defects with their own DefectModel (route 3's diffusion generator).
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "flawforge/dataset/generator.h"
#include "flawforge/photo/input.h"
#include "flawforge/routes/surface/defects.h"
#include "flawforge/routes/surface/shading.h"

namespace flawforge::surface {

// Everything the `surface:` section configures.
struct SurfaceOptions {
  // Lights and material of the shading.
  ShadingOptions shading;
  // The defect types and how many of each a sample gets.
  std::vector<DefectEntry> defects;
  // Fraction of the samples that get no defect at all (the OK images).
  double defect_free_fraction = 0.0;
  // Fraction of the defect-free samples that get one decoy: a defect's cut
  // and blend with nothing defective inside (DefectModel::DrawDecoy), so that
  // the seams of moved defects appear on OK images too and a judge cannot
  // learn them as the defect. The sample stays OK; its params list the decoy.
  double decoy_fraction = 0.0;
  void Check() const {
    FF_CHECK_OPTION(defect_free_fraction >= 0 && defect_free_fraction <= 1, "defect_free_fraction",
                    "use a fraction in [0, 1], e.g. 0.5 for OK = NG");
    FF_CHECK_OPTION(decoy_fraction >= 0 && decoy_fraction <= 1, "decoy_fraction",
                    "use a fraction in [0, 1] of the defect-free samples");
  }
};

// A generator that draws `options.defects` on `input`'s images as
// `generator: surface` does; its samples' params name `name` as the generator.
// Shading runs only where an instance has depth, so models that replace
// pixels (coverage) need no lights.
std::unique_ptr<dataset::Generator> MakeSurfaceGenerator(
    SurfaceOptions options, const dataset::GeneratorContext& context,
    std::shared_ptr<const photo::InputSource> input, const std::string& name = "surface");

}  // namespace flawforge::surface
