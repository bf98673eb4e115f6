// Lights of an inspection rig: directional, point (1/r²), spot, rectangular
// area (soft shadows), a ring of N lights, and a uniform dome.
//
// One Light struct with a kind tag rather than a class hierarchy, so that the
// integrator's inner loop dispatches with a switch, not a virtual call per
// shadow ray (pbrt-v4's rule for the hot path).
//
// Units: positions mm, world frame. Directional lights give irradiance E on a
// surface facing them; point and spot lights intensity I (E = I / r² facing
// them, r in mm); area lights and the dome radiance L. The integrator's
// estimate of reflected radiance from one sample is f · value · |cos θ| / pdf
// (value = LightSample::radiance), which for delta lights (pdf = 1) is exact.
//
// Recipe (`lights:` is a list; a ring expands to `count` lights, each one
// light of the rig, numbered in order):
//   lights:
//     - {type: directional, azimuth_deg: 0, elevation_deg: 45, irradiance: 1}
//     - {type: directional, direction: [0, 0, 1], irradiance: [1, 1, 1]}
//     - {type: point, position_mm: [0, 50, 100], intensity: 1e4}
//     - {type: spot, position_mm: [0, 0, 100], look_at_mm: [0, 0, 0], intensity: 1e4,
//        cone_deg: 20, falloff_deg: 5}
//     - {type: rect, center_mm: [0, 0, 80], look_at_mm: [0, 0, 0], width_mm: 20,
//        height_mm: 10, radiance: 1}
//     - {type: ring, count: 8, radius_mm: 40, height_mm: 60, intensity: 1e4}
//     - {type: ring, count: 8, elevation_deg: 30, irradiance: 1}   # directional ring
//     - {type: dome, radiance: 0.2, sampling: cosine}
// azimuth_deg / elevation_deg and rings are in the camera frame (x right, y
// up, z toward the camera): azimuth from +x toward +y, elevation from the
// image plane (90: along the optical axis). A ring of point lights is centred
// on the optical axis, height_mm above the camera's look-at point (toward the
// camera); with elevation_deg and no radius_mm it is a ring of directional lights.
#pragma once

#include <Eigen/Core>
#include <limits>
#include <string>
#include <vector>

#include "flawforge/recipe/dict.h"
#include "flawforge/render/camera.h"

namespace flawforge::render {

// What a light is.
enum class LightKind { kDirectional, kPoint, kSpot, kRect, kDome };

// How the dome is sampled.
enum class DomeSampling { kCosine, kUniformSphere };

// One sample of the light arriving at a point.
struct LightSample {
  // Unit direction from the point toward the light, world frame.
  Eigen::Vector3f wi = Eigen::Vector3f::UnitZ();
  // Distance to the sampled point on the light, mm (infinity for directional and dome).
  float distance = std::numeric_limits<float>::infinity();
  // Radiance arriving along wi (area, dome) or irradiance at normal incidence
  // (directional, point, spot); zero where the light gives nothing.
  Eigen::Array3f radiance = Eigen::Array3f::Zero();
  // Solid-angle density of wi (1 for delta lights; 0: no sample).
  float pdf = 0.0f;
  // Whether the light is a delta distribution (MIS cannot hit it with BSDF rays).
  bool delta = true;
};

// A light, world frame.
struct Light {
  LightKind kind = LightKind::kDirectional;
  // Directional: unit direction toward the light. Spot: unit axis from the light.
  // Rect: unit emitting normal.
  Eigen::Vector3f direction = Eigen::Vector3f::UnitZ();
  // Point and spot position; rect centre, mm.
  Eigen::Vector3f position = Eigen::Vector3f::Zero();
  // Rect: half edges, mm (centre ± edge_u ± edge_v spans it).
  Eigen::Vector3f edge_u = Eigen::Vector3f::UnitX(), edge_v = Eigen::Vector3f::UnitY();
  // Irradiance (directional), intensity (point, spot) or radiance (rect, dome), linear RGB.
  Eigen::Array3f power = Eigen::Array3f::Ones();
  // Spot: cosine of the half angle of full intensity, and of the edge of the cone.
  float cos_inner = 1.0f, cos_outer = 0.0f;
  // Rect: emits from both faces.
  bool two_sided = false;
  // Dome sampling.
  DomeSampling dome_sampling = DomeSampling::kCosine;
  // Name for logs and outputs ("lights[2]", "lights[3].ring[5]").
  std::string name;

  // Samples the light seen from `point` (with unit surface normal `normal`,
  // used by the dome's cosine sampling) from two uniforms in [0, 1).
  LightSample SampleLi(const Eigen::Vector3f& point, const Eigen::Vector3f& normal,
                       const Eigen::Vector2f& u) const;
  // Solid-angle pdf SampleLi would give to direction `wi` from `point` (0
  // for delta lights and directions that miss), for MIS.
  float PdfLi(const Eigen::Vector3f& point, const Eigen::Vector3f& normal,
              const Eigen::Vector3f& wi) const;
  // Radiance along a ray from `point` in direction `wi` that reaches the light
  // unblocked (rect, dome; zero for delta lights), and its distance.
  Eigen::Array3f Le(const Eigen::Vector3f& point, const Eigen::Vector3f& wi, float* distance) const;
  // Whether the light is a delta distribution.
  bool is_delta() const {
    return kind == LightKind::kDirectional || kind == LightKind::kPoint || kind == LightKind::kSpot;
  }
};

// One `lights:` item as read from the recipe.
struct LightOptions {
  // directional, point, spot, rect, ring or dome.
  std::string type = "directional";
  // Directional: direction toward the light, world frame (empty: from azimuth/elevation).
  std::vector<double> direction;
  // Directional and directional rings: azimuth in the camera frame, degrees from +x toward +y.
  double azimuth_deg = 0.0;
  // Directional and rings: elevation above the image plane in the camera frame, degrees.
  double elevation_deg = 90.0;
  // Irradiance of directional lights (one value or RGB).
  std::vector<double> irradiance = {1.0};
  // Intensity of point and spot lights and point rings (one value or RGB), per mm².
  std::vector<double> intensity = {1.0e4};
  // Radiance of rect and dome lights (one value or RGB).
  std::vector<double> radiance = {1.0};
  // Point and spot position, mm.
  std::vector<double> position_mm = {0.0, 0.0, 100.0};
  // Spot and rect: point they aim at, mm.
  std::vector<double> look_at_mm = {0.0, 0.0, 0.0};
  // Spot: half angle of the cone, degrees.
  double cone_deg = 30.0;
  // Spot: width of the soft edge inside the cone, degrees.
  double falloff_deg = 5.0;
  // Rect: centre, mm.
  std::vector<double> center_mm = {0.0, 0.0, 100.0};
  // Rect: size along its local x and y, mm.
  double width_mm = 10.0, height_mm = 10.0;
  // Rect: world direction its local y (height) follows.
  std::vector<double> up = {0.0, 1.0, 0.0};
  // Rect: emit from both faces.
  bool two_sided = false;
  // Ring: number of lights.
  int count = 8;
  // Ring: radius, mm (0 with elevation_deg: a ring of directional lights).
  double radius_mm = 0.0;
  // Ring of point lights: height above the look-at point along the optical axis, mm.
  double ring_height_mm = 100.0;
  // Ring: azimuth of the first light, degrees.
  double start_azimuth_deg = 0.0;
  // Dome: "cosine" (about the surface normal) or "uniform" (sphere).
  std::string sampling = "cosine";
  void Check() const;
};

// Reads one `lights:` item (every key read, Check() with locations).
LightOptions ParseLightOptions(const recipe::Dict& dict);
// Reads the `lights:` list.
std::vector<LightOptions> ParseLights(const std::vector<recipe::Dict>& items);
// Turns options into world-frame lights (rings expand to `count` lights).
// `camera` gives the frame of azimuth/elevation and rings. Throws
// flawforge::Error for an empty list.
std::vector<Light> MakeLights(const std::vector<LightOptions>& options, const Camera& camera,
                              const Eigen::Vector3d& look_at_mm);

}  // namespace flawforge::render
