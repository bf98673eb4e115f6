#include "flawforge/render/aov.h"

#include <algorithm>
#include <cmath>

#include "flawforge/util/error.h"
#include "flawforge/util/log.h"

namespace flawforge::render {
namespace {

cv::Vec3f ToCv(const Eigen::Vector3f& v) { return {v.x(), v.y(), v.z()}; }

}  // namespace

AovImages RenderAov(const Scene& scene, const Camera& camera, ThreadPool& pool) {
  const int w = camera.width(), h = camera.height();
  FF_CHECK(w > 0 && h > 0);
  AovImages out;
  out.mask = cv::Mat(h, w, CV_8U, cv::Scalar(0));
  for (cv::Mat* m : {&out.position_mm, &out.normal_world, &out.normal_camera,
                     &out.geometric_normal_world, &out.geometric_normal_camera}) {
    *m = cv::Mat(h, w, CV_32FC3, cv::Scalar::all(0));
  }
  out.depth_mm = cv::Mat(h, w, CV_32F, cv::Scalar(0));
  out.ray_distance_mm = cv::Mat(h, w, CV_32F, cv::Scalar(0));
  out.defect_depth_um = cv::Mat(h, w, CV_32F, cv::Scalar(0));
  out.uv = cv::Mat(h, w, CV_32FC2, cv::Scalar::all(0));
  out.triangle_id = cv::Mat(h, w, CV_32S, cv::Scalar(-1));
  out.mesh_id = cv::Mat(h, w, CV_32S, cv::Scalar(-1));
  out.defect_id = cv::Mat(h, w, CV_32S, cv::Scalar(-1));

  const Eigen::Matrix3f camera_from_world_r = camera.camera_from_world().linear().cast<float>();
  const Eigen::Isometry3f camera_from_world = camera.camera_from_world().cast<float>();
  std::vector<int64_t> row_hits(static_cast<size_t>(h), 0);

  // Each row writes only its own pixels, so the result is the same on any thread count.
  ParallelFor(pool, 0, h, [&](int64_t row) {
    const int y = static_cast<int>(row);
    std::vector<Ray> rays(static_cast<size_t>(w));
    for (int x = 0; x < w; ++x) rays[static_cast<size_t>(x)] = camera.GenerateRay(x, y);
    std::vector<Hit> hits;
    scene.IntersectMany(rays, &hits);
    for (int x = 0; x < w; ++x) {
      const Hit& hit = hits[static_cast<size_t>(x)];
      if (!hit.valid) continue;
      ++row_hits[static_cast<size_t>(y)];
      const geometry::TriangleMesh& mesh = scene.mesh(hit.mesh_id);
      const geometry::Triangle& tri = mesh.triangles[hit.triangle];
      const float bary[3] = {1.0f - hit.u - hit.v, hit.u, hit.v};
      const Ray& ray = rays[static_cast<size_t>(x)];

      // The hit point from the barycentrics, not origin + t·dir: exact on the
      // surface whatever the distance to the camera.
      Eigen::Vector3f p = Eigen::Vector3f::Zero();
      for (int k = 0; k < 3; ++k) p += bary[k] * mesh.positions[tri[k]];
      Eigen::Vector3f n = hit.geometric_normal;
      if (!mesh.normals.empty()) {
        Eigen::Vector3f s = Eigen::Vector3f::Zero();
        for (int k = 0; k < 3; ++k) s += bary[k] * mesh.normals[tri[k]];
        if (s.squaredNorm() > 0.0f) n = s.normalized();
      }
      const Eigen::Vector3f p_camera = camera_from_world * p;

      out.mask.at<uint8_t>(y, x) = 255;
      out.position_mm.at<cv::Vec3f>(y, x) = ToCv(p);
      out.normal_world.at<cv::Vec3f>(y, x) = ToCv(n);
      out.normal_camera.at<cv::Vec3f>(y, x) = ToCv((camera_from_world_r * n).normalized());
      out.geometric_normal_world.at<cv::Vec3f>(y, x) = ToCv(hit.geometric_normal);
      out.geometric_normal_camera.at<cv::Vec3f>(y, x) =
          ToCv((camera_from_world_r * hit.geometric_normal).normalized());
      out.depth_mm.at<float>(y, x) = -p_camera.z();
      out.ray_distance_mm.at<float>(y, x) = (p - ray.origin).norm();
      out.triangle_id.at<int32_t>(y, x) = static_cast<int32_t>(hit.triangle);
      out.mesh_id.at<int32_t>(y, x) = static_cast<int32_t>(hit.mesh_id);
      if (!mesh.uvs.empty()) {
        Eigen::Vector2f t = Eigen::Vector2f::Zero();
        for (int k = 0; k < 3; ++k) t += bary[k] * mesh.uvs[tri[k]];
        out.uv.at<cv::Vec2f>(y, x) = cv::Vec2f(t.x(), t.y());
      }
      if (!mesh.defect_depth_um.empty()) {
        float d = 0.0f;
        for (int k = 0; k < 3; ++k) d += bary[k] * mesh.defect_depth_um[tri[k]];
        out.defect_depth_um.at<float>(y, x) = std::max(d, 0.0f);
      }
      if (!mesh.defect_id.empty()) {
        int32_t id = -1;
        float best = -1.0f;
        // Strictly greater: ties go to the first vertex, so the choice is deterministic.
        for (int k = 0; k < 3; ++k) {
          const int32_t vid = mesh.defect_id[tri[k]];
          if (vid >= 0 && bary[k] > best) {
            best = bary[k];
            id = vid;
          }
        }
        out.defect_id.at<int32_t>(y, x) = id;
      }
    }
  });
  for (int64_t n : row_hits) out.num_hits += n;
  if (out.num_hits == 0) {
    const geometry::Bounds b = scene.bounds();
    const Eigen::Vector3d centre = (0.5 * (b.lo + b.hi)).cast<double>();
    const Eigen::Vector3d c_cam = camera.camera_from_world() * centre;
    std::string why;
    // A telecentric camera's rays start on its z = 0 plane, so "behind" applies to both kinds.
    if (c_cam.z() >= 0.0) {
      why = "the part is behind the camera";
    } else {
      why = "the part is outside the field of view";
    }
    throw Error("the camera sees nothing: no pixel of the " + std::to_string(w) + "x" +
                    std::to_string(h) + " image hits the part (" + why + ")",
                "camera",
                "aim the camera at the part: set look_at_mm to a point on it (its bounding box "
                "centre is [" +
                    std::to_string(centre.x()) + ", " + std::to_string(centre.y()) + ", " +
                    std::to_string(centre.z()) +
                    "] mm), place position_mm in front of it, and widen the field of view");
  }
  return out;
}

int64_t CountLitPixels(const AovImages& aov, const Light& light) {
  int64_t lit = 0;
  for (int y = 0; y < aov.mask.rows; ++y) {
    for (int x = 0; x < aov.mask.cols; ++x) {
      if (aov.mask.at<uint8_t>(y, x) == 0) continue;
      const cv::Vec3f p = aov.position_mm.at<cv::Vec3f>(y, x);
      const cv::Vec3f n = aov.normal_world.at<cv::Vec3f>(y, x);
      const Eigen::Vector3f pe(p[0], p[1], p[2]), ne(n[0], n[1], n[2]);
      // The centre of the light's sampling domain is enough to tell above from below.
      const LightSample s = light.SampleLi(pe, ne, Eigen::Vector2f(0.5f, 0.5f));
      const bool emits = s.pdf > 0.0f && (s.radiance > 0.0f).any();
      if (light.kind == LightKind::kDome || (emits && s.wi.dot(ne) > 0.0f)) ++lit;
    }
  }
  return lit;
}

std::vector<size_t> WarnUnlitLights(const AovImages& aov, const std::vector<Light>& lights) {
  std::vector<size_t> unlit;
  for (size_t i = 0; i < lights.size(); ++i) {
    if (CountLitPixels(aov, lights[i]) > 0) continue;
    unlit.push_back(i);
    FF_LOG(Warning) << lights[i].name
                    << " lights no visible pixel (it is below the surface, or aimed away, at "
                       "every pixel the camera sees): its image will be black; check its "
                       "direction, elevation_deg or position_mm";
  }
  return unlit;
}

}  // namespace flawforge::render
