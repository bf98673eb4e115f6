// Material files: write → read gives the same material; scene recipes include
// them with `material: {file: ...}`; bad files are errors naming where.
#include "flawforge/render/material_io.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <opencv2/imgcodecs.hpp>
#include <string>

#include "flawforge/recipe/dict.h"
#include "flawforge/render/scene.h"
#include "flawforge/testing/test_util.h"
#include "flawforge/util/error.h"

namespace flawforge::render {
namespace {

namespace fs = std::filesystem;
using flawforge::testing::ErrorOf;

void WriteText(const fs::path& path, const std::string& text) {
  std::ofstream f(path);
  f << text;
}

TEST(MaterialIo, PrincipledRoundTripsExactly) {
  const flawforge::testing::ScratchDir dir;
  Material m;
  m.type = MaterialType::kPrincipled;
  m.base_color = Rgb(0.123456789f, 0.5f, 1.0f / 3.0f);
  m.metallic = 0.7071068f;
  m.roughness = 0.31f;
  m.anisotropic = 0.2f;
  m.specular_ior_level = 0.45f;
  m.coat_weight = 0.1f;
  const std::string path = (dir / "m.yaml").string();
  WriteMaterialFile(path, m, TextureOptions{}, "fitted by a test\nloss 0.01");
  const MaterialFile back = LoadMaterialFile(path);
  EXPECT_EQ(back.material.type, MaterialType::kPrincipled);
  EXPECT_EQ(back.material.base_color[0], m.base_color[0]);
  EXPECT_EQ(back.material.base_color[2], m.base_color[2]);
  EXPECT_EQ(back.material.metallic, m.metallic);
  EXPECT_EQ(back.material.roughness, m.roughness);
  EXPECT_EQ(back.material.anisotropic, m.anisotropic);
  EXPECT_EQ(back.material.specular_ior_level, m.specular_ior_level);
  EXPECT_EQ(back.material.coat_weight, m.coat_weight);
  EXPECT_TRUE(back.textures.base_color.empty());
  std::ifstream f(path);
  std::string first;
  std::getline(f, first);
  EXPECT_EQ(first, "# fitted by a test");
}

TEST(MaterialIo, ConductorAndLambertRoundTrip) {
  const flawforge::testing::ScratchDir dir;
  Material c;
  c.type = MaterialType::kConductor;
  c.conductor_use_ior = true;
  c.conductor_eta = Rgb(0.2f, 0.9f, 1.1f);
  c.conductor_k = Rgb(3.9f, 2.4f, 2.2f);
  c.roughness = 0.2f;
  WriteMaterialFile((dir / "c.yaml").string(), c, TextureOptions{}, "");
  const Material cb = LoadMaterialFile((dir / "c.yaml").string()).material;
  EXPECT_EQ(cb.type, MaterialType::kConductor);
  EXPECT_TRUE(cb.conductor_use_ior);
  EXPECT_EQ(cb.conductor_k[1], c.conductor_k[1]);
  EXPECT_EQ(cb.roughness, c.roughness);

  Material l;
  l.type = MaterialType::kLambert;
  l.base_color = Rgb(0.25f, 0.5f, 0.75f);
  WriteMaterialFile((dir / "l.yaml").string(), l, TextureOptions{}, "");
  const Material lb = LoadMaterialFile((dir / "l.yaml").string()).material;
  EXPECT_EQ(lb.type, MaterialType::kLambert);
  EXPECT_EQ(lb.base_color[2], 0.75f);
}

TEST(MaterialIo, TexturePathsAreWrittenRelativeToTheFile) {
  const flawforge::testing::ScratchDir dir;
  fs::create_directories(dir / "maps");
  fs::create_directories(dir / "out");
  const cv::Mat grey(4, 4, CV_8UC1, cv::Scalar(128));
  ASSERT_TRUE(cv::imwrite((dir / "maps" / "rough.png").string(), grey));
  TextureOptions t;
  t.roughness = (dir / "maps" / "rough.png").string();
  t.mapping = TextureMapping::kTriplanar;
  t.scale_mm = 5.0f;
  const std::string path = (dir / "out" / "m.yaml").string();
  WriteMaterialFile(path, Material{}, t, "");
  std::ifstream f(path);
  const std::string text((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
  EXPECT_NE(text.find("\"../maps/rough.png\""), std::string::npos) << text;
  const MaterialFile back = LoadMaterialFile(path);
  EXPECT_EQ(fs::weakly_canonical(back.textures.roughness),
            fs::weakly_canonical(dir / "maps" / "rough.png"));
  EXPECT_EQ(back.textures.mapping, TextureMapping::kTriplanar);
  EXPECT_EQ(back.textures.scale_mm, 5.0f);
}

TEST(MaterialIo, SceneIncludesAMaterialFile) {
  const flawforge::testing::ScratchDir dir;
  fs::create_directories(dir / "materials");
  WriteText(dir / "materials" / "steel.yaml",
            "version: 1\nmaterial: {type: principled, metallic: 1, roughness: 0.42}\n");
  const std::string scene =
      "version: 1\n"
      "part: {type: plate, width_mm: 4, height_mm: 4, edge_length_mm: 1}\n"
      "material: {file: materials/steel.yaml}\n"
      "camera: {type: orthographic, width_px: 8, height_px: 8, field_of_view_mm: 4,"
      " position_mm: [0, 0, 50]}\n"
      "lights:\n  - {type: directional, direction: [0, 0, 1], irradiance: 1}\n";
  WriteText(dir / "scene.yaml", scene);
  const SceneOptions o = LoadScene((dir / "scene.yaml").string());
  EXPECT_EQ(o.material.type, MaterialType::kPrincipled);
  EXPECT_EQ(o.material.metallic, 1.0f);
  EXPECT_EQ(o.material.roughness, 0.42f);

  // A key beside 'file' is an error at the scene's line.
  std::string extra = scene;
  extra.replace(extra.find("{file: materials/steel.yaml}"), 28,
                "{file: materials/steel.yaml, roughness: 0.1}");
  WriteText(dir / "extra.yaml", extra);
  const std::string e1 = ErrorOf([&] { LoadScene((dir / "extra.yaml").string()); });
  EXPECT_NE(e1.find("roughness"), std::string::npos) << e1;
  EXPECT_NE(e1.find("extra.yaml:3"), std::string::npos) << e1;

  // A missing file names the scene's key and the path.
  std::string missing = scene;
  missing.replace(missing.find("steel.yaml"), 10, "nothere.yaml");
  WriteText(dir / "missing.yaml", missing);
  const std::string e2 = ErrorOf([&] { LoadScene((dir / "missing.yaml").string()); });
  EXPECT_NE(e2.find("nothere.yaml"), std::string::npos) << e2;
  EXPECT_NE(e2.find("missing.yaml:3"), std::string::npos) << e2;
}

TEST(MaterialIo, BadFilesAreErrors) {
  const flawforge::testing::ScratchDir dir;
  WriteText(dir / "v2.yaml", "version: 2\nmaterial: {type: lambert}\n");
  EXPECT_NE(ErrorOf([&] { LoadMaterialFile((dir / "v2.yaml").string()); }).find("version"),
            std::string::npos);
  WriteText(dir / "none.yaml", "version: 1\n");
  EXPECT_NE(ErrorOf([&] { LoadMaterialFile((dir / "none.yaml").string()); }).find("material"),
            std::string::npos);
  WriteText(dir / "typo.yaml", "version: 1\nmaterial: {type: principled, rougness: 0.3}\n");
  EXPECT_NE(ErrorOf([&] { LoadMaterialFile((dir / "typo.yaml").string()); }).find("rougness"),
            std::string::npos);
  WriteText(dir / "range.yaml", "version: 1\nmaterial: {type: principled, metallic: 2}\n");
  EXPECT_NE(ErrorOf([&] { LoadMaterialFile((dir / "range.yaml").string()); }).find("metallic"),
            std::string::npos);
  WriteText(dir / "nested.yaml", "version: 1\nmaterial: {file: typo.yaml}\n");
  EXPECT_NE(ErrorOf([&] { LoadMaterialFile((dir / "nested.yaml").string()); }).find("include"),
            std::string::npos);
  EXPECT_NE(ErrorOf([&] { LoadMaterialFile((dir / "absent.yaml").string()); }).find("not found"),
            std::string::npos);
}

}  // namespace
}  // namespace flawforge::render
