// The scene recipe of `flawforge render`: one part with its defects, one
// material, a camera, the lights of a rig, the integrator and the sensor.
//
//   version: 1
//   seed: 7
//   part: {type: plate, width_mm: 20, height_mm: 20, edge_length_mm: 0.5}
//   defects:
//     - {type: dent, depth_um: 50, radius_mm: 1.5}
//   refine: {max_edge_um: 40}
//   material: {type: principled, base_color: [0.9, 0.9, 0.9], metallic: 1, roughness: 0.3,
//              textures: {normal: maps/normal.png, mapping: triplanar, scale_mm: 10}}
//   camera: {type: orthographic, width_px: 256, height_px: 256, field_of_view_mm: 16,
//            position_mm: [0, 0, 100]}
//   lights:
//     - {type: ring, count: 8, elevation_deg: 45, irradiance: 1}
//   render: {width: 256, height: 256, spp: 16, bounces: 0, threads: 0}
//   sensor: {enabled: true, bit_depth: 16}
//
// `render.width` / `height` set the camera's image size (they may be left out,
// then the camera's width_px / height_px hold; giving both and different is
// an error). Defects are drawn as sample index 0 of `seed`. Every key is read
// through recipe::Dict and a key nobody read is an error at file:line.
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "flawforge/geometry/defects3d.h"
#include "flawforge/geometry/parts.h"
#include "flawforge/recipe/dict.h"
#include "flawforge/render/bsdf.h"
#include "flawforge/render/camera.h"
#include "flawforge/render/embree.h"
#include "flawforge/render/integrator.h"
#include "flawforge/render/light.h"
#include "flawforge/render/sensor.h"
#include "flawforge/render/texture.h"

namespace flawforge::render {

// The `render:` section.
struct RenderOptions {
  // Image width, pixels (0: the camera's width_px).
  int width = 0;
  // Image height, pixels (0: the camera's height_px).
  int height = 0;
  // Worker threads (0: all cores).
  int threads = 0;
  // How the integrator samples: `spp` and `bounces` are the recipe's keys, the
  // rest keeps its defaults (its seed is the scene's: MakeIntegratorOptions).
  IntegratorOptions integrator;
  // Throws flawforge::Error naming the bad field.
  void Check() const;
};

// A whole scene recipe, parsed and checked.
struct SceneOptions {
  // Recipe format version (1).
  int version = 1;
  // Seed of the defects, the samples and the sensor noise.
  uint64_t seed = 0;
  // The part.
  geometry::PartOptions part;
  // Its defects and refinement.
  geometry::DefectSet3d defects;
  // The part's material.
  Material material;
  // Its texture maps (`material.textures`; no paths: none).
  TextureOptions textures;
  // The camera (its size after `render:` was applied).
  CameraOptions camera;
  // The lights of the rig.
  std::vector<LightOptions> lights;
  // Integrator settings.
  RenderOptions render;
  // Sensor model (its seed is `seed`).
  SensorOptions sensor;
};

// Reads the scene keys (part, defects, refine, material, camera, lights,
// render, sensor) of `section`, with `seed`. With `read_threads` false,
// render.threads is left unread (so setting it is an unused-key error) and is 1:
// for callers that run scenes in parallel themselves, such as a generator.
SceneOptions ParseSceneSection(const recipe::Dict& section, uint64_t seed, bool read_threads);
// Reads a scene file's root (version, seed and the scene keys), then
// root.ReportUnused().
SceneOptions ParseScene(const recipe::Dict& root);
// Loads and parses a scene recipe file.
SceneOptions LoadScene(const std::string& path);

// A scene built for rendering: the displaced mesh in an Embree scene, the
// camera, the world-frame lights and the defect records.
struct BuiltScene {
  std::unique_ptr<Device> device;
  std::unique_ptr<Scene> scene;
  std::unique_ptr<Camera> camera;
  std::vector<Light> lights;
  std::vector<geometry::Defect3dRecord> defects;
  // The material's texture maps, loaded (empty without `material.textures`).
  TextureSet textures;
  // Triangles of the (refined) mesh.
  size_t num_triangles = 0;
};

// Builds the part, applies the defects drawn for `sample_index`, builds the
// Embree scene (on options.render.threads), the camera and the lights.
BuiltScene BuildScene(const SceneOptions& options, uint64_t sample_index = 0);

// The integrator options a scene asks for: options.render.integrator with the
// scene's seed.
IntegratorOptions MakeIntegratorOptions(const SceneOptions& options);

}  // namespace flawforge::render
