// PBR texture sets (albedo, roughness, metallic, tangent-space normal map),
// looked up by UV or triplanar mapping, and normal-map perturbation of a
// shading frame.
//
// UV convention (Blender, glTF-with-flip, OpenGL): (0, 0) is the BOTTOM-left
// of the image, v grows upward; lookups wrap (repeat) in both directions and
// interpolate bilinearly between texel centres.
#pragma once

#include <opencv2/core.hpp>
#include <string>

#include "flawforge/render/bsdf.h"
#include "flawforge/render/math.h"

namespace flawforge::recipe {
class Dict;
}  // namespace flawforge::recipe

namespace flawforge::render {

// One texture image as linear float RGB or single-channel, for lookups.
class Texture {
 public:
  // An empty texture (Valid() is false).
  Texture() = default;
  // Wraps a CV_32FC1 or CV_32FC3 image whose channels are already R, G, B.
  explicit Texture(cv::Mat rgb_or_gray);
  // Loads `path`; `srgb` decodes 8/16-bit data with the sRGB curve (colour
  // maps), otherwise as linear (data maps: roughness, metallic, normals).
  // Throws flawforge::Error naming the path if it is missing, unreadable,
  // larger than kMaxTextureSize on a side, or holds non-finite values.
  static Texture Load(const std::string& path, bool srgb);
  // Largest accepted width or height, texels.
  static constexpr int kMaxTextureSize = 16384;

  // Whether an image is held.
  bool Valid() const { return !image_.empty(); }
  // Number of channels (1 or 3).
  int channels() const { return image_.channels(); }
  // Bilinear, wrapped lookup as RGB (a 1-channel image is grey).
  Rgb LookupRgb(const Vec2f& uv) const;
  // Whether all texels have equal channels within `tolerance` (1 channel: true).
  bool IsGrey(float tolerance) const;
  // Bilinear, wrapped lookup of the first (red) channel.
  float LookupFloat(const Vec2f& uv) const { return LookupRgb(uv)[0]; }

 private:
  cv::Mat image_;  // CV_32FC3 (RGB) or CV_32FC1
};

// Which way a normal map's green channel points.
enum class NormalMapConvention {
  kOpenGl,   // +y = up in the image (Blender, ambientCG "_GL")
  kDirectX,  // +y = down (Unreal, ambientCG "_DX")
};
// How texture coordinates are found at a surface point.
enum class TextureMapping { kUv, kTriplanar };

// Where a material's textures come from and how they are mapped.
struct TextureOptions {
  // Paths of the maps; empty = not used (the material's constant applies).
  std::string base_color;  // sRGB colour (a conductor's f0)
  std::string roughness;   // linear, grey
  std::string metallic;    // linear, grey
  std::string normal;      // tangent-space, linear RGB = (n + 1) / 2
  // Green-channel convention of the normal map.
  NormalMapConvention normal_convention = NormalMapConvention::kOpenGl;
  // Scale of the normal map's tangential part (Blender's Normal Map
  // "Strength"); 0 = flat, 1 = as stored.
  float normal_strength = 1.0f;
  // UV or triplanar mapping.
  TextureMapping mapping = TextureMapping::kUv;
  // UV mapping: repeats per UV unit (the UV is multiplied by it).
  float uv_scale = 1.0f;
  // Triplanar mapping: size of one texture tile on the part, mm (texture
  // coordinates are world position / scale_mm).
  float scale_mm = 10.0f;
  // Triplanar blend sharpness: weights ∝ |n_axis|^sharpness.
  float triplanar_sharpness = 4.0f;

  // Throws flawforge::Error naming the bad field.
  void Check() const;
};

// Parses a `textures:` mapping (base_color, roughness, metallic, normal,
// normal_convention: opengl|directx, normal_strength, mapping: uv|triplanar,
// uv_scale (uv only), scale_mm and triplanar_sharpness (triplanar only));
// relative paths are taken from `base_dir` (empty: the recipe file's folder).
// Every map is loaded once to check it, so a missing or invalid file is an
// error at the key's file:line that names the field and the path.
TextureOptions ParseTextureOptions(const recipe::Dict& dict, const std::string& base_dir = {});

// What a texture lookup needs to know about the surface point.
struct SurfacePoint {
  Vec3f position = Vec3f::Zero();  // world, mm (triplanar)
  Vec2f uv = Vec2f::Zero();        // mesh UV (UV mapping)
  Frame frame;                     // shading frame: z = interpolated normal, x = dp/du tangent
};

// The maps of one material, loaded once and shared read-only by all threads.
class TextureSet {
 public:
  // No maps: Lookup returns no overrides and the frame unchanged.
  TextureSet() = default;
  // Loads every map named in `options`. Throws flawforge::Error naming the
  // field (Error::field(): base_color, roughness, metallic, normal) and the
  // path for a missing or unreadable file, a normal map without three
  // channels, or a roughness / metallic map whose channels differ (a packed
  // map such as glTF's occlusion-roughness-metallic, which is not supported).
  static TextureSet Load(const TextureOptions& options);

  // Whether any map is held.
  bool empty() const {
    return !base_color_.Valid() && !roughness_.Valid() && !metallic_.Valid() && !normal_.Valid();
  }

  // The per-point values that replace the material's constants.
  ShadingOverrides Lookup(const SurfacePoint& p) const;
  // The shading frame tilted by the normal map (the input frame without one);
  // the tangent follows the input tangent projected onto the new tangent plane.
  Frame PerturbFrame(const SurfacePoint& p) const;

  const TextureOptions& options() const { return options_; }

 private:
  // Samples `tex` at `p` by the configured mapping (triplanar: weighted blend).
  Rgb Sample(const Texture& tex, const SurfacePoint& p) const;
  // Triplanar projection weights for world normal n, summing to 1.
  Vec3f TriplanarWeights(const Vec3f& n) const;
  // Decodes a stored normal-map value into a tangent-space normal.
  Vec3f DecodeNormal(const Rgb& stored) const;

  TextureOptions options_;
  Texture base_color_, roughness_, metallic_, normal_;
};

// A normal `n_ts` given in `frame`'s tangent space, taken to world space and
// used as the new z of a frame whose tangent follows `frame.x`.
Frame PerturbFrame(const Frame& frame, const Vec3f& n_ts);

}  // namespace flawforge::render
