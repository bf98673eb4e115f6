// Golden images: three tiny canonical scenes rendered and compared against
// 8-bit sRGB PNGs in tests/data/golden/.
//
// Regenerate after an intended change of the renderer's output with
//   FF_UPDATE_GOLDEN=1 FF_SOURCE_DIR=$PWD build/tests/golden_test
// (run from the repository root), look at the new PNGs, and commit them with
// the change that explains them.
//
// Tolerance. The renderer is deterministic (counter-based RNG, fixed draw
// order), so on one build the images are bit-identical. What differs between
// compilers, CPUs and Embree versions is float rounding: FMA contraction,
// libm (pow, sin, acos) and Embree's SIMD traversal move values by ~1e-6,
// i.e. far below one 8-bit code, except where a ray grazes an edge (the
// silhouette of the sphere, a shadow or texture seam, the dent's rim) and
// the last bit decides hit or miss. Hence: every pixel within kCodeTolerance
// codes (2 of 255: quantisation of the golden itself is ±0.5, the rest is
// rounding headroom), except at most kOutlierFraction of the pixels (0.5%,
// ≈ 20 of 4096: the grazing pixels), which must still be within
// kOutlierCodes. A real regression (a wrong Fresnel, a flipped normal map, a
// shifted light) moves hundreds of pixels by far more.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <string>

#include "flawforge/image/io.h"
#include "flawforge/recipe/dict.h"
#include "flawforge/render/render_testing.h"
#include "flawforge/render/scene.h"
#include "flawforge/testing/test_util.h"
#include "flawforge/util/thread_pool.h"

namespace flawforge::render {
namespace {

namespace fs = std::filesystem;

constexpr int kCodeTolerance = 2;
constexpr double kOutlierFraction = 0.005;
constexpr int kOutlierCodes = 64;

using testing::Sphere;

// Renders the recipe `yaml` (light 0, linear BGR).
cv::Mat RenderRecipe(const std::string& yaml) {
  const SceneOptions o = ParseScene(recipe::Dict::Parse(yaml, "golden.yaml"));
  const BuiltScene b = BuildScene(o);
  ThreadPool pool(2);
  return RenderDirect(*b.scene, *b.camera, b.lights, o.material, MakeIntegratorOptions(o), pool,
                      &b.textures)
      .images[0];
}

// Lambertian sphere (albedo 0.7) under a directional light from the upper left.
cv::Mat LambertSphere() {
  Device device(DeviceOptions{.threads = 1});
  Scene scene(device);
  scene.AddMesh(Sphere(5.0f, 128, 64));
  scene.Commit();
  CameraOptions c;
  c.type = "orthographic";
  c.width_px = 64;
  c.height_px = 64;
  c.field_of_view_mm = 12;
  c.position_mm = {0, 0, 50};
  const Camera camera(c);
  Light l;
  l.kind = LightKind::kDirectional;
  l.direction = Vec3f(-0.5f, 0.5f, 1.0f).normalized();
  l.power = Rgb::Constant(2.5f);
  Material m;
  m.type = MaterialType::kLambert;
  m.base_color = Rgb::Constant(0.7f);
  IntegratorOptions io;
  io.spp = 4;
  ThreadPool pool(2);
  return RenderDirect(scene, camera, {l}, m, io, pool).images[0];
}

constexpr char kSceneTail[] =
    "camera: {type: orthographic, field_of_view_mm: 10, position_mm: [0, 0, 50]}\n"
    "render: {width: 64, height: 64, spp: 4, threads: 2}\n"
    "sensor: {enabled: false}\n";

// An 8 mm Principled metal plate (seen whole, on black) with a 200 µm dent
// under a directional light at 45°.
cv::Mat DentedMetalPlate() {
  return RenderRecipe(std::string("version: 1\nseed: 11\n") +  // seed 11: the dent lies inside
                      "part: {type: plate, width_mm: 8, height_mm: 8, edge_length_mm: 1}\n"
                      "defects:\n  - {type: dent, depth_um: 200, radius_mm: 2}\n"
                      "refine: {max_edge_um: 150}\n"
                      "material: {type: principled, base_color: [0.9, 0.85, 0.8], metallic: 1, "
                      "roughness: 0.45}\n"
                      "lights:\n  - {type: directional, azimuth_deg: 30, elevation_deg: 45, "
                      "irradiance: 5}\n" +
                      kSceneTail);
}

// Metal plate textured with the test PBR set (UV mapping, two repeats).
cv::Mat TexturedPlate() {
  const std::string pbr = (flawforge::testing::SourceDir() / "tests/data/pbr/").string();
  return RenderRecipe(std::string("version: 1\n") +
                      "part: {type: plate, width_mm: 12, height_mm: 12, edge_length_mm: 2}\n"
                      "material: {type: principled, metallic: 1, roughness: 0.4, textures: "
                      "{base_color: " +
                      pbr + "metal_albedo.png, roughness: " + pbr +
                      "metal_roughness.png, metallic: " + pbr +
                      "metal_metallic.png, normal: " + pbr + "metal_normal.png, uv_scale: 2}}\n" +
                      "lights:\n  - {type: directional, azimuth_deg: -60, elevation_deg: 50, "
                      "irradiance: 4}\n" +
                      kSceneTail);
}

// 8-bit sRGB of a linear image.
cv::Mat ToSrgb8(const cv::Mat& linear) {
  return image::ToFixed(linear, 8, image::ColorSpace::kSrgb);
}

void CompareOrUpdate(const std::string& name, const cv::Mat& linear) {
  ASSERT_FALSE(linear.empty());
  const cv::Mat actual = ToSrgb8(linear);
  // Not black: a golden of nothing would pass for every broken renderer.
  double max_code = 0;
  cv::minMaxLoc(actual.reshape(1), nullptr, &max_code);
  ASSERT_GT(max_code, 64.0) << name << " is (nearly) black";
  const fs::path golden = flawforge::testing::SourceDir() / "tests/data/golden" / (name + ".png");
  const char* update = std::getenv("FF_UPDATE_GOLDEN");
  if (update != nullptr && std::string(update) == "1") {
    fs::create_directories(golden.parent_path());
    image::Write(golden.string(), actual);
    std::printf("updated %s\n", golden.string().c_str());
    return;
  }
  ASSERT_TRUE(fs::exists(golden)) << golden << " is missing; run with FF_UPDATE_GOLDEN=1";
  const cv::Mat expected = image::Read(golden.string());
  ASSERT_EQ(expected.size(), actual.size()) << name;
  ASSERT_EQ(expected.type(), actual.type()) << name;
  cv::Mat diff;
  cv::absdiff(actual, expected, diff);
  // The largest channel difference of each pixel.
  cv::Mat per_pixel;
  cv::reduce(diff.reshape(1, actual.rows * actual.cols), per_pixel, 1, cv::REDUCE_MAX);
  const int outliers = cv::countNonZero(per_pixel > kCodeTolerance);
  double worst = 0;
  cv::minMaxLoc(per_pixel, nullptr, &worst);
  EXPECT_LE(outliers, static_cast<int>(kOutlierFraction * actual.total()))
      << name << ": " << outliers << " pixels differ by more than " << kCodeTolerance
      << " codes (worst " << worst << ")";
  EXPECT_LE(worst, kOutlierCodes) << name;
}

TEST(GoldenTest, LambertSphereUnderADirectionalLight) {
  CompareOrUpdate("lambert_sphere", LambertSphere());
}

TEST(GoldenTest, DentedMetalPlateUnderA45DegreeLight) {
  CompareOrUpdate("dented_metal_plate", DentedMetalPlate());
}

TEST(GoldenTest, TexturedPlate) { CompareOrUpdate("textured_plate", TexturedPlate()); }

}  // namespace
}  // namespace flawforge::render
