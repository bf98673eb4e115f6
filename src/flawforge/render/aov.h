// The geometry pass: one ray through each pixel centre (no jitter: geometry
// layers are never anti-aliased) and the per-pixel layers a hit gives —
// the shared camera-ray pass of an N-light capture and the exact ground truth
// of a sample.
//
// Layers (cv::Mat, height × width; pixel (col, row) is the ray through
// Camera::GenerateRay(col, row)). Where nothing is hit: mask 0, ids -1, every
// float 0 — the mask is what says whether a value means anything.
//   mask                  CV_8U   255 hit, 0 miss
//   position_mm           CV_32FC3 world hit point
//   normal_world          CV_32FC3 interpolated vertex normal, unit (the
//                                  geometric normal where the mesh has none)
//   normal_camera         CV_32FC3 the same in the camera frame (DiLiGenT)
//   geometric_normal_world / geometric_normal_camera  CV_32FC3 facet normal
//   depth_mm              CV_32F  distance from the camera plane along the
//                                  optical axis (-z of the hit in the camera
//                                  frame; positive in front), not ray length
//   ray_distance_mm       CV_32F  distance along the ray
//   uv                    CV_32FC2 interpolated texture coordinates (0 without UVs)
//   triangle_id           CV_32S  triangle index, -1 miss
//   defect_depth_um       CV_32F  barycentric interpolation of defect_depth_um
//   defect_id             CV_32S  id of the vertex with the largest barycentric
//                                  weight among the triangle's vertices with
//                                  id ≥ 0, -1 if none: per-instance masks
//                                  (defect_id == k) are exact and binary.
#pragma once

#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "flawforge/render/camera.h"
#include "flawforge/render/embree.h"
#include "flawforge/render/light.h"
#include "flawforge/util/thread_pool.h"

namespace flawforge::render {

// The layers of the geometry pass (see the file comment).
struct AovImages {
  cv::Mat mask;
  cv::Mat position_mm;
  cv::Mat normal_world;
  cv::Mat normal_camera;
  cv::Mat geometric_normal_world;
  cv::Mat geometric_normal_camera;
  cv::Mat depth_mm;
  cv::Mat ray_distance_mm;
  cv::Mat uv;
  cv::Mat triangle_id;
  cv::Mat mesh_id;
  cv::Mat defect_depth_um;
  cv::Mat defect_id;
  // Pixels with a hit.
  int64_t num_hits = 0;
};

// Traces the geometry pass, rows in parallel on `pool` (output independent of
// the thread count). Throws flawforge::Error if no pixel sees the scene.
AovImages RenderAov(const Scene& scene, const Camera& camera, ThreadPool& pool);

// Number of hit pixels whose surface faces light `light` (n · wi > 0 at the
// pixel's position, shadows ignored).
int64_t CountLitPixels(const AovImages& aov, const Light& light);
// Logs a warning for each light that is below the surface at every hit pixel
// (its images would be black) and returns their indices.
std::vector<size_t> WarnUnlitLights(const AovImages& aov, const std::vector<Light>& lights);

}  // namespace flawforge::render
