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
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "flawforge/render/aov.h"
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

// One rendered view in memory: what RunRender writes, before any file.
struct SceneImages {
  // One linear CV_32FC3 (BGR) image per light, and the same after the sensor
  // (noise, gain, quantisation; SensorToFixed's CV_8U / CV_16U codes).
  std::vector<cv::Mat> linear;
  std::vector<cv::Mat> digital;
  // The geometry pass: mask, normals, depth, position, defect depth and ids.
  render::AovImages aov;
  // CV_32FC3 (BGR) base colour where the camera sees the part.
  cv::Mat albedo;
  // CV_8UC1 0/255 where a defect is; CV_16UC1 defect id + 1 (0 = none).
  cv::Mat defect_mask;
  cv::Mat defect_id;
  // defects.json's and lights.json's arrays.
  nlohmann::json defects = nlohmann::json::array();
  nlohmann::json lights = nlohmann::json::array();
  // Camera-frame unit directions toward each light and their (r, g, b)
  // power, for directional rigs (empty otherwise): a photometric-stereo capture.
  std::vector<cv::Vec3d> light_directions_camera;
  std::vector<cv::Vec3d> light_intensities;
  size_t num_triangles = 0;
};

// Renders one view of a parsed scene (sample 0's defects) on `threads`
// workers (< 0: the scene's render.threads). Throws flawforge::Error if the
// camera sees nothing.
SceneImages RenderSceneImages(render::SceneOptions scene_options, int threads = -1);

// Renders the scene recipe opts.scene_path into opts.output_dir. Throws
// flawforge::Error if the folder is not new or empty, the recipe is invalid or
// the camera sees nothing (before any image is written).
RenderSummary RunRender(const RenderCommandOptions& opts);

}  // namespace flawforge::pipeline
