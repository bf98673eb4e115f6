// `flawforge render` as a library call: one view of one part under every
// light of a rig, with its ground truth, into a new or empty folder.
//
// Writes light_NN.exr (linear float) and light_NN.png (after the sensor) per
// light, the geometry layers as EXR (normal, depth, position, albedo,
// defect_depth_um), normal.png, defect_mask.png (0/255), defect_id.png
// (16-bit, id + 1, 0 = none), defects.json and lights.json; with directional
// lights alone also the DiLiGenT-layout files of a photometric-stereo capture.
#pragma once

#include <cstddef>
#include <cstdint>
#include <functional>
#include <string>

#include "flawforge/render/scene.h"

namespace flawforge::pipeline {

// What `flawforge render` was asked to do.
struct RenderCommandOptions {
  // Scene recipe (YAML).
  std::string scene_path;
  // Output folder (new or empty).
  std::string output_dir;
  // Worker threads (< 0: the recipe's render.threads).
  int threads = -1;
  // How the scene recipe is read; empty: render::LoadScene (every key must be
  // a scene's). The command line passes fit::LoadSceneAllowingFit, so that
  // fit-material's recipes (a scene plus `fit:`) render too, without this
  // layer knowing the fitter.
  std::function<render::SceneOptions(const std::string& path)> load_scene;
  // Throws flawforge::Error naming the missing field.
  void Check() const;
};

// What RunRender did.
struct RenderSummary {
  // Light images written (one per light of the rig).
  int num_lights = 0;
  // Pixels that see the part.
  int64_t hit_pixels = 0;
  // Defect instances placed on the part.
  size_t num_defects = 0;
};

// Renders the scene recipe opts.scene_path into opts.output_dir. Throws
// flawforge::Error if the folder is not new or empty, the recipe is invalid or
// the camera sees nothing (before any image is written).
RenderSummary RunRender(const RenderCommandOptions& opts);

}  // namespace flawforge::pipeline
