#include "flawforge/render/texture.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <opencv2/core.hpp>

#include "flawforge/image/io.h"
#include "flawforge/recipe/dict.h"
#include "flawforge/testing/test_util.h"
#include "flawforge/util/error.h"

namespace flawforge::render {
namespace {

std::string Data(const std::string& name) {
  return (flawforge::testing::SourceDir() / "tests/data/pbr" / name).string();
}

TEST(TextureTest, BilinearLookupWrapsAndUsesBottomLeftOrigin) {
  // 2×2 grey image: rows top to bottom [0, 1], [2, 3].
  cv::Mat m(2, 2, CV_32FC1);
  m.at<float>(0, 0) = 0;
  m.at<float>(0, 1) = 1;
  m.at<float>(1, 0) = 2;
  m.at<float>(1, 1) = 3;
  const Texture t(m);
  // Texel centres: (u, v) = (0.25, 0.75) is the top-left texel.
  EXPECT_FLOAT_EQ(t.LookupFloat(Vec2f(0.25f, 0.75f)), 0.0f);
  EXPECT_FLOAT_EQ(t.LookupFloat(Vec2f(0.75f, 0.25f)), 3.0f);
  EXPECT_FLOAT_EQ(t.LookupFloat(Vec2f(0.5f, 0.5f)), 1.5f);
  // Wrap: u = 0 lies halfway between the last and first columns.
  EXPECT_FLOAT_EQ(t.LookupFloat(Vec2f(0.0f, 0.75f)), 0.5f);
  EXPECT_FLOAT_EQ(t.LookupFloat(Vec2f(1.25f, -0.25f)), t.LookupFloat(Vec2f(0.25f, 0.75f)));
}

TEST(TextureTest, LoadsThePbrSetAndDecodesAlbedoFromSrgb) {
  TextureOptions o;
  o.base_color = Data("metal_albedo.png");
  o.roughness = Data("metal_roughness.png");
  o.metallic = Data("metal_metallic.png");
  o.normal = Data("metal_normal.png");
  const TextureSet set = TextureSet::Load(o);
  SurfacePoint p;
  p.uv = Vec2f(0.3f, 0.6f);
  const ShadingOverrides s = set.Lookup(p);
  ASSERT_TRUE(s.has_base_color && s.has_roughness && s.has_metallic);
  EXPECT_TRUE((s.base_color >= 0).all() && (s.base_color <= 1).all());
  EXPECT_GE(s.roughness, 0.0f);
  EXPECT_LE(s.roughness, 1.0f);
  // The albedo lookup at a texel centre equals the sRGB-decoded texel.
  const cv::Mat raw = image::Read(o.base_color);  // 8-bit BGR
  const int col = 38, row = 51;                   // u = (col + .5)/128, v = 1 - (row + .5)/128
  SurfacePoint q;
  q.uv = Vec2f((col + 0.5f) / 128.0f, 1.0f - (row + 0.5f) / 128.0f);
  const cv::Vec3b bgr = raw.at<cv::Vec3b>(row, col);
  const Rgb a = set.Lookup(q).base_color;
  EXPECT_NEAR(a[0], image::SrgbToLinear(bgr[2] / 255.0f), 1e-4f);
  EXPECT_NEAR(a[2], image::SrgbToLinear(bgr[0] / 255.0f), 1e-4f);
  // The normal map tilts the frame, but only moderately, and keeps it orthonormal.
  double mean_cos = 0.0;
  for (int i = 0; i < 100; ++i) {
    SurfacePoint r;
    r.uv = Vec2f(0.01f * i, 0.37f);
    const Frame f = set.PerturbFrame(r);
    EXPECT_NEAR(f.z.norm(), 1.0f, 1e-5f);
    EXPECT_NEAR(f.x.dot(f.z), 0.0f, 1e-5f);
    EXPECT_GT(f.z.z(), 0.0f);
    mean_cos += f.z.z() / 100.0;
  }
  EXPECT_GT(mean_cos, 0.8);
  EXPECT_LT(mean_cos, 1.0);
}

TEST(TextureTest, MissingTextureNamesThePath) {
  TextureOptions o;
  o.roughness = "/nonexistent/rough.png";
  try {
    TextureSet::Load(o);
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_NE(e.Format().find("/nonexistent/rough.png"), std::string::npos) << e.Format();
  }
  // An unreadable file (not an image) also names its path.
  o.roughness = Data("SOURCE.md");
  try {
    TextureSet::Load(o);
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_NE(e.Format().find("SOURCE.md"), std::string::npos) << e.Format();
  }
}

TEST(TextureTest, NormalMapConventionsFlipGreen) {
  const Frame base = Frame::FromZ(Vec3f(0, 0, 1));
  const Vec3f n = Vec3f(0.3f, 0.4f, 1.0f).normalized();
  const Frame gl = PerturbFrame(base, n);
  EXPECT_NEAR((gl.z - n).norm(), 0.0f, 1e-5f);
  // Through a TextureSet: DirectX flips y.
  flawforge::testing::ScratchDir dir;
  cv::Mat img(4, 4, CV_32FC3);
  img.setTo(cv::Scalar((n.z() + 1) / 2, (n.y() + 1) / 2, (n.x() + 1) / 2));  // BGR on disk
  const std::string file = (dir / "normal.exr").string();
  image::Write(file, img);
  TextureOptions o;
  o.normal = file;
  SurfacePoint p;
  p.frame = base;
  const Frame f_gl = TextureSet::Load(o).PerturbFrame(p);
  o.normal_convention = NormalMapConvention::kDirectX;
  const Frame f_dx = TextureSet::Load(o).PerturbFrame(p);
  EXPECT_NEAR(f_gl.z.y(), n.y(), 1e-4f);
  EXPECT_NEAR(f_dx.z.y(), -n.y(), 1e-4f);
  EXPECT_NEAR(f_dx.z.x(), n.x(), 1e-4f);
  o.normal_strength = 0.0f;
  EXPECT_NEAR(TextureSet::Load(o).PerturbFrame(p).z.z(), 1.0f, 1e-6f);
}

TEST(TextureTest, TriplanarPicksTheFacingPlane) {
  // A horizontal gradient along the image's u axis.
  cv::Mat m(1, 8, CV_32FC1);
  for (int i = 0; i < 8; ++i) m.at<float>(0, i) = static_cast<float>(i);
  flawforge::testing::ScratchDir dir;
  const std::string file = (dir / "ramp.exr").string();
  image::Write(file, m);
  TextureOptions o;
  o.roughness = file;
  o.mapping = TextureMapping::kTriplanar;
  o.scale_mm = 10.0f;  // one repeat per 10 mm
  const TextureSet set = TextureSet::Load(o);
  SurfacePoint p;
  p.frame = Frame::FromZ(Vec3f(0, 0, 1));  // facing +z: u = x
  p.position = Vec3f(3.125f, 7.0f, 0.0f);  // u = 0.3125: texel 2 centre
  EXPECT_NEAR(set.Lookup(p).roughness, 2.0f, 1e-4f);
  p.frame = Frame::FromZ(Vec3f(1, 0, 0));  // facing +x: u = y
  p.position = Vec3f(0.0f, 5.625f, 2.0f);  // u = 0.5625: texel 4 centre
  EXPECT_NEAR(set.Lookup(p).roughness, 4.0f, 1e-4f);
}

TEST(TextureTest, ParsesOptionsAndRejectsBadValues) {
  const recipe::Dict d =
      recipe::Dict::Parse("base_color: metal_albedo.png\nnormal: " + Data("metal_normal.png") +
                              "\nnormal_convention: directx\nmapping: triplanar\nscale_mm: 2\n",
                          "m.yaml");
  const TextureOptions o = ParseTextureOptions(d, Data(""));
  d.ReportUnused();
  auto normal = [](const std::string& p) {
    return std::filesystem::path(p).lexically_normal().string();
  };
  EXPECT_EQ(normal(o.base_color), normal(Data("metal_albedo.png")));
  EXPECT_EQ(normal(o.normal), normal(Data("metal_normal.png")));
  EXPECT_EQ(o.normal_convention, NormalMapConvention::kDirectX);
  EXPECT_EQ(o.mapping, TextureMapping::kTriplanar);
  EXPECT_FLOAT_EQ(o.scale_mm, 2.0f);
  EXPECT_THROW(
      ParseTextureOptions(recipe::Dict::Parse("mapping: triplanar\nscale_mm: -1\n", "m.yaml")),
      Error);
  EXPECT_THROW(ParseTextureOptions(recipe::Dict::Parse("uv_scale: 0\n", "m.yaml")), Error);
  EXPECT_THROW(ParseTextureOptions(recipe::Dict::Parse("mapping: cubic\n", "m.yaml")), Error);
  // A key of the other mapping is an unused-key error.
  const recipe::Dict uv = recipe::Dict::Parse("scale_mm: 3\n", "m.yaml");
  ParseTextureOptions(uv);
  EXPECT_THROW(uv.ReportUnused(), Error);
}

// The error a `textures:` mapping with `yaml` gives, formatted ("" if none).
std::string TexturesError(const std::string& yaml) {
  try {
    const recipe::Dict root = recipe::Dict::Parse(yaml, "scene.yaml");
    ParseTextureOptions(root.Child("material").Child("textures"), Data(""));
  } catch (const Error& e) {
    return e.Format();
  }
  return "";
}

TEST(TextureTest, InvalidMapsNameTheFieldTheLineAndThePath) {
  flawforge::testing::ScratchDir dir;
  const std::string missing =
      TexturesError("material:\n  textures:\n    roughness: no_such_map.png\n");
  EXPECT_NE(missing.find("material.textures.roughness"), std::string::npos) << missing;
  EXPECT_NE(missing.find("scene.yaml:3"), std::string::npos) << missing;
  EXPECT_NE(missing.find("no_such_map.png"), std::string::npos) << missing;
  EXPECT_NE(missing.find("does not exist"), std::string::npos) << missing;

  // A grey image as a normal map.
  const std::string grey = (dir / "grey.png").string();
  image::Write(grey, cv::Mat(4, 4, CV_8UC1, cv::Scalar(128)));
  const std::string bad_normal = TexturesError("material: {textures: {normal: " + grey + "}}\n");
  EXPECT_NE(bad_normal.find("material.textures.normal"), std::string::npos) << bad_normal;
  EXPECT_NE(bad_normal.find("three channels"), std::string::npos) << bad_normal;
  EXPECT_NE(bad_normal.find("grey.png"), std::string::npos) << bad_normal;

  // A packed (coloured) map as roughness.
  const std::string packed = (dir / "orm.png").string();
  image::Write(packed, cv::Mat(4, 4, CV_8UC3, cv::Scalar(10, 128, 250)));
  const std::string bad_rough = TexturesError("material: {textures: {metallic: " + packed + "}}\n");
  EXPECT_NE(bad_rough.find("material.textures.metallic"), std::string::npos) << bad_rough;
  EXPECT_NE(bad_rough.find("channels that differ"), std::string::npos) << bad_rough;

  // NaN texels.
  const std::string nan_file = (dir / "nan.exr").string();
  cv::Mat nan_img(4, 4, CV_32FC1, cv::Scalar(0.5));
  nan_img.at<float>(1, 2) = std::numeric_limits<float>::quiet_NaN();
  image::Write(nan_file, nan_img);
  const std::string bad_nan =
      TexturesError("material: {textures: {roughness: " + nan_file + "}}\n");
  EXPECT_NE(bad_nan.find("NaN"), std::string::npos) << bad_nan;

  // Not an image.
  const std::string not_image = TexturesError("material: {textures: {base_color: SOURCE.md}}\n");
  EXPECT_NE(not_image.find("material.textures.base_color"), std::string::npos) << not_image;
  EXPECT_NE(not_image.find("SOURCE.md"), std::string::npos) << not_image;

  // Valid maps give no error.
  EXPECT_EQ(TexturesError("material: {textures: {base_color: metal_albedo.png, roughness: "
                          "metal_roughness.png, metallic: metal_metallic.png, normal: "
                          "metal_normal.png}}\n"),
            "");
}

}  // namespace
}  // namespace flawforge::render
