// Scene recipes end to end: textures from the recipe, and bad input (issue
// item 6) giving a flawforge::Error that says what and where, never a crash
// or a black image.
#include "flawforge/render/scene.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <string>

#include "flawforge/image/io.h"
#include "flawforge/render/aov.h"
#include "flawforge/testing/test_util.h"
#include "flawforge/util/error.h"
#include "flawforge/util/thread_pool.h"

namespace flawforge::render {
namespace {

namespace fs = std::filesystem;

void WriteText(const fs::path& path, const std::string& text) {
  std::ofstream f(path);
  f << text;
}

// A scene recipe around `part` and `material` (YAML flow mappings).
std::string Recipe(const std::string& part, const std::string& material = "{type: lambert}",
                   const std::string& camera_pose = "position_mm: [0, 0, 50]") {
  return "version: 1\n"
         "part: " +
         part +
         "\n"
         "material: " +
         material +
         "\n"
         "camera: {type: orthographic, width_px: 16, height_px: 16, field_of_view_mm: 8, " +
         camera_pose +
         "}\n"
         "lights:\n"
         "  - {type: directional, direction: [0, 0, 1], irradiance: 1}\n"
         "render: {spp: 1, threads: 1}\n"
         "sensor: {enabled: false}\n";
}

// Loads, builds and runs the geometry pass and the render of a recipe written
// to `dir`; returns the error text ("" when it renders), and the green sum of
// the image in `*sum`.
std::string RunRecipe(const flawforge::testing::ScratchDir& dir, const std::string& recipe,
                      double* sum = nullptr) {
  const fs::path file = dir / "scene.yaml";
  WriteText(file, recipe);
  try {
    const SceneOptions o = LoadScene(file.string());
    const BuiltScene b = BuildScene(o);
    ThreadPool pool(1);
    RenderAov(*b.scene, *b.camera, pool);
    const RenderedImages r = RenderDirect(*b.scene, *b.camera, b.lights, o.material,
                                          MakeIntegratorOptions(o), pool, &b.textures);
    if (sum != nullptr) *sum = cv::sum(r.images[0])[1];
  } catch (const Error& e) {
    return e.Format();
  }
  return "";
}

bool Has(const std::string& text, const std::string& part) {
  return text.find(part) != std::string::npos;
}

// A unit square of two triangles in z = 0, as OBJ, plus `extra` lines.
std::string SquareObj(const std::string& extra = "") {
  return "v -5 -5 0\nv 5 -5 0\nv 5 5 0\nv -5 5 0\nf 1 2 3\nf 1 3 4\n" + extra;
}

TEST(SceneTest, RendersAPlateFromAMeshFile) {
  flawforge::testing::ScratchDir dir;
  WriteText(dir / "square.obj", SquareObj());
  double sum = 0;
  EXPECT_EQ(RunRecipe(dir, Recipe("{type: mesh, path: square.obj}"), &sum), "");
  EXPECT_GT(sum, 0.0);
}

TEST(SceneTest, EmptyMeshIsAnError) {
  flawforge::testing::ScratchDir dir;
  WriteText(dir / "points.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\n");
  const std::string e = RunRecipe(dir, Recipe("{type: mesh, path: points.obj}"));
  EXPECT_TRUE(Has(e, "points.obj")) << e;
  EXPECT_TRUE(Has(e, "empty") || Has(e, "no mesh") || Has(e, "cannot read")) << e;
}

TEST(SceneTest, NonManifoldMeshIsAnErrorUnlessAllowed) {
  flawforge::testing::ScratchDir dir;
  // A third triangle on the edge 1-3 of the square: a fin.
  WriteText(dir / "fin.obj", SquareObj("v 0 0 5\nf 1 3 5\n"));
  const std::string e = RunRecipe(dir, Recipe("{type: mesh, path: fin.obj}"));
  EXPECT_TRUE(Has(e, "non-manifold")) << e;
  EXPECT_TRUE(Has(e, "allow_non_manifold")) << e;
  EXPECT_EQ(RunRecipe(dir, Recipe("{type: mesh, path: fin.obj, allow_non_manifold: true}")), "");
}

TEST(SceneTest, DegenerateTrianglesAreDroppedOnImportAndAllDegenerateIsAnError) {
  flawforge::testing::ScratchDir dir;
  // A zero-area (collinear) triangle besides the square: dropped by the reader.
  WriteText(dir / "sliver.obj", SquareObj("v 0 -5 0\nf 1 5 2\n"));
  double sum = 0;
  EXPECT_EQ(RunRecipe(dir, Recipe("{type: mesh, path: sliver.obj}"), &sum), "");
  EXPECT_GT(sum, 0.0);
  // Nothing but degenerate triangles: nothing left to render.
  WriteText(dir / "flat.obj", "v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n");
  const std::string e = RunRecipe(dir, Recipe("{type: mesh, path: flat.obj}"));
  EXPECT_TRUE(Has(e, "flat.obj")) << e;
  EXPECT_FALSE(e.empty());
}

TEST(SceneTest, TooManyTrianglesNamesTheLimit) {
  flawforge::testing::ScratchDir dir;
  WriteText(dir / "square.obj", SquareObj());
  const std::string e = RunRecipe(dir, Recipe("{type: mesh, path: square.obj, max_triangles: 1}"));
  EXPECT_TRUE(Has(e, "2 triangles")) << e;
  EXPECT_TRUE(Has(e, "max_triangles = 1")) << e;
}

TEST(SceneTest, NanVerticesAreAnError) {
  flawforge::testing::ScratchDir dir;
  WriteText(dir / "nan.ply",
            "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
            "property float z\nelement face 1\nproperty list uchar int vertex_indices\n"
            "end_header\n0 0 0\n1 0 0\nnan 1 0\n3 0 1 2\n");
  const std::string e = RunRecipe(dir, Recipe("{type: mesh, path: nan.ply}"));
  EXPECT_TRUE(Has(e, "nan.ply")) << e;
  EXPECT_FALSE(e.empty());
}

TEST(SceneTest, UnknownUnitsAreAnError) {
  flawforge::testing::ScratchDir dir;
  WriteText(dir / "square.obj", SquareObj());
  const std::string e = RunRecipe(dir, Recipe("{type: mesh, path: square.obj, units: furlong}"));
  EXPECT_TRUE(Has(e, "furlong")) << e;
  EXPECT_TRUE(Has(e, "scene.yaml:")) << e;
  EXPECT_TRUE(Has(e, "mm")) << e;
}

TEST(SceneTest, CameraThatSeesNothingIsAnError) {
  flawforge::testing::ScratchDir dir;
  const std::string e = RunRecipe(
      dir, Recipe("{type: plate, width_mm: 4, height_mm: 4, edge_length_mm: 1}", "{type: lambert}",
                  "position_mm: [100, 0, 50], look_at_mm: [100, 0, 0]"));
  EXPECT_TRUE(Has(e, "sees nothing")) << e;
}

// Copies the test PBR set next to a recipe so that relative paths resolve.
void CopyPbrSet(const flawforge::testing::ScratchDir& dir) {
  fs::create_directories(dir / "maps");
  for (const char* name :
       {"metal_albedo.png", "metal_roughness.png", "metal_metallic.png", "metal_normal.png"}) {
    fs::copy_file(flawforge::testing::SourceDir() / "tests/data/pbr" / name, dir / "maps" / name);
  }
}

TEST(SceneTest, TexturesFromTheRecipeChangeTheRender) {
  flawforge::testing::ScratchDir dir;
  CopyPbrSet(dir);
  const std::string plate = "{type: plate, width_mm: 10, height_mm: 10, edge_length_mm: 1}";
  const std::string constant = "{type: principled, metallic: 1, roughness: 0.4}";
  double plain = 0, textured = 0, triplanar = 0;
  ASSERT_EQ(RunRecipe(dir, Recipe(plate, constant), &plain), "");
  ASSERT_EQ(RunRecipe(dir,
                      Recipe(plate,
                             "{type: principled, metallic: 1, roughness: 0.4, textures: "
                             "{base_color: maps/metal_albedo.png, roughness: "
                             "maps/metal_roughness.png, metallic: maps/metal_metallic.png, "
                             "normal: maps/metal_normal.png, normal_convention: opengl}}"),
                      &textured),
            "");
  ASSERT_EQ(RunRecipe(dir,
                      Recipe(plate,
                             "{type: principled, metallic: 1, roughness: 0.4, textures: "
                             "{base_color: maps/metal_albedo.png, mapping: triplanar, "
                             "scale_mm: 10}}"),
                      &triplanar),
            "");
  EXPECT_GT(plain, 0.0);
  EXPECT_GT(std::abs(textured - plain), 0.01 * plain);
  EXPECT_GT(std::abs(triplanar - plain), 0.01 * plain);
}

TEST(SceneTest, BadTexturesAreErrorsAtTheirKey) {
  flawforge::testing::ScratchDir dir;
  CopyPbrSet(dir);
  const std::string plate = "{type: plate, width_mm: 10, height_mm: 10, edge_length_mm: 1}";
  const std::string missing = RunRecipe(
      dir, Recipe(plate, "{type: principled, textures: {normal: maps/missing_normal.png}}"));
  EXPECT_TRUE(Has(missing, "material.textures.normal")) << missing;
  EXPECT_TRUE(Has(missing, "missing_normal.png")) << missing;
  EXPECT_TRUE(Has(missing, "scene.yaml:3")) << missing;
  // A grey (one-channel) image as the normal map.
  image::Write((dir / "maps/grey.png").string(), cv::Mat(4, 4, CV_8UC1, cv::Scalar(128)));
  const std::string grey =
      RunRecipe(dir, Recipe(plate, "{type: principled, textures: {normal: maps/grey.png}}"));
  EXPECT_TRUE(Has(grey, "three channels")) << grey;
  // A key of the other mapping, and an unknown convention.
  EXPECT_TRUE(Has(RunRecipe(dir, Recipe(plate,
                                        "{type: principled, textures: {base_color: "
                                        "maps/metal_albedo.png, scale_mm: 5}}")),
                  "scale_mm"));
  EXPECT_TRUE(Has(RunRecipe(dir, Recipe(plate,
                                        "{type: principled, textures: {normal: "
                                        "maps/metal_normal.png, normal_convention: "
                                        "vulkan}}")),
                  "directx"));
}

}  // namespace
}  // namespace flawforge::render
