// The `optical` generator (route 2): a part mesh with 3-D defects drawn per
// sample, rendered under every light of a photometric-stereo rig, passed
// through the sensor and solved back to a normal map (paper §3.1, §5).
//
//   generator: optical
//   optical:
//     part: {type: blade}
//     defects: [{type: dent, depth_um: {uniform: [5, 100]}}]
//     refine: {max_edge_um: 20}
//     material: {type: principled, metallic: 1, roughness: 0.35}
//     camera: {type: orthographic, field_of_view_mm: 16, position_mm: [...]}
//     lights: [{type: ring, count: 8, elevation_deg: 45, irradiance: 1}]
//     render: {width: 256, height: 256, spp: 8, bounces: 0}
//     sensor: {enabled: true, bit_depth: 16}
//     ps: {solver: robust}          # or lambertian, or material (fits the scene's material)
//     outputs: {height: true, curvature: true, captures: false}
//
// The keys are those of a `flawforge render` scene (render/scene.h) minus
// version and seed (the recipe's seed is used) and minus render.threads: each
// sample renders on one thread, since the pipeline runs samples in parallel,
// so the output is the same on any thread count.
//
// The sample's image is the solved normal map (camera frame, x right, y up,
// z toward the camera) encoded as (n + 1) / 2, in BGR order (channel 2 = x,
// 1 = y, 0 = z), linear, written with 16 bits; a pixel without a normal
// (background, unsolvable) encodes the zero vector, i.e. 0.5 grey. Masks,
// depth and records are the exact ground truth of the geometry pass.
//
// Extra layers (dataset::Layer, written beside the image and cut with the same
// patches), as `outputs:` asks: "height" (float EXR, µm toward the camera, the
// DCT Poisson integral of the solved normals over the part's silhouette, mean 0
// on the part, 0 off it), "curvature_mean" and "curvature_gauss" (float EXR, 1/µm
// and 1/µm², from that height), and "capture_KK" (16-bit linear PNG, the sensor
// image of light KK).
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <memory>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "flawforge/dataset/generator.h"
#include "flawforge/geometry/defects3d.h"
#include "flawforge/geometry/parts.h"
#include "flawforge/ps/curvature.h"
#include "flawforge/ps/integrate.h"
#include "flawforge/ps/solver.h"
#include "flawforge/render/aov.h"
#include "flawforge/render/integrator.h"
#include "flawforge/render/scene.h"
#include "flawforge/render/sensor.h"
#include "flawforge/util/error.h"
#include "flawforge/util/rng.h"
#include "flawforge/util/thread_pool.h"

namespace flawforge::optical {
namespace {

// Route 2 is built from the renderer's parts.
using render::AovImages;
using render::ApplySensor;
using render::BuildScene;
using render::BuiltScene;
using render::Camera;
using render::IntegratorOptions;
using render::Light;
using render::LightKind;
using render::MakeIntegratorOptions;
using render::MakeLights;
using render::Material;
using render::ParseSceneSection;
using render::RenderAov;
using render::RenderDirect;
using render::RenderedImages;
using render::Scene;
using render::SceneOptions;
using render::SensorOptions;

// Everything the `optical:` section configures.
struct OpticalOptions {
  // The scene (its seed is the recipe's).
  SceneOptions scene;
  // The photometric-stereo solver.
  ps::SolverOptions solver;
  // Extra layers per sample (`outputs:`): height, mean and Gaussian curvature, raw captures.
  bool output_height = true;
  bool output_curvature = true;
  bool output_captures = false;
};

// Reads the scene keys of `section` (those of a `flawforge render` scene, the
// recipe's seed, render.threads not allowed) and the `ps:` mapping.
OpticalOptions ParseOpticalOptions(const recipe::Dict& section, uint64_t seed) {
  OpticalOptions o;
  SceneOptions& s = o.scene;
  s = ParseSceneSection(section, seed, /*read_threads=*/false);

  const recipe::Dict p = section.Child("ps");
  o.solver.solver = p.GetEnum("solver", o.solver.solver, {"lambertian", "robust", "material"});
  // The material solver fits the scene's own material (its constants; texture maps are not
  // modelled).
  if (o.solver.solver == "material")
    o.solver.material = std::make_shared<const Material>(s.material);
  o.solver.threads = 1;
  p.Checked([&] { o.solver.Check(); });

  const recipe::Dict outputs = section.Child("outputs");
  o.output_height = outputs.GetBool("height", o.output_height);
  o.output_curvature = outputs.GetBool("curvature", o.output_curvature);
  o.output_captures = outputs.GetBool("captures", o.output_captures);

  // Photometric stereo needs known directions: directional lights only, and
  // at least three of them (CheckCapture later checks that they span 3-D).
  const Camera probe(s.camera);
  const std::vector<Light> lights = MakeLights(s.lights, probe, Eigen::Vector3d::Zero());
  if (lights.size() < 3) {
    section.Fail("lights",
                 "photometric stereo needs at least 3 lights, got " + std::to_string(lights.size()),
                 "use e.g. {type: ring, count: 8, elevation_deg: 45}");
  }
  for (const Light& l : lights) {
    if (l.kind != LightKind::kDirectional) {
      section.Fail("lights", "photometric stereo needs directional lights only",
                   "use directional or ring lights");
    }
  }
  return o;
}

class OpticalGenerator : public dataset::Generator {
 public:
  OpticalGenerator(OpticalOptions options, const dataset::GeneratorContext& context)
      : o_(std::move(options)), seed_(context.seed) {}

  dataset::Sample Generate(int64_t index) const override {
    const uint64_t idx = static_cast<uint64_t>(index);
    const SceneOptions& so = o_.scene;

    // The part with this sample's defects, on one thread (scene.render.threads).
    const BuiltScene built = BuildScene(so, idx);
    const Scene& scene = *built.scene;
    const Camera& camera = *built.camera;
    const std::vector<Light>& lights = built.lights;
    const std::vector<geometry::Defect3dRecord>& drawn = built.defects;
    ThreadPool pool(1);

    // Ground truth, then one image per light through the sensor.
    const AovImages aov = RenderAov(scene, camera, pool);
    IntegratorOptions integrator = MakeIntegratorOptions(so);
    integrator.seed = MixSeed(seed_, idx);
    const RenderedImages rendered =
        RenderDirect(scene, camera, lights, so.material, integrator, pool, &built.textures);
    SensorOptions sensor = so.sensor;
    sensor.seed = MixSeed(seed_ + 1, idx);

    ps::Capture capture;
    capture.mask = aov.mask;
    const Eigen::Matrix3f camera_from_world = camera.camera_from_world().rotation().cast<float>();
    if (!camera.orthographic() && o_.solver.solver == "material") {
      capture.view_directions = ViewDirections(camera, aov);
    }
    for (size_t k = 0; k < rendered.images.size(); ++k) {
      capture.images.push_back(ApplySensor(rendered.images[k], sensor, k));
      const Eigen::Vector3f d = (camera_from_world * lights[k].direction).normalized();
      capture.light_directions.emplace_back(d.x(), d.y(), d.z());
      const Eigen::Array3f& pw = lights[k].power;
      capture.light_intensities.emplace_back(pw[0], pw[1], pw[2]);
    }
    const ps::SolverResult solved = ps::Solve(capture, o_.solver);

    dataset::Sample sample;
    sample.index = index;
    sample.image = EncodeNormals(solved.normal);
    sample.encoding = image::ColorSpace::kLinear;
    sample.bit_depth = 16;
    sample.source = "optical:" + so.part.type;
    sample.pixel_size_um = PixelSizeUm(camera, aov);
    sample.depth_um = aov.defect_depth_um.clone();
    AddLayers(capture, solved, sample.pixel_size_um, &sample);

    for (size_t id = 0; id < drawn.size(); ++id) {
      cv::Mat mask = aov.defect_id == static_cast<int>(id);
      if (cv::countNonZero(mask) == 0) continue;  // not seen by the camera
      cv::Mat depth = cv::Mat::zeros(sample.depth_um.size(), CV_32FC1);
      sample.depth_um.copyTo(depth, mask);
      nlohmann::json params = drawn[id].params;
      params["mesh_max_depth_um"] = drawn[id].max_depth_um;
      params["mesh_area_mm2"] = drawn[id].area_mm2;
      const auto& c = drawn[id].center;
      params["center_mm"] = {c.x(), c.y(), c.z()};
      const int instance = static_cast<int>(sample.masks.size());
      sample.defects.push_back(dataset::MakeDefectRecord(instance, drawn[id].type, mask, depth,
                                                         sample.pixel_size_um, std::move(params)));
      sample.masks.push_back(std::move(mask));
    }
    sample.params = {{"generator", "optical"},
                     {"part", so.part.type},
                     {"solver", o_.solver.solver},
                     {"num_lights", lights.size()},
                     {"num_defects_drawn", drawn.size()},
                     {"num_defects", sample.defects.size()},
                     {"ps_mean_residual", cv::mean(solved.residual, solved.valid)[0]}};
    return sample;
  }

 private:
  // A float layer, written as EXR.
  static dataset::Layer FloatLayer(std::string name, cv::Mat image, std::string unit) {
    dataset::Layer layer;
    layer.name = std::move(name);
    layer.image = std::move(image);
    layer.unit = std::move(unit);
    layer.bit_depth = 32;
    return layer;
  }

  // The layers `outputs:` asks for, from the solved normals over the part's silhouette.
  void AddLayers(const ps::Capture& capture, const ps::SolverResult& solved, double pixel_size_um,
                 dataset::Sample* sample) const {
    if (o_.output_height || o_.output_curvature) {
      ps::IntegrateOptions integrate;
      integrate.pixel_size_um = pixel_size_um;
      const cv::Mat height = ps::HeightFromNormals(solved.normal, capture.mask, integrate);
      if (o_.output_height) sample->layers.push_back(FloatLayer("height", height, "um"));
      if (o_.output_curvature) {
        ps::CurvatureOptions curvature;
        curvature.pixel_size = pixel_size_um;
        ps::CurvatureMaps maps = ps::ComputeCurvature(height, capture.mask, curvature);
        sample->layers.push_back(FloatLayer("curvature_mean", std::move(maps.mean), "1/um"));
        sample->layers.push_back(FloatLayer("curvature_gauss", std::move(maps.gauss), "1/um^2"));
      }
    }
    if (o_.output_captures) {
      for (size_t k = 0; k < capture.images.size(); ++k) {
        char name[32];
        std::snprintf(name, sizeof(name), "capture_%02zu", k);
        sample->layers.push_back(
            {name, capture.images[k], false, image::ColorSpace::kLinear, 16, "", {}});
      }
    }
  }

  // The solver's (x, y, z) normals as a BGR image of (n + 1) / 2.
  static cv::Mat EncodeNormals(const cv::Mat& normal) {
    cv::Mat out(normal.size(), CV_32FC3);
    for (int y = 0; y < normal.rows; ++y) {
      const auto* n = normal.ptr<cv::Vec3f>(y);
      auto* o = out.ptr<cv::Vec3f>(y);
      for (int x = 0; x < normal.cols; ++x) {
        o[x] = cv::Vec3f((n[x][2] + 1.0f) * 0.5f, (n[x][1] + 1.0f) * 0.5f, (n[x][0] + 1.0f) * 0.5f);
      }
    }
    return out;
  }

  // Unit directions from each hit toward a pinhole's centre, camera frame
  // (the material solver's per-pixel view); zero where nothing is hit.
  static cv::Mat ViewDirections(const Camera& camera, const AovImages& aov) {
    cv::Mat out = cv::Mat::zeros(aov.mask.size(), CV_32FC3);
    const Eigen::Isometry3d& camera_from_world = camera.camera_from_world();
    for (int y = 0; y < out.rows; ++y) {
      const auto* p = aov.position_mm.ptr<cv::Vec3f>(y);
      const uint8_t* m = aov.mask.ptr<uint8_t>(y);
      auto* o = out.ptr<cv::Vec3f>(y);
      for (int x = 0; x < out.cols; ++x) {
        if (m[x] == 0) continue;
        // The camera centre is the origin of the camera frame.
        const Eigen::Vector3d q = camera_from_world * Eigen::Vector3d(p[x][0], p[x][1], p[x][2]);
        const Eigen::Vector3d v = -q.normalized();
        o[x] = cv::Vec3f(static_cast<float>(v.x()), static_cast<float>(v.y()),
                         static_cast<float>(v.z()));
      }
    }
    return out;
  }

  // Size of a pixel on the part, µm: exact for a telecentric camera; for a
  // pinhole an approximation, the mean depth of the seen part over fx (the
  // pixel pitch on the part at that depth, ignoring tilt and perspective).
  static double PixelSizeUm(const Camera& camera, const AovImages& aov) {
    if (camera.orthographic()) return camera.pixel_mm() * 1000.0;
    const double depth_mm = cv::mean(aov.depth_mm, aov.mask)[0];
    return depth_mm / camera.K()(0, 0) * 1000.0;
  }

  OpticalOptions o_;
  uint64_t seed_;
};

std::unique_ptr<dataset::Generator> MakeOpticalGenerator(const recipe::Dict& section,
                                                         const dataset::GeneratorContext& context) {
  return std::make_unique<OpticalGenerator>(ParseOpticalOptions(section, context.seed), context);
}

}  // namespace

FF_REGISTER_GENERATOR("optical", MakeOpticalGenerator);

}  // namespace flawforge::optical
