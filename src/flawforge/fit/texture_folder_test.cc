#include "flawforge/fit/texture_folder.h"

#include <gtest/gtest.h>

#include <string>
#include <vector>

#include "flawforge/image/io.h"
#include "flawforge/render/material_io.h"
#include "flawforge/testing/cli_runner.h"
#include "flawforge/testing/test_util.h"
#include "flawforge/util/error.h"
#include "flawforge/util/file.h"

namespace flawforge::fit {
namespace {

// Writes an 8 x 8 map: RGB for colour and normal maps, grey otherwise.
void WriteMap(const fs::path& path, bool rgb) {
  fs::create_directories(path.parent_path());
  cv::Mat m = rgb ? cv::Mat(8, 8, CV_8UC3, cv::Scalar(200, 128, 128))
                  : cv::Mat(8, 8, CV_8U, cv::Scalar(100));
  image::Write(path.string(), m);
}

bool AnyContains(const std::vector<std::string>& lines, const std::string& what) {
  for (const auto& l : lines) {
    if (l.find(what) != std::string::npos) return true;
  }
  return false;
}

std::string Name(const std::string& path) { return fs::path(path).filename().string(); }

TEST(TextureFolder, AmbientCgNamesPickTheOpenGlNormalMapAndWarnAboutTheRest) {
  testing::ScratchDir dir;
  const fs::path set = dir / "Metal012_1K-PNG";
  WriteMap(set / "Metal012_1K-PNG_Color.png", true);
  WriteMap(set / "Metal012_1K-PNG_Roughness.png", false);
  WriteMap(set / "Metal012_1K-PNG_Metalness.png", false);
  WriteMap(set / "Metal012_1K-PNG_NormalGL.png", true);
  WriteMap(set / "Metal012_1K-PNG_NormalDX.png", true);
  WriteMap(set / "Metal012_1K-PNG_Displacement.png", false);
  WriteMap(set / "Metal012.png", true);  // the preview image
  WriteFileAtomic(set / "Metal012.usdc", "not an image");
  TextureMaterialOptions o;
  o.folder = set.string();
  const TextureFolder f = FindTextureFolder(o);
  EXPECT_EQ(Name(f.textures.base_color), "Metal012_1K-PNG_Color.png");
  EXPECT_EQ(Name(f.textures.roughness), "Metal012_1K-PNG_Roughness.png");
  EXPECT_EQ(Name(f.textures.metallic), "Metal012_1K-PNG_Metalness.png");
  EXPECT_EQ(Name(f.textures.normal), "Metal012_1K-PNG_NormalGL.png");
  EXPECT_EQ(f.textures.normal_convention, render::NormalMapConvention::kOpenGl);
  EXPECT_EQ(f.normal_convention_source, "name");
  EXPECT_TRUE(AnyContains(f.warnings, "Metal012_1K-PNG_Displacement.png"));
  EXPECT_TRUE(AnyContains(f.warnings, "Metal012_1K-PNG_NormalDX.png"));
  EXPECT_TRUE(AnyContains(f.warnings, "Metal012.png"));
  EXPECT_EQ(f.warnings.size(), 3u);

  // Asking for DirectX takes the other normal map.
  o.normal_convention = "directx";
  const TextureFolder dx = FindTextureFolder(o);
  EXPECT_EQ(Name(dx.textures.normal), "Metal012_1K-PNG_NormalDX.png");
  EXPECT_EQ(dx.textures.normal_convention, render::NormalMapConvention::kDirectX);
}

TEST(TextureFolder, PolyHavenNamesUseTheLastMapWord) {
  testing::ScratchDir dir;
  // The set's own name contains "metal": the map word is the last one.
  WriteMap(dir / "metal_plate_diff_1k.png", true);
  WriteMap(dir / "metal_plate_rough_1k.png", false);
  WriteMap(dir / "metal_plate_metal_1k.png", false);
  WriteMap(dir / "metal_plate_nor_dx_1k.png", true);
  WriteMap(dir / "metal_plate_disp_1k.png", false);
  TextureMaterialOptions o;
  o.folder = dir.path().string();
  const TextureFolder f = FindTextureFolder(o);
  EXPECT_EQ(Name(f.textures.base_color), "metal_plate_diff_1k.png");
  EXPECT_EQ(Name(f.textures.roughness), "metal_plate_rough_1k.png");
  EXPECT_EQ(Name(f.textures.metallic), "metal_plate_metal_1k.png");
  EXPECT_EQ(Name(f.textures.normal), "metal_plate_nor_dx_1k.png");
  EXPECT_EQ(f.textures.normal_convention, render::NormalMapConvention::kDirectX);
  ASSERT_EQ(f.warnings.size(), 1u);
  EXPECT_TRUE(AnyContains(f.warnings, "metal_plate_disp_1k.png"));
  // The name says DirectX: a contradicting option is an error.
  o.normal_convention = "opengl";
  EXPECT_THROW(FindTextureFolder(o), Error);
}

TEST(TextureFolder, GenericNamesAssumeOpenGlAndWriteARelativeMaterialFile) {
  testing::ScratchDir dir;
  WriteMap(dir / "maps" / "albedo.png", true);
  WriteMap(dir / "maps" / "roughness.png", false);
  WriteMap(dir / "maps" / "metallic.png", false);
  WriteMap(dir / "maps" / "normal.png", true);
  WriteMap(dir / "maps" / "displacement.png", false);
  TextureMaterialOptions o;
  o.folder = (dir / "maps").string();
  o.mapping = "triplanar";
  o.scale_mm = 25.0f;
  const fs::path out = dir / "materials" / "metal.yaml";
  const TextureFolder f = WriteTextureMaterial(o, out.string());
  EXPECT_EQ(f.normal_convention_source, "assumed");
  EXPECT_TRUE(AnyContains(f.notes, "OpenGL"));
  EXPECT_TRUE(AnyContains(f.warnings, "displacement.png"));
  // The keys (not the provenance comment) hold only relative paths.
  const std::string text = ReadFile(out);
  const std::string keys = text.substr(text.find("version:"));
  EXPECT_EQ(keys.find(dir.path().string()), std::string::npos) << text;
  EXPECT_NE(text.find("../maps/albedo.png"), std::string::npos) << text;
  const render::MaterialFile m = render::LoadMaterialFile(out.string());
  EXPECT_EQ(m.material.type, render::MaterialType::kPrincipled);
  EXPECT_EQ(fs::canonical(m.textures.base_color), fs::canonical(dir / "maps" / "albedo.png"));
  EXPECT_EQ(fs::canonical(m.textures.normal), fs::canonical(dir / "maps" / "normal.png"));
  EXPECT_EQ(m.textures.mapping, render::TextureMapping::kTriplanar);
  EXPECT_FLOAT_EQ(m.textures.scale_mm, 25.0f);
  EXPECT_EQ(m.textures.normal_convention, render::NormalMapConvention::kOpenGl);

  // A lambert material uses only the colour and normal maps.
  o.type = "lambert";
  const TextureFolder lambert = FindTextureFolder(o);
  EXPECT_TRUE(lambert.textures.roughness.empty());
  EXPECT_TRUE(lambert.textures.metallic.empty());
  EXPECT_TRUE(AnyContains(lambert.warnings, "roughness.png"));
}

TEST(TextureFolder, TwoCandidatesOrNoMapAreErrors) {
  testing::ScratchDir dir;
  WriteMap(dir / "a" / "Rust_Color.png", true);
  WriteMap(dir / "a" / "albedo.jpg", true);
  WriteMap(dir / "a" / "Rust_Roughness.png", false);
  TextureMaterialOptions o;
  o.folder = (dir / "a").string();
  try {
    FindTextureFolder(o);
    FAIL() << "expected an ambiguity error";
  } catch (const Error& e) {
    EXPECT_NE(e.what_text().find("Rust_Color.png"), std::string::npos) << e.Format();
    EXPECT_NE(e.what_text().find("albedo.jpg"), std::string::npos) << e.Format();
    EXPECT_NE(e.what_text().find("base_color"), std::string::npos) << e.Format();
  }
  WriteMap(dir / "b" / "preview.png", true);
  WriteMap(dir / "b" / "height.png", false);
  o.folder = (dir / "b").string();
  EXPECT_THROW(FindTextureFolder(o), Error);
  o.folder = (dir / "missing").string();
  EXPECT_THROW(FindTextureFolder(o), Error);
  o.folder = (dir / "a").string();
  o.type = "plastic";
  EXPECT_THROW(FindTextureFolder(o), Error);
}

TEST(TextureFolder, CommandWritesTheMaterialAndRejectsAFlagOfTheOtherMapping) {
  testing::ScratchDir dir;
  WriteMap(dir / "set" / "Tiles_2K_Color.png", true);
  WriteMap(dir / "set" / "Tiles_2K_Roughness.png", false);
  const std::string out = (dir / "tiles.yaml").string();
  testing::CliResult r = testing::RunCli(
      {"texture-material", (dir / "set").string(), "-o", out, "--uv-scale", "4"}, dir.path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const render::MaterialFile m = render::LoadMaterialFile(out);
  EXPECT_FLOAT_EQ(m.textures.uv_scale, 4.0f);
  EXPECT_TRUE(m.textures.normal.empty());
  r = testing::RunCli({"texture-material", (dir / "set").string(), "-o",
                       (dir / "other.yaml").string(), "--scale-mm", "5"},
                      dir.path());
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("triplanar"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(dir / "other.yaml"));
}

}  // namespace
}  // namespace flawforge::fit
