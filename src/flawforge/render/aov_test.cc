#include "flawforge/render/aov.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <opencv2/core.hpp>
#include <set>

#include "flawforge/geometry/defects3d.h"
#include "flawforge/geometry/parts.h"
#include "flawforge/util/error.h"

namespace flawforge::render {
namespace {

geometry::TriangleMesh Plate(double size, double edge) {
  geometry::PlateOptions o;
  o.width_mm = size;
  o.height_mm = size;
  o.edge_length_mm = edge;
  geometry::TriangleMesh m = geometry::MakePlate(o);
  m.EnsureDefectArrays();
  return m;
}

CameraOptions Telecentric(int size_px, double fov_mm) {
  CameraOptions o;
  o.type = "orthographic";
  o.width_px = size_px;
  o.height_px = size_px;
  o.field_of_view_mm = fov_mm;
  o.position_mm = {0, 0, 50};
  o.look_at_mm = {0, 0, 0};
  return o;
}

struct Rig {
  Device device{DeviceOptions{.threads = 1}};
  Scene scene{device};
  explicit Rig(geometry::TriangleMesh mesh) {
    scene.AddMesh(std::move(mesh));
    scene.Commit();
  }
};

bool SameBytes(const cv::Mat& a, const cv::Mat& b) {
  if (a.size() != b.size() || a.type() != b.type()) return false;
  const size_t row_bytes = a.cols * a.elemSize();
  for (int y = 0; y < a.rows; ++y) {
    if (std::memcmp(a.ptr(y), b.ptr(y), row_bytes) != 0) return false;
  }
  return true;
}

TEST(AovTest, TelecentricPlateFootprintAndDepth) {
  Rig rig(Plate(10, 0.5));
  const Camera cam(Telecentric(200, 20));  // 0.1 mm pixels, centres at ±0.05 + k·0.1
  ThreadPool pool(2);
  const AovImages aov = RenderAov(rig.scene, cam, pool);
  int64_t expected_hits = 0;
  for (int y = 0; y < 200; ++y) {
    for (int x = 0; x < 200; ++x) {
      const double wx = (x - 99.5) * 0.1, wy = (99.5 - y) * 0.1;
      const bool inside = std::abs(wx) < 5.0 && std::abs(wy) < 5.0;
      expected_hits += inside;
      ASSERT_EQ(aov.mask.at<uint8_t>(y, x) != 0, inside) << x << "," << y;
      if (!inside) {
        EXPECT_EQ(aov.triangle_id.at<int32_t>(y, x), -1);
        continue;
      }
      EXPECT_EQ(aov.depth_mm.at<float>(y, x), 50.0f);
      EXPECT_EQ(aov.ray_distance_mm.at<float>(y, x), 50.0f);
      const cv::Vec3f p = aov.position_mm.at<cv::Vec3f>(y, x);
      EXPECT_NEAR(p[0], wx, 1e-5);
      EXPECT_NEAR(p[1], wy, 1e-5);
      EXPECT_EQ(p[2], 0.0f);
      EXPECT_EQ(aov.normal_camera.at<cv::Vec3f>(y, x), cv::Vec3f(0, 0, 1));
      EXPECT_EQ(aov.geometric_normal_camera.at<cv::Vec3f>(y, x), cv::Vec3f(0, 0, 1));
      EXPECT_EQ(aov.defect_id.at<int32_t>(y, x), -1);
      EXPECT_EQ(aov.defect_depth_um.at<float>(y, x), 0.0f);
    }
  }
  EXPECT_EQ(expected_hits, 100 * 100);
  EXPECT_EQ(aov.num_hits, expected_hits);
}

TEST(AovTest, PinholeHitsProjectBackToTheirPixels) {
  Rig rig(Plate(40, 2.0));
  CameraOptions o;
  o.width_px = 96;
  o.height_px = 64;
  o.fx_px = 80;
  o.k1 = -0.15;
  o.p2 = 0.002;
  o.position_mm = {5, -40, 60};
  o.look_at_mm = {0, 0, 0};
  o.up = {0, 0, 1};
  const Camera cam(o);
  ThreadPool pool(1);
  const AovImages aov = RenderAov(rig.scene, cam, pool);
  ASSERT_GT(aov.num_hits, 1000);
  double worst = 0.0;
  for (int y = 0; y < aov.mask.rows; ++y) {
    for (int x = 0; x < aov.mask.cols; ++x) {
      if (aov.mask.at<uint8_t>(y, x) == 0) continue;
      const cv::Vec3f p = aov.position_mm.at<cv::Vec3f>(y, x);
      const auto uv = cam.Project(Eigen::Vector3d(p[0], p[1], p[2]));
      ASSERT_TRUE(uv.has_value());
      worst = std::max(worst, (*uv - Eigen::Vector2d(x, y)).norm());
      // z-depth is the camera-frame distance along the optical axis.
      const Eigen::Vector3d pc = cam.camera_from_world() * Eigen::Vector3d(p[0], p[1], p[2]);
      EXPECT_NEAR(aov.depth_mm.at<float>(y, x), -pc.z(), 1e-3);
    }
  }
  EXPECT_LT(worst, 2e-3);
}

TEST(AovTest, DentGroundTruthAndDeterminism) {
  geometry::TriangleMesh mesh = Plate(4, 0.2);
  const auto d = recipe::Dict::Parse(
      "defects: [{type: dent, depth_um: 50, radius_mm: 0.5, aspect: 1, profile: spherical_cap}]\n"
      "refine: {max_edge_um: 20}\n",
      "d.yaml");
  const auto records = geometry::ApplyDefects(mesh, geometry::ParseDefects3d(d), 11, 0);
  d.ReportUnused();
  ASSERT_EQ(records.size(), 1u);
  const Eigen::Vector3d c = records[0].center;
  float mesh_max = 0.0f;
  for (float v : mesh.defect_depth_um) mesh_max = std::max(mesh_max, v);

  Rig rig(mesh);
  const Camera cam(Telecentric(250, 5));  // 20 µm pixels
  ThreadPool pool1(1), pool2(2);
  const AovImages a = RenderAov(rig.scene, cam, pool1);
  const AovImages b = RenderAov(rig.scene, cam, pool2);

  double max_depth = 0.0;
  cv::minMaxLoc(a.defect_depth_um, nullptr, &max_depth);
  // The pixel centre nearest the dent's centre is within 14 µm of it, where a
  // 50 µm-deep, 0.5 mm-radius cap is 0.08 µm shallower.
  EXPECT_NEAR(max_depth, records[0].max_depth_um, 0.5);
  EXPECT_NEAR(max_depth, mesh_max, 0.5);
  EXPECT_NEAR(records[0].max_depth_um, 50.0, 0.5);

  // Instance mask: binary (one instance, id 0) and the projected footprint,
  // up to one refined edge (20 µm) at the rim where a triangle with one
  // displaced vertex takes that vertex's id.
  std::set<int32_t> ids;
  int64_t in_mask = 0, mismatches = 0;
  for (int y = 0; y < 250; ++y) {
    for (int x = 0; x < 250; ++x) {
      const int32_t id = a.defect_id.at<int32_t>(y, x);
      ids.insert(id);
      in_mask += id == 0;
      const cv::Vec3f p = a.position_mm.at<cv::Vec3f>(y, x);
      const double r = std::hypot(p[0] - c.x(), p[1] - c.y());
      if (r < 0.5 - 0.03 && id != 0) ++mismatches;
      if (r > 0.5 + 0.03 && id != -1) ++mismatches;
      if (id == -1) {
        EXPECT_EQ(a.defect_depth_um.at<float>(y, x), 0.0f);
      }
    }
  }
  EXPECT_EQ(mismatches, 0);
  EXPECT_TRUE(ids == std::set<int32_t>({-1, 0}) || ids == std::set<int32_t>({0}));
  // Area of the mask within a pixel ring of πr² (pixels of (20 µm)²); the
  // dent may lie partly outside the 4 mm plate, so only an upper bound there.
  const double disk_px = M_PI * 0.25 / (0.02 * 0.02);
  EXPECT_LT(in_mask, disk_px + 2 * M_PI * 25 * 2);
  if (std::abs(c.x()) < 1.4 && std::abs(c.y()) < 1.4) {
    EXPECT_GT(in_mask, disk_px - 2 * M_PI * 25 * 2);
  }

  // Bit-identical on 1 and 2 threads.
  EXPECT_TRUE(SameBytes(a.mask, b.mask));
  EXPECT_TRUE(SameBytes(a.position_mm, b.position_mm));
  EXPECT_TRUE(SameBytes(a.normal_camera, b.normal_camera));
  EXPECT_TRUE(SameBytes(a.depth_mm, b.depth_mm));
  EXPECT_TRUE(SameBytes(a.defect_depth_um, b.defect_depth_um));
  EXPECT_TRUE(SameBytes(a.defect_id, b.defect_id));
  EXPECT_TRUE(SameBytes(a.triangle_id, b.triangle_id));
  EXPECT_EQ(a.num_hits, b.num_hits);
  // And with a BVH built by two Embree threads.
  {
    Device device2(DeviceOptions{.threads = 2});
    Scene scene2(device2);
    scene2.AddMesh(mesh);
    scene2.Commit();
    const AovImages e = RenderAov(scene2, cam, pool2);
    EXPECT_TRUE(SameBytes(a.defect_id, e.defect_id));
    EXPECT_TRUE(SameBytes(a.defect_depth_um, e.defect_depth_um));
    EXPECT_TRUE(SameBytes(a.normal_camera, e.normal_camera));
  }

  // The dent is visible in the normals: the rim tilts them away from +z.
  float min_nz = 1.0f;
  for (int y = 0; y < 250; ++y) {
    for (int x = 0; x < 250; ++x) {
      if (a.defect_id.at<int32_t>(y, x) == 0) {
        min_nz = std::min(min_nz, a.normal_camera.at<cv::Vec3f>(y, x)[2]);
      }
    }
  }
  EXPECT_LT(min_nz, 0.9999f);
}

TEST(AovTest, CameraThatSeesNothingIsAnError) {
  Rig rig(Plate(10, 1.0));
  ThreadPool pool(1);
  CameraOptions away;
  away.fx_px = 100;
  away.width_px = 32;
  away.height_px = 32;
  away.position_mm = {0, 0, 50};
  away.look_at_mm = {0, 0, 100};  // looking up, the plate is behind
  try {
    RenderAov(rig.scene, Camera(away), pool);
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_NE(e.what_text().find("behind the camera"), std::string::npos) << e.Format();
    EXPECT_EQ(e.where(), "camera");
    EXPECT_FALSE(e.fix().empty());
  }
  CameraOptions aside = Telecentric(32, 5);
  aside.position_mm = {100, 0, 50};
  aside.look_at_mm = {100, 0, 0};
  try {
    RenderAov(rig.scene, Camera(aside), pool);
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_NE(e.what_text().find("outside the field of view"), std::string::npos) << e.Format();
  }
  CameraOptions below = Telecentric(32, 5);
  below.position_mm = {0, 0, -50};
  below.look_at_mm = {0, 0, -100};
  EXPECT_THROW(RenderAov(rig.scene, Camera(below), pool), Error);
}

TEST(AovTest, LightBelowTheSurfaceIsReported) {
  Rig rig(Plate(10, 1.0));
  ThreadPool pool(1);
  const Camera cam(Telecentric(32, 12));
  const AovImages aov = RenderAov(rig.scene, cam, pool);
  const auto d = recipe::Dict::Parse(
      "lights:\n"
      "  - {type: directional, elevation_deg: 45}\n"
      "  - {type: directional, direction: [0, 0.2, -1]}\n"
      "  - {type: point, position_mm: [0, 0, -5]}\n"
      "  - {type: dome}\n",
      "scene.yaml");
  const auto lights = MakeLights(ParseLights(d.ChildList("lights")), cam, {0, 0, 0});
  EXPECT_EQ(CountLitPixels(aov, lights[0]), aov.num_hits);
  EXPECT_EQ(CountLitPixels(aov, lights[1]), 0);
  EXPECT_EQ(WarnUnlitLights(aov, lights), (std::vector<size_t>{1, 2}));
}

}  // namespace
}  // namespace flawforge::render
