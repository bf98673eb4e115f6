#include "flawforge/render/camera.h"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include "flawforge/util/error.h"

namespace flawforge::render {
namespace {

using Eigen::Vector2d;
using Eigen::Vector3d;

CameraOptions Pinhole() {
  CameraOptions o;
  o.type = "pinhole";
  o.width_px = 640;
  o.height_px = 480;
  o.fx_px = 500;
  o.position_mm = {0, 0, 100};
  o.look_at_mm = {0, 0, 0};
  o.up = {0, 1, 0};
  return o;
}

TEST(CameraTest, PinholeProjectsKnownPoints) {
  const Camera cam(Pinhole());
  // Camera frame (10, 5, -100): x right, y up, 100 mm in front.
  const auto uv = cam.Project(Vector3d(10, 5, 0));
  ASSERT_TRUE(uv.has_value());
  EXPECT_NEAR(uv->x(), 500 * 0.1 + 319.5, 1e-9);
  EXPECT_NEAR(uv->y(), 239.5 - 500 * 0.05, 1e-9);
  // The optical axis hits the principal point.
  EXPECT_NEAR((*cam.Project(Vector3d(0, 0, -20)) - Vector2d(319.5, 239.5)).norm(), 0.0, 1e-9);
  // Behind the camera: no projection.
  EXPECT_FALSE(cam.Project(Vector3d(0, 0, 150)).has_value());
  // The ray through that pixel passes through the point.
  const Ray ray = cam.GenerateRay(uv->x(), uv->y());
  const Vector3d o = ray.origin.cast<double>(), d = ray.direction.cast<double>();
  const Vector3d target(10, 5, 0);
  EXPECT_NEAR((target - o).cross(d).norm(), 0.0, 1e-4);
  EXPECT_GT((target - o).dot(d), 0.0);

  // Focal length and sensor size give fx = f · width / sensor width.
  CameraOptions f = Pinhole();
  f.fx_px = 0;
  f.focal_length_mm = 25;
  f.sensor_width_mm = 6.4;
  EXPECT_NEAR(Camera(f).K()(0, 0), 2500.0, 1e-9);
  EXPECT_NEAR(Camera(f).K()(1, 1), 2500.0, 1e-9);
  f.sensor_height_mm = 4.0;  // non-square pixels
  EXPECT_NEAR(Camera(f).K()(1, 1), 25.0 * 480 / 4.0, 1e-9);
}

TEST(CameraTest, DistortionMatchesBrownConradyAndRoundTrips) {
  CameraOptions o = Pinhole();
  o.k1 = -0.2;
  o.k2 = 0.05;
  o.k3 = -0.01;
  o.p1 = 0.001;
  o.p2 = -0.002;
  o.cx_px = 321.0;
  o.cy_px = 238.0;
  const Camera cam(o);
  const Vector3d p(30, -20, -10);                   // camera frame (30, -20, -110)
  const double x = 30.0 / 110.0, y = 20.0 / 110.0;  // OpenCV frame: y down
  const double r2 = x * x + y * y;
  const double radial = 1 + o.k1 * r2 + o.k2 * r2 * r2 + o.k3 * r2 * r2 * r2;
  const double xd = x * radial + 2 * o.p1 * x * y + o.p2 * (r2 + 2 * x * x);
  const double yd = y * radial + o.p1 * (r2 + 2 * y * y) + 2 * o.p2 * x * y;
  const auto uv = cam.Project(p);
  ASSERT_TRUE(uv.has_value());
  EXPECT_NEAR(uv->x(), 500 * xd + 321.0, 1e-9);
  EXPECT_NEAR(uv->y(), 500 * yd + 238.0, 1e-9);

  // Pixel -> ray -> point on the ray -> pixel, over the whole image.
  double worst = 0.0;
  for (int v = 0; v < 480; v += 37) {
    for (int u = 0; u < 640; u += 41) {
      const Ray ray = cam.GenerateRay(u, v);
      const Vector3d q = ray.origin.cast<double>() + 57.0 * ray.direction.cast<double>();
      const auto back = cam.Project(q);
      ASSERT_TRUE(back.has_value());
      worst = std::max(worst, (*back - Vector2d(u, v)).norm());
    }
  }
  EXPECT_LT(worst, 1e-3);  // float ray directions bound this, not the iteration
  // In normalised coordinates the inverse is exact to the iteration's tolerance.
  for (double a : {-0.5, -0.1, 0.0, 0.2, 0.45}) {
    const Vector2d n(a, 0.7 * a + 0.05);
    EXPECT_NEAR((cam.Undistort(cam.Distort(n)) - n).norm(), 0.0, 1e-10);
  }
}

TEST(CameraTest, OrthographicAndPoseMatrix) {
  CameraOptions o;
  o.type = "orthographic";
  o.width_px = 200;
  o.height_px = 100;
  o.field_of_view_mm = 20;
  o.position_mm = {0, 0, 50};
  const Camera cam(o);
  EXPECT_NEAR(cam.pixel_mm(), 0.1, 1e-12);
  const auto uv = cam.Project(Vector3d(1, 2, -7));
  EXPECT_NEAR(uv->x(), 99.5 + 10, 1e-9);
  EXPECT_NEAR(uv->y(), 49.5 - 20, 1e-9);
  const Ray ray = cam.GenerateRay(109.5, 29.5);
  EXPECT_NEAR((ray.origin - Eigen::Vector3f(1, 2, 50)).norm(), 0.0f, 1e-5f);
  EXPECT_NEAR((ray.direction - Eigen::Vector3f(0, 0, -1)).norm(), 0.0f, 1e-6f);

  // Magnification and pixel pitch: 5 µm / 0.5 = 10 µm on the part.
  CameraOptions m = o;
  m.field_of_view_mm = 0;
  m.magnification = 0.5;
  m.pixel_size_um = 5;
  EXPECT_NEAR(Camera(m).pixel_mm(), 0.01, 1e-12);

  // A camera_from_world matrix gives the same pose as position/look_at/up.
  CameraOptions p = Pinhole();
  p.position_mm = {20, -30, 40};
  p.look_at_mm = {1, 2, 3};
  p.up = {0, 0, 1};
  const Camera a(p);
  CameraOptions q = p;
  const Eigen::Matrix4d mat = a.camera_from_world().matrix();
  q.camera_from_world.clear();
  for (int i = 0; i < 4; ++i) {
    for (int j = 0; j < 4; ++j) q.camera_from_world.push_back(mat(i, j));
  }
  const Camera b(q);
  const Vector3d w(3, 4, 5);
  EXPECT_NEAR((*a.Project(w) - *b.Project(w)).norm(), 0.0, 1e-9);
  // The look-at point is at the image centre and the camera frame is right-handed.
  EXPECT_NEAR((*a.Project(Vector3d(1, 2, 3)) - Vector2d(319.5, 239.5)).norm(), 0.0, 1e-9);
  EXPECT_NEAR(a.world_from_camera().linear().determinant(), 1.0, 1e-12);
}

TEST(CameraTest, BadParametersAreErrors) {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  auto expect_field = [](CameraOptions o, const std::string& field) {
    try {
      o.Check();
      ADD_FAILURE() << "no error for " << field;
    } catch (const Error& e) {
      EXPECT_EQ(e.field(), field);
    }
  };
  CameraOptions o = Pinhole();
  o.fx_px = nan;
  expect_field(o, "fx_px");
  o = Pinhole();
  o.k1 = nan;
  expect_field(o, "k1");
  o = Pinhole();
  o.width_px = 0;
  expect_field(o, "width_px");
  o = Pinhole();
  o.height_px = -3;
  expect_field(o, "height_px");
  o = Pinhole();
  o.fx_px = 0;
  expect_field(o, "focal_length_mm");
  o = Pinhole();
  o.position_mm = {0, nan, 1};
  expect_field(o, "position_mm");
  o = Pinhole();
  o.up = {0, 0, 1};  // parallel to the viewing direction
  expect_field(o, "up");
  o = Pinhole();
  o.look_at_mm = o.position_mm;
  expect_field(o, "look_at_mm");
  o = Pinhole();
  o.camera_from_world = {2, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0};
  expect_field(o, "camera_from_world");
  o = Pinhole();
  o.camera_from_world = {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 1, 1};
  expect_field(o, "camera_from_world");
  o = Pinhole();
  o.type = "orthographic";
  expect_field(o, "field_of_view_mm");
}

TEST(CameraTest, ParseWithLocations) {
  const auto d = recipe::Dict::Parse(
      "camera: {type: orthographic, width_px: 64, height_px: 32, field_of_view_mm: 8,\n"
      "         position_mm: [0, 0, 10], look_at_mm: [0, 0, 0]}\n",
      "scene.yaml");
  const CameraOptions o = ParseCamera(d.Child("camera"));
  d.ReportUnused();
  EXPECT_EQ(o.width_px, 64);
  EXPECT_EQ(o.field_of_view_mm, 8);

  const auto bad = recipe::Dict::Parse("camera: {fx_px: .nan}\n", "scene.yaml");
  try {
    ParseCamera(bad.Child("camera"));
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_NE(e.where().find("scene.yaml:1"), std::string::npos) << e.Format();
  }
  const auto typo = recipe::Dict::Parse("camera: {fx_px: 100, focal_mm: 3}\n", "scene.yaml");
  ParseCamera(typo.Child("camera"));
  EXPECT_THROW(typo.ReportUnused(), Error);
}

}  // namespace
}  // namespace flawforge::render
