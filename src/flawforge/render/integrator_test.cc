#include "flawforge/render/integrator.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstring>

#include "flawforge/geometry/parts.h"
#include "flawforge/image/io.h"
#include "flawforge/recipe/dict.h"
#include "flawforge/render/render_testing.h"
#include "flawforge/render/scene.h"
#include "flawforge/render/texture.h"
#include "flawforge/testing/test_util.h"
#include "flawforge/util/error.h"
#include "flawforge/util/rng.h"

namespace flawforge::render {
namespace {

using testing::Sphere;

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

// A plate with a dent deep enough (1.5 mm over a 1.5 mm radius) to shadow
// itself under low lights: most shadow rays start off the plate's top face
// and escape, those in the dent are traced and some are occluded.
std::string DeepDent(const std::string& material, const std::string& lights, int spp) {
  std::string yaml = R"(version: 1
seed: 7
part: {type: plate, width_mm: 8, height_mm: 8, edge_length_mm: 0.5}
defects: [{type: dent, depth_um: 1500, radius_mm: 1.5}]
refine: {max_edge_um: 100, margin_mm: 0.1}
camera: {type: orthographic, field_of_view_mm: 6, position_mm: [0, 0, 100],
         look_at_mm: [0, 0, 0], up: [0, 1, 0]}
render: {width: 61, height: 48, bounces: 0, spp: )";
  return yaml + std::to_string(spp) + "}\nmaterial: " + material + "\nlights: " + lights + "\n";
}

TEST(IntegratorTest, EscapingShadowRaysChangeNoPixel) {
  const std::string metal =
      "{type: principled, base_color: [0.9, 0.9, 0.9], metallic: 1.0, "
      "roughness: 0.35}";
  const std::string ring = "[{type: ring, count: 4, elevation_deg: 30, irradiance: 1.0}]";
  const std::string point = "[{type: point, position_mm: [20, 5, 12], intensity: 500}]";
  // The SIMD path (1 spp), its sums (2 spp), the general path (Lambert; a point light).
  const struct {
    std::string material, lights;
    int spp;
  } cases[] = {{metal, ring, 1}, {metal, ring, 2}, {"{type: lambert}", ring, 1}, {metal, point, 1}};
  ThreadPool pool(2);
  for (const auto& c : cases) {
    SCOPED_TRACE(c.material + " " + c.lights + " spp " + std::to_string(c.spp));
    const SceneOptions o =
        ParseScene(recipe::Dict::Parse(DeepDent(c.material, c.lights, c.spp), "deep.yaml"));
    const BuiltScene b = BuildScene(o);
    IntegratorOptions io = MakeIntegratorOptions(o);
    const RenderedImages on = RenderDirect(*b.scene, *b.camera, b.lights, o.material, io, pool);
    io.escape_test = false;
    const RenderedImages off = RenderDirect(*b.scene, *b.camera, b.lights, o.material, io, pool);
    ASSERT_EQ(on.images.size(), off.images.size());
    EXPECT_EQ(on.shadow_rays, off.shadow_rays);
    EXPECT_EQ(off.shadow_rays_escaped, 0);
    EXPECT_GT(on.shadow_rays_escaped, on.shadow_rays / 2);
    EXPECT_LT(on.shadow_rays_escaped, on.shadow_rays);
    int shadowed = 0;
    for (size_t k = 0; k < on.images.size(); ++k) {
      EXPECT_TRUE(SameBytes(on.images[k], off.images[k])) << "light " << k;
      shadowed += cv::countNonZero(on.images[k].reshape(1) == 0.0f);
    }
    EXPECT_GT(shadowed, 0);  // some traced rays are occluded
  }
}

TEST(IntegratorTest, SimdWidthsGiveTheSameBits) {
  // Baseline x86-64, AVX2 and AVX-512 kernels, as far as this CPU runs them
  // (each is only ever picked where the CPU runs it).
  const std::string metal =
      "{type: principled, base_color: [0.9, 0.6, 0.3], metallic: 1.0, roughness: 0.35}";
  const std::string brushed =
      "{type: principled, base_color: [0.9, 0.9, 0.9], metallic: 1.0, "
      "roughness: 0.2, anisotropic: 0.7}";
  const std::string ring = "[{type: ring, count: 3, elevation_deg: 30, irradiance: 1.0}]";
  ThreadPool pool(2);
  int compared = 0;
  for (const auto& [material, spp] : {std::pair{metal, 1}, {metal, 3}, {brushed, 1}}) {
    SCOPED_TRACE(material + " spp " + std::to_string(spp));
    const SceneOptions o = ParseScene(recipe::Dict::Parse(DeepDent(material, ring, spp), "x.yaml"));
    const BuiltScene b = BuildScene(o);
    IntegratorOptions io = MakeIntegratorOptions(o);
    io.max_simd = SimdWidth::kBaseline;
    const RenderedImages base = RenderDirect(*b.scene, *b.camera, b.lights, o.material, io, pool);
    for (const SimdWidth w : {SimdWidth::kAvx2, SimdWidth::kAvx512}) {
      if (w > CpuSimdWidth()) continue;
      io.max_simd = w;
      const RenderedImages r = RenderDirect(*b.scene, *b.camera, b.lights, o.material, io, pool);
      for (size_t k = 0; k < base.images.size(); ++k) {
        EXPECT_TRUE(SameBytes(base.images[k], r.images[k]))
            << "width " << static_cast<int>(w) << " light " << k;
      }
      ++compared;
    }
  }
  if (compared == 0) GTEST_SKIP() << "this CPU runs the baseline kernels only";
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

// ------------------------------------------------------------------ MIS ----

Material NearMirror(float roughness) {
  Material m;
  m.type = MaterialType::kConductor;
  m.roughness = roughness;
  m.conductor_f0 = Rgb::Constant(0.9f);
  return m;
}

// A square rect light of half edge `half_mm` at height `z_mm`, facing down.
Light RectAbove(float z_mm, float half_mm, float radiance) {
  Light l;
  l.kind = LightKind::kRect;
  l.position = Vec3f(0, 0, z_mm);
  l.direction = -Vec3f::UnitZ();
  l.edge_u = Vec3f(half_mm, 0, 0);
  l.edge_v = Vec3f(0, half_mm, 0);
  l.power = Rgb::Constant(radiance);
  return l;
}

Light Dome(float radiance, DomeSampling sampling) {
  Light l;
  l.kind = LightKind::kDome;
  l.power = Rgb::Constant(radiance);
  l.dome_sampling = sampling;
  return l;
}

// Mean and standard deviation of the green channel.
void MeanStd(const cv::Mat& img, double* mean, double* stddev) {
  cv::Scalar m, s;
  cv::meanStdDev(img, m, s);
  *mean = m[1];
  *stddev = s[1];
}

TEST(IntegratorTest, MisConvergesOnANearMirrorUnderARectLight) {
  // A roughness-0.05 metal plate (α = 0.0025) seen straight down under an
  // 8 × 8 mm light 20 mm above it: every pixel's mirror direction hits the
  // light well inside its edge, so every pixel's true value is the same,
  // L · (directional albedo of the lobe) ≈ f0 · L.
  Rig rig({Plate(20)});
  const Camera cam = Telecentric(16, 4);
  const Light light = RectAbove(20.0f, 4.0f, 1.0f);
  const Material metal = NearMirror(0.05f);
  ThreadPool pool(2);
  IntegratorOptions o;
  o.spp = 4;
  double mis_mean = 0, mis_std = 0;
  const cv::Mat mis = RenderDirect(rig.scene, cam, {light}, metal, o, pool).images[0];
  MeanStd(mis, &mis_mean, &mis_std);
  double mis_max = 0;
  cv::minMaxLoc(mis.reshape(1), nullptr, &mis_max);
  o.spp = 256;
  o.seed = 99;
  double ref_mean = 0, ref_std = 0;
  MeanStd(RenderDirect(rig.scene, cam, {light}, metal, o, pool).images[0], &ref_mean, &ref_std);
  EXPECT_NEAR(ref_mean, 0.9, 0.02);  // single-scattering GGX loses < 1% at this α
  // At 4 spp the power heuristic leaves a bounded noise (light samples that
  // land where both densities are similar), ~8% here, and no fireflies.
  EXPECT_NEAR(mis_mean, ref_mean, 0.02 * ref_mean);
  EXPECT_LT(mis_std, 0.12 * ref_mean);
  EXPECT_LT(mis_max, 1.5 * ref_mean);
  EXPECT_LT(ref_std, 0.02 * ref_mean);

  // Light sampling alone, same points and sample count: f · cos · L / pdf.
  const Bsdf bsdf = MakeBsdf(metal);
  const Frame frame = Frame::FromZ(Vec3f::UnitZ());
  const Vec3f wo = Vec3f::UnitZ();
  std::vector<float> light_only;
  for (int i = 0; i < 16 * 16; ++i) {
    const Vec3f p(-2.0f + 4.0f * ((i % 16) + 0.5f) / 16, -2.0f + 4.0f * ((i / 16) + 0.5f) / 16,
                  0.0f);
    Rng rng(7, static_cast<uint64_t>(i), 1);
    double sum = 0;
    for (int s = 0; s < 4; ++s) {
      const Vec2f u(rng.UniformF(), rng.UniformF());
      const LightSample ls = light.SampleLi(p, Vec3f::UnitZ(), u);
      if (!(ls.pdf > 0)) continue;
      const Vec3f wi = frame.ToLocal(ls.wi);
      sum += bsdf.Eval(wo, wi)[1] * wi.z() * ls.radiance[1] / ls.pdf;
    }
    light_only.push_back(static_cast<float>(sum / 4));
  }
  cv::Scalar m, sd;
  cv::meanStdDev(cv::Mat(light_only), m, sd);
  std::printf(
      "4 spp: MIS mean %.4f std %.4f max %.4f; light sampling alone mean %.4f std %.4f; "
      "256-spp reference %.4f\n",
      mis_mean, mis_std, mis_max, m[0], sd[0], ref_mean);
  EXPECT_GT(sd[0], 5.0 * mis_std);
}

TEST(IntegratorTest, NearMirrorUnderADomeReflectsF0) {
  Rig rig({Plate(20)});
  const Camera cam = Telecentric(8, 4);
  ThreadPool pool(2);
  IntegratorOptions o;
  o.spp = 4;
  for (const float roughness : {0.0f, 0.05f}) {
    double mean = 0, stddev = 0;
    MeanStd(RenderDirect(rig.scene, cam, {Dome(1.0f, DomeSampling::kCosine)}, NearMirror(roughness),
                         o, pool)
                .images[0],
            &mean, &stddev);
    EXPECT_NEAR(mean, 0.9, 0.02) << "roughness " << roughness;
    EXPECT_LT(stddev, 0.02) << "roughness " << roughness;
  }
}

TEST(IntegratorTest, WhiteFurnaceUnderADomeStaysOne) {
  Rig rig({Plate(20)});
  const Camera cam = Telecentric(8, 4);
  ThreadPool pool(2);
  IntegratorOptions o;
  o.spp = 64;
  for (const DomeSampling sampling : {DomeSampling::kCosine, DomeSampling::kUniformSphere}) {
    double mean = 0, stddev = 0;
    MeanStd(RenderDirect(rig.scene, cam, {Dome(1.0f, sampling)}, Lambert(1.0f), o, pool).images[0],
            &mean, &stddev);
    EXPECT_NEAR(mean, 1.0, 0.01);
  }
}

TEST(IntegratorTest, DeltaLightsAreUnchangedByAreaLightsInTheRig) {
  Rig rig({Plate(20)});
  const Camera cam = Telecentric(8, 4);
  ThreadPool pool(2);
  IntegratorOptions o;
  o.spp = 4;
  const std::vector<Light> rig_lights = {Directional(Vec3f(1, 0, 1), 1.0f),
                                         RectAbove(20.0f, 4.0f, 1.0f),
                                         Dome(0.5f, DomeSampling::kCosine)};
  const RenderedImages all = RenderDirect(rig.scene, cam, rig_lights, NearMirror(0.3f), o, pool);
  for (size_t k = 0; k < rig_lights.size(); ++k) {
    const RenderedImages one =
        RenderDirect(rig.scene, cam, {rig_lights[k]}, NearMirror(0.3f), o, pool);
    EXPECT_TRUE(SameBytes(all.images[k], one.images[0])) << "light " << k;
  }
}

// --------------------------------------------------------------- textures ----

// A texture set of one EXR map (linear), written to `dir`.
TextureSet OneMap(const flawforge::testing::ScratchDir& dir, const std::string& field,
                  const cv::Mat& bgr,
                  NormalMapConvention convention = NormalMapConvention::kOpenGl) {
  const std::string file = (dir / (field + ".exr")).string();
  image::Write(file, bgr);
  TextureOptions o;
  if (field == "base_color") o.base_color = file;
  if (field == "roughness") o.roughness = file;
  if (field == "normal") o.normal = file;
  o.normal_convention = convention;
  return TextureSet::Load(o);
}

TEST(IntegratorTest, BaseColorMapChangesTheHalfItCovers) {
  // The plate's UVs run with x and y (u = 0 at x = -5), so the map's left
  // half (albedo 0.2) covers x < 0 and the right half (0.8) x > 0.
  Rig rig({Plate(10)});
  const Camera cam = Telecentric(16, 10);
  ThreadPool pool(1);
  IntegratorOptions o;
  o.spp = 1;
  const std::vector<Light> light = {Directional(Vec3f::UnitZ(), kPi)};
  flawforge::testing::ScratchDir dir;
  cv::Mat map(4, 4, CV_32FC3, cv::Scalar::all(0.8));
  map(cv::Rect(0, 0, 2, 4)).setTo(cv::Scalar::all(0.2));
  const TextureSet tex = OneMap(dir, "base_color", map);
  const cv::Mat img = RenderDirect(rig.scene, cam, light, Lambert(0.5f), o, pool, &tex).images[0];
  const cv::Mat flat = RenderDirect(rig.scene, cam, light, Lambert(0.5f), o, pool).images[0];
  // E = π on a facing Lambertian: the image is the albedo. Away from the
  // bilinear seams (at x = 0 and at the wrap, x = ±5) the map holds exactly.
  for (int row = 2; row < 14; ++row) {
    EXPECT_NEAR(img.at<cv::Vec3f>(row, 4)[1], 0.2f, 1e-4f);
    EXPECT_NEAR(img.at<cv::Vec3f>(row, 11)[1], 0.8f, 1e-4f);
    EXPECT_NEAR(flat.at<cv::Vec3f>(row, 4)[1], 0.5f, 1e-4f);
  }
}

TEST(IntegratorTest, FlatNormalMapEqualsNoNormalMap) {
  Rig rig({Sphere(5, 128, 64)});
  const Camera cam = Telecentric(16, 12);
  ThreadPool pool(1);
  IntegratorOptions o;
  o.spp = 4;
  const std::vector<Light> light = {Directional(Vec3f(0.3f, 0.5f, 1.0f), 1.0f)};
  flawforge::testing::ScratchDir dir;
  // Stored (0.5, 0.5, 1) is n = (0, 0, 1); BGR on disk.
  const TextureSet flat_map =
      OneMap(dir, "normal", cv::Mat(4, 4, CV_32FC3, cv::Scalar(1, 0.5, 0.5)));
  const cv::Mat a =
      RenderDirect(rig.scene, cam, light, NearMirror(0.4f), o, pool, &flat_map).images[0];
  const cv::Mat b = RenderDirect(rig.scene, cam, light, NearMirror(0.4f), o, pool).images[0];
  EXPECT_GT(cv::norm(b, cv::NORM_L1), 1.0);
  EXPECT_LT(cv::norm(a, b, cv::NORM_INF), 1e-4);
}

TEST(IntegratorTest, DirectXNormalMapFlipsTheYGradient) {
  // A map tilted toward +y (OpenGL), a Lambertian plate lit from +y at 45°:
  // OpenGL tilts the normal toward the light, DirectX away from it.
  Rig rig({Plate(10)});
  const Camera cam = Telecentric(8, 6);
  ThreadPool pool(1);
  IntegratorOptions o;
  o.spp = 1;
  const Vec3f l = Vec3f(0, 1, 1).normalized();
  const std::vector<Light> light = {Directional(l, kPi)};
  const Vec3f n = Vec3f(0.0f, 0.3f, 1.0f).normalized();
  const cv::Mat stored(4, 4, CV_32FC3,
                       cv::Scalar((n.z() + 1) / 2, (n.y() + 1) / 2, (n.x() + 1) / 2));
  flawforge::testing::ScratchDir dir;
  const TextureSet gl = OneMap(dir, "normal", stored, NormalMapConvention::kOpenGl);
  const TextureSet dx = OneMap(dir, "normal", stored, NormalMapConvention::kDirectX);
  const float v_gl = RenderDirect(rig.scene, cam, light, Lambert(1.0f), o, pool, &gl)
                         .images[0]
                         .at<cv::Vec3f>(4, 4)[1];
  const float v_dx = RenderDirect(rig.scene, cam, light, Lambert(1.0f), o, pool, &dx)
                         .images[0]
                         .at<cv::Vec3f>(4, 4)[1];
  // E = π: the value is n · l.
  EXPECT_NEAR(v_gl, n.dot(l), 1e-4f);
  EXPECT_NEAR(v_dx, Vec3f(n.x(), -n.y(), n.z()).dot(l), 1e-4f);
  EXPECT_GT(v_gl, l.z() + 0.1f);
  EXPECT_LT(v_dx, l.z() - 0.1f);
}

TEST(IntegratorTest, RoughnessMapBlursTheHighlight) {
  // A metal plate under a small rect light: a rough map spreads the
  // highlight, so fewer pixels reach half the peak than with the constant.
  Rig rig({Plate(20)});
  const Camera cam = Telecentric(16, 16);
  ThreadPool pool(1);
  IntegratorOptions o;
  o.spp = 16;
  const std::vector<Light> light = {RectAbove(20.0f, 2.0f, 1.0f)};
  flawforge::testing::ScratchDir dir;
  const TextureSet rough = OneMap(dir, "roughness", cv::Mat(2, 2, CV_32FC3, cv::Scalar::all(0.6)));
  const cv::Mat sharp = RenderDirect(rig.scene, cam, light, NearMirror(0.1f), o, pool).images[0];
  const cv::Mat blurred =
      RenderDirect(rig.scene, cam, light, NearMirror(0.1f), o, pool, &rough).images[0];
  double sharp_max = 0, blurred_max = 0;
  cv::minMaxLoc(sharp.reshape(1), nullptr, &sharp_max);
  cv::minMaxLoc(blurred.reshape(1), nullptr, &blurred_max);
  EXPECT_GT(sharp_max, 2.0 * blurred_max);
  // The rough plate still returns light at the image corners, the sharp one hardly.
  EXPECT_GT(blurred.at<cv::Vec3f>(0, 0)[1], 2.0f * sharp.at<cv::Vec3f>(0, 0)[1]);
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
