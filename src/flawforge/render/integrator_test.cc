#include "flawforge/render/integrator.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstring>

#include "flawforge/geometry/parts.h"
#include "flawforge/util/error.h"

namespace flawforge::render {
namespace {

// A UV sphere of radius `r` about the origin with exact (analytic) normals,
// counter-clockwise seen from outside.
geometry::TriangleMesh Sphere(float r, int segments, int rings) {
  geometry::TriangleMesh m;
  for (int i = 0; i <= rings; ++i) {
    const float theta = kPi * i / rings;
    for (int j = 0; j <= segments; ++j) {
      const float phi = 2.0f * kPi * j / segments;
      const Vec3f n(std::sin(theta) * std::cos(phi), std::sin(theta) * std::sin(phi),
                    std::cos(theta));
      m.positions.push_back(r * n);
      m.normals.push_back(n);
    }
  }
  const auto id = [&](int i, int j) { return static_cast<uint32_t>(i * (segments + 1) + j); };
  for (int i = 0; i < rings; ++i) {
    for (int j = 0; j < segments; ++j) {
      if (i > 0) m.triangles.push_back({id(i, j), id(i + 1, j), id(i, j + 1)});
      if (i < rings - 1) m.triangles.push_back({id(i, j + 1), id(i + 1, j), id(i + 1, j + 1)});
    }
  }
  return m;
}

geometry::TriangleMesh Plate(double size, double x = 0, double z = 0) {
  geometry::PlateOptions o;
  o.width_mm = size;
  o.height_mm = size;
  o.edge_length_mm = size / 4;
  geometry::TriangleMesh m = geometry::MakePlate(o);
  geometry::Placement p;
  p.translation_mm = {x, 0, z};
  geometry::ApplyPlacement(m, p);
  return m;
}

Camera Telecentric(int size_px, double fov_mm) {
  CameraOptions o;
  o.type = "orthographic";
  o.width_px = size_px;
  o.height_px = size_px;
  o.field_of_view_mm = fov_mm;
  o.position_mm = {0, 0, 50};
  return Camera(o);
}

Light Directional(const Vec3f& toward, float irradiance) {
  Light l;
  l.kind = LightKind::kDirectional;
  l.direction = toward.normalized();
  l.power = Rgb::Constant(irradiance);
  return l;
}

Material Lambert(float albedo) {
  Material m;
  m.type = MaterialType::kLambert;
  m.base_color = Rgb::Constant(albedo);
  return m;
}

struct Rig {
  Device device{DeviceOptions{.threads = 1}};
  Scene scene{device};
  explicit Rig(std::vector<geometry::TriangleMesh> meshes) {
    for (auto& m : meshes) scene.AddMesh(std::move(m));
    scene.Commit();
  }
};

bool SameBytes(const cv::Mat& a, const cv::Mat& b) {
  if (a.size() != b.size() || a.type() != b.type()) return false;
  for (int y = 0; y < a.rows; ++y) {
    if (std::memcmp(a.ptr(y), b.ptr(y), a.cols * a.elemSize()) != 0) return false;
  }
  return true;
}

TEST(IntegratorTest, LambertianSphereMatchesClosedForm) {
  const float radius = 5.0f, albedo = 0.7f, irradiance = 2.0f;
  Rig rig({Sphere(radius, 512, 256)});
  const int size = 128;
  const double fov = 12.0, pixel = fov / size;
  const Camera cam = Telecentric(size, fov);
  const Vec3f l = Vec3f(0.4f, 0.3f, 1.0f).normalized();
  IntegratorOptions o;
  o.spp = 4;
  ThreadPool pool(2);
  const RenderedImages r =
      RenderDirect(rig.scene, cam, {Directional(l, irradiance)}, Lambert(albedo), o, pool);
  double sum_rel = 0.0, max_expected = albedo * kInvPi * irradiance;
  int lit = 0;
  for (int y = 0; y < size; ++y) {
    for (int x = 0; x < size; ++x) {
      const double wx = (x - 0.5 * (size - 1)) * pixel, wy = (0.5 * (size - 1) - y) * pixel;
      const double rho = std::hypot(wx, wy);
      // Pixels wholly on the disk, where n·l is clearly positive ("lit").
      if (rho > radius - pixel) continue;
      const Vec3f n = Vec3f(wx, wy, std::sqrt(radius * radius - rho * rho)) / radius;
      const double expected = albedo * kInvPi * irradiance * std::max(0.0f, n.dot(l));
      if (expected < 0.05 * max_expected) continue;
      const cv::Vec3f v = r.images[0].at<cv::Vec3f>(y, x);
      sum_rel += std::abs(v[1] - expected) / expected;
      ++lit;
    }
  }
  ASSERT_GT(lit, 8000);
  const double mean_rel = sum_rel / lit;
  RecordProperty("mean_relative_error", std::to_string(mean_rel));
  std::printf("sphere: %d lit pixels, mean relative error %.4f%%\n", lit, 100 * mean_rel);
  EXPECT_LT(mean_rel, 0.005);
}

TEST(IntegratorTest, WhitePlateFacingTheLightReadsEOverPi) {
  Rig rig({Plate(10)});
  IntegratorOptions o;
  o.spp = 4;
  ThreadPool pool(1);
  const RenderedImages r = RenderDirect(
      rig.scene, Telecentric(16, 8), {Directional(Vec3f::UnitZ(), 3.0f)}, Lambert(1.0f), o, pool);
  for (int y = 0; y < 16; ++y) {
    for (int x = 0; x < 16; ++x) {
      const cv::Vec3f v = r.images[0].at<cv::Vec3f>(y, x);
      for (int c = 0; c < 3; ++c) EXPECT_NEAR(v[c], 3.0f * kInvPi, 1e-5f);
    }
  }
}

TEST(IntegratorTest, BlockerCastsAShadow) {
  // Light at 45° toward +x; a 2 mm blocker 2 mm above the plate at x = 2
  // shadows x ∈ [-1, 1] of the plate, which the camera sees unobstructed.
  Rig rig({Plate(10), Plate(2, 2.0, 2.0)});
  IntegratorOptions o;
  o.spp = 4;
  ThreadPool pool(1);
  const Camera cam = Telecentric(80, 8);  // 0.1 mm pixels
  const RenderedImages r =
      RenderDirect(rig.scene, cam, {Directional(Vec3f(1, 0, 1), 1.0f)}, Lambert(0.5f), o, pool);
  const auto at = [&](double wx) {
    const int col = static_cast<int>(std::lround(wx / 0.1 + 39.5));
    return r.images[0].at<cv::Vec3f>(40, col)[1];
  };
  EXPECT_EQ(at(0.0), 0.0f);
  EXPECT_EQ(at(-0.5), 0.0f);
  EXPECT_NEAR(at(-3.0), 0.5f * kInvPi * std::sqrt(0.5f), 1e-5f);
  EXPECT_NEAR(at(3.5), 0.5f * kInvPi * std::sqrt(0.5f), 1e-5f);
}

std::vector<Light> Ring(int n) {
  std::vector<Light> lights;
  for (int k = 0; k < n; ++k) {
    const float a = 2.0f * kPi * k / n;
    lights.push_back(Directional(Vec3f(std::cos(a), std::sin(a), 1.0f), 1.0f));
  }
  return lights;
}

Material Metal() {
  Material m;
  m.type = MaterialType::kPrincipled;
  m.metallic = 0.7f;
  m.roughness = 0.3f;
  return m;
}

TEST(IntegratorTest, SharedPassEqualsEachLightAlone) {
  Rig rig({Sphere(3.0f, 64, 32), Plate(10, 0, -3)});
  const Camera cam = Telecentric(32, 10);
  IntegratorOptions o;
  o.spp = 4;
  o.bounces = 1;
  o.seed = 11;
  ThreadPool pool(2);
  const std::vector<Light> lights = Ring(8);
  const RenderedImages all = RenderDirect(rig.scene, cam, lights, Metal(), o, pool);
  ASSERT_EQ(all.images.size(), 8u);
  for (size_t k = 0; k < lights.size(); ++k) {
    const RenderedImages one = RenderDirect(rig.scene, cam, {lights[k]}, Metal(), o, pool);
    EXPECT_TRUE(SameBytes(all.images[k], one.images[0])) << "light " << k;
    EXPECT_GT(cv::sum(one.images[0])[1], 0.0) << k;
  }
}

TEST(IntegratorTest, SameImagesOnOneAndTwoThreads) {
  Rig rig({Sphere(3.0f, 64, 32), Plate(10, 0, -3)});
  const Camera cam = Telecentric(32, 10);
  IntegratorOptions o;
  o.spp = 6;  // a 2 × 3 grid
  o.bounces = 2;
  ThreadPool one(1), two(2);
  const RenderedImages a = RenderDirect(rig.scene, cam, Ring(3), Metal(), o, one);
  const RenderedImages b = RenderDirect(rig.scene, cam, Ring(3), Metal(), o, two);
  for (size_t k = 0; k < 3; ++k) EXPECT_TRUE(SameBytes(a.images[k], b.images[k])) << k;
  o.seed = 1;
  const RenderedImages c = RenderDirect(rig.scene, cam, Ring(3), Metal(), o, two);
  EXPECT_FALSE(SameBytes(a.images[0], c.images[0]));  // the seed matters
}

TEST(IntegratorTest, BouncesAddLightInsideAConcavity) {
  // A V-groove: two plates facing each other at 90°; light from straight up.
  geometry::TriangleMesh left = Plate(4), right = Plate(4);
  geometry::Placement pl, pr;
  pl.rotation_deg = {0, 45, 0};
  pl.translation_mm = {-1.414, 0, 0};
  pr.rotation_deg = {0, -45, 0};
  pr.translation_mm = {1.414, 0, 0};
  geometry::ApplyPlacement(left, pl);
  geometry::ApplyPlacement(right, pr);
  Rig rig({left, right});
  const Camera cam = Telecentric(16, 4);
  IntegratorOptions o;
  o.spp = 16;
  ThreadPool pool(2);
  const std::vector<Light> light = {Directional(Vec3f::UnitZ(), 1.0f)};
  const double direct =
      cv::sum(RenderDirect(rig.scene, cam, light, Lambert(0.8f), o, pool).images[0])[1];
  o.bounces = 2;
  const double indirect =
      cv::sum(RenderDirect(rig.scene, cam, light, Lambert(0.8f), o, pool).images[0])[1];
  EXPECT_GT(indirect, direct * 1.1);
}

TEST(IntegratorTest, RejectsBadOptions) {
  IntegratorOptions o;
  o.spp = 0;
  EXPECT_THROW(o.Check(), Error);
  o.spp = 1;
  o.bounces = -1;
  EXPECT_THROW(o.Check(), Error);
  Rig rig({Plate(10)});
  ThreadPool pool(1);
  EXPECT_THROW(
      RenderDirect(rig.scene, Telecentric(4, 4), {}, Lambert(1), IntegratorOptions{}, pool), Error);
}

}  // namespace
}  // namespace flawforge::render
