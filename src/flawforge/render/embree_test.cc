#include "flawforge/render/embree.h"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include "flawforge/util/error.h"
#include "flawforge/util/rng.h"

namespace flawforge::render {
namespace {

using Eigen::Vector3f;

geometry::TriangleMesh OneTriangle(float z = 0.0f) {
  geometry::TriangleMesh m;
  m.positions = {Vector3f(0, 0, z), Vector3f(1, 0, z), Vector3f(0, 1, z)};
  m.triangles = {{0, 1, 2}};
  return m;
}

Ray MakeRay(Vector3f o, Vector3f d, float t_far = std::numeric_limits<float>::infinity()) {
  Ray r;
  r.origin = o;
  r.direction = d.normalized();
  r.t_far = t_far;
  return r;
}

TEST(EmbreeTest, HitMatchesAnalyticAnswer) {
  Device device(DeviceOptions{.threads = 1});
  Scene scene(device);
  scene.AddMesh(OneTriangle());
  scene.Commit();
  const Hit hit = scene.Intersect(MakeRay({0.25f, 0.5f, 5.0f}, {0, 0, -1}));
  ASSERT_TRUE(hit.valid);
  EXPECT_EQ(hit.triangle, 0u);
  EXPECT_EQ(hit.mesh_id, 0u);
  EXPECT_NEAR(hit.t, 5.0f, 1e-5f);
  // (1 - u - v) a + u b + v c = (0.25, 0.5): u = 0.25, v = 0.5.
  EXPECT_NEAR(hit.u, 0.25f, 1e-6f);
  EXPECT_NEAR(hit.v, 0.5f, 1e-6f);
  EXPECT_NEAR((hit.geometric_normal - Vector3f::UnitZ()).norm(), 0.0f, 1e-6f);

  // An oblique ray: t = distance to the plane / cos.
  const Vector3f d = Vector3f(1, 0, -1).normalized();
  const Hit oblique = scene.Intersect(MakeRay({-0.8f, 0.2f, 1.0f}, d));
  ASSERT_TRUE(oblique.valid);
  EXPECT_NEAR(oblique.t, std::sqrt(2.0f), 1e-5f);
  EXPECT_NEAR(oblique.u, 0.2f, 1e-5f);
  EXPECT_NEAR(oblique.v, 0.2f, 1e-5f);

  // From below the normal still points out of the material (+z).
  const Hit below = scene.Intersect(MakeRay({0.2f, 0.2f, -3.0f}, {0, 0, 1}));
  ASSERT_TRUE(below.valid);
  EXPECT_NEAR(below.t, 3.0f, 1e-5f);
  EXPECT_GT(below.geometric_normal.z(), 0.999f);

  EXPECT_FALSE(scene.Intersect(MakeRay({0.8f, 0.8f, 5.0f}, {0, 0, -1})).valid);
  EXPECT_FALSE(scene.Intersect(MakeRay({0.2f, 0.2f, 5.0f}, {0, 0, 1})).valid);
  // The interval is honoured.
  EXPECT_FALSE(scene.Intersect(MakeRay({0.2f, 0.2f, 5.0f}, {0, 0, -1}, 4.9f)).valid);
}

TEST(EmbreeTest, ClosestOfTwoMeshesAndOcclusion) {
  Device device(DeviceOptions{.threads = 2});
  Scene scene(device);
  EXPECT_EQ(scene.AddMesh(OneTriangle(0.0f)), 0u);
  EXPECT_EQ(scene.AddMesh(OneTriangle(2.0f)), 1u);
  scene.Commit();
  const Hit hit = scene.Intersect(MakeRay({0.1f, 0.1f, 10.0f}, {0, 0, -1}));
  ASSERT_TRUE(hit.valid);
  EXPECT_EQ(hit.mesh_id, 1u);
  EXPECT_NEAR(hit.t, 8.0f, 1e-5f);
  EXPECT_TRUE(scene.Occluded(MakeRay({0.1f, 0.1f, 10.0f}, {0, 0, -1})));
  EXPECT_FALSE(scene.Occluded(MakeRay({0.1f, 0.1f, 10.0f}, {0, 0, -1}, 7.5f)));
  EXPECT_FALSE(scene.Occluded(MakeRay({0.9f, 0.9f, 10.0f}, {0, 0, -1})));
  EXPECT_EQ(scene.num_meshes(), 2u);
  EXPECT_FLOAT_EQ(scene.bounds().hi.z(), 2.0f);
}

TEST(EmbreeTest, StreamMatchesSingleRays) {
  Device device(DeviceOptions{.threads = 1});
  Scene scene(device);
  scene.AddMesh(OneTriangle());
  scene.Commit();
  Rng rng(3, 0, Stream::kUser);
  std::vector<Ray> rays;
  for (int i = 0; i < 257; ++i) {
    rays.push_back(MakeRay({static_cast<float>(rng.Uniform(-0.5, 1.5)),
                            static_cast<float>(rng.Uniform(-0.5, 1.5)), 3.0f},
                           {static_cast<float>(rng.Uniform(-0.2, 0.2)),
                            static_cast<float>(rng.Uniform(-0.2, 0.2)), -1.0f}));
  }
  std::vector<Hit> hits;
  scene.IntersectMany(rays, &hits);
  ASSERT_EQ(hits.size(), rays.size());
  int num_hits = 0;
  for (size_t i = 0; i < rays.size(); ++i) {
    const Hit one = scene.Intersect(rays[i]);
    ASSERT_EQ(one.valid, hits[i].valid) << i;
    if (!one.valid) continue;
    ++num_hits;
    EXPECT_EQ(one.t, hits[i].t);
    EXPECT_EQ(one.u, hits[i].u);
    EXPECT_EQ(one.v, hits[i].v);
  }
  EXPECT_GT(num_hits, 30);
  EXPECT_LT(num_hits, 257);
}

// The shading tangent is ∂p/∂u of the UVs, world x without (or with degenerate) UVs.
TEST(EmbreeTest, TangentIsDpDuOfTheUvs) {
  Device device(DeviceOptions{.threads = 1});
  Scene scene(device);
  geometry::TriangleMesh wide = OneTriangle();
  wide.positions[1] = Vector3f(2, 0, 0);  // u runs 0..1 over 2 mm of x
  wide.uvs = {Eigen::Vector2f(0, 0), Eigen::Vector2f(1, 0), Eigen::Vector2f(0, 1)};
  geometry::TriangleMesh turned = OneTriangle();
  turned.uvs = {Eigen::Vector2f(0, 0), Eigen::Vector2f(0, 1), Eigen::Vector2f(1, 0)};
  geometry::TriangleMesh degenerate = OneTriangle();
  degenerate.uvs.assign(3, Eigen::Vector2f(0.5f, 0.5f));
  const uint32_t a = scene.AddMesh(wide), b = scene.AddMesh(turned);
  const uint32_t c = scene.AddMesh(degenerate), d = scene.AddMesh(OneTriangle(1.0f));
  scene.Commit();
  EXPECT_NEAR((scene.tangent(a, 0) - Vector3f(2, 0, 0)).norm(), 0.0f, 1e-6f);
  EXPECT_NEAR((scene.tangent(b, 0) - Vector3f(0, 1, 0)).norm(), 0.0f, 1e-6f);
  EXPECT_EQ(scene.tangent(c, 0), Vector3f::UnitX());
  EXPECT_EQ(scene.tangent(d, 0), Vector3f::UnitX());
}

TEST(EmbreeTest, BadMeshesAreErrors) {
  Device device(DeviceOptions{.threads = 1});
  {
    Scene scene(device);
    EXPECT_THROW(scene.AddMesh(geometry::TriangleMesh{}), Error);
  }
  {
    Scene scene(device);
    geometry::TriangleMesh m = OneTriangle();
    m.positions[1].x() = std::numeric_limits<float>::quiet_NaN();
    EXPECT_THROW(scene.AddMesh(m, "blade.stl"), Error);
  }
  {
    Scene scene(device);
    geometry::TriangleMesh m = OneTriangle();
    m.triangles[0][2] = 7;
    try {
      scene.AddMesh(m, "blade.stl");
      FAIL() << "no error";
    } catch (const Error& e) {
      EXPECT_EQ(e.where(), "blade.stl");
    }
  }
  EXPECT_THROW(Device(DeviceOptions{.threads = -1}), Error);
}

// The packet queries answer as the single-ray ones, lane by lane, for 8 and
// 16 lanes, with inactive lanes neither traced nor reported.
template <int kN>
void CheckPacketsMatchSingleRays() {
  Device device(DeviceOptions{.threads = 1});
  Scene scene(device);
  scene.AddMesh(OneTriangle());
  scene.AddMesh(OneTriangle(0.5f));
  scene.Commit();
  Rng rng(3, 0, Stream::kUser);
  for (int pass = 0; pass < 50; ++pass) {
    RayPacket<kN> packet, shadows;
    Ray rays[kN];
    for (int i = 0; i < kN; ++i) {
      const Vector3f o(static_cast<float>(rng.Uniform(-0.2, 1.0)),
                       static_cast<float>(rng.Uniform(-0.2, 1.0)), 2.0f);
      const Vector3f d(static_cast<float>(rng.Uniform(-0.3, 0.3)),
                       static_cast<float>(rng.Uniform(-0.3, 0.3)), -1.0f);
      // Some shadow rays end before the lower triangle.
      rays[i] = MakeRay(o, d, rng.Bernoulli(0.3) ? 1.7f : std::numeric_limits<float>::infinity());
      packet.Set(i, rays[i]);
      shadows.Set(i, rays[i]);
      if (i % 5 == 3) packet.valid[i] = shadows.valid[i] = 0;
    }
    Hit hits[kN];
    bool occluded[kN];
    scene.IntersectPacket(&packet, hits, /*coherent=*/true);
    scene.OccludedPacket(&shadows, occluded, /*coherent=*/false);
    for (int i = 0; i < kN; ++i) {
      if (i % 5 == 3) {
        EXPECT_FALSE(hits[i].valid);
        EXPECT_FALSE(occluded[i]);
        continue;
      }
      const Hit want = scene.Intersect(rays[i]);
      ASSERT_EQ(hits[i].valid, want.valid) << "lane " << i;
      if (want.valid) {
        EXPECT_EQ(hits[i].mesh_id, want.mesh_id);
        EXPECT_EQ(hits[i].triangle, want.triangle);
        EXPECT_NEAR(hits[i].t, want.t, 1e-5f);
        EXPECT_NEAR(hits[i].u, want.u, 1e-5f);
        EXPECT_NEAR(hits[i].v, want.v, 1e-5f);
      }
      EXPECT_EQ(occluded[i], scene.Occluded(rays[i])) << "lane " << i;
    }
  }
}

TEST(EmbreeTest, PacketsMatchSingleRays) {
  CheckPacketsMatchSingleRays<8>();
  CheckPacketsMatchSingleRays<16>();
}

}  // namespace
}  // namespace flawforge::render
