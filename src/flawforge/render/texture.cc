#include "flawforge/render/texture.h"

#include <cmath>
#include <filesystem>
#include <opencv2/imgproc.hpp>

#include "flawforge/image/io.h"
#include "flawforge/recipe/dict.h"
#include "flawforge/util/error.h"

namespace flawforge::render {

namespace fs = std::filesystem;

Texture::Texture(cv::Mat rgb_or_gray) : image_(std::move(rgb_or_gray)) {
  FF_CHECK(image_.empty() || image_.type() == CV_32FC1 || image_.type() == CV_32FC3);
}

Texture Texture::Load(const std::string& path, bool srgb) {
  if (!fs::exists(path)) {
    throw Error("texture file does not exist", path, "check the path in the material's textures");
  }
  cv::Mat linear =
      image::ReadLinear(path, srgb ? image::ColorSpace::kSrgb : image::ColorSpace::kLinear);
  if (linear.empty() || linear.cols < 1 || linear.rows < 1) {
    throw Error("texture image is empty", path, "use a non-empty PNG, JPEG, TIFF or EXR");
  }
  if (linear.cols > kMaxTextureSize || linear.rows > kMaxTextureSize) {
    throw Error("texture image is " + std::to_string(linear.cols) + " x " +
                    std::to_string(linear.rows) + " texels, more than " +
                    std::to_string(kMaxTextureSize) + " on a side",
                path, "downsize the texture");
  }
  if (!cv::checkRange(linear)) {
    throw Error("texture image holds NaN or infinite values", path,
                "write finite values (EXR textures)");
  }
  if (linear.channels() == 3) cv::cvtColor(linear, linear, cv::COLOR_BGR2RGB);
  return Texture(std::move(linear));
}

bool Texture::IsGrey(float tolerance) const {
  if (image_.channels() == 1) return true;
  for (int y = 0; y < image_.rows; ++y) {
    const cv::Vec3f* row = image_.ptr<cv::Vec3f>(y);
    for (int x = 0; x < image_.cols; ++x) {
      const cv::Vec3f& v = row[x];
      if (std::abs(v[0] - v[1]) > tolerance || std::abs(v[0] - v[2]) > tolerance) return false;
    }
  }
  return true;
}

Rgb Texture::LookupRgb(const Vec2f& uv) const {
  FF_CHECK(Valid());
  const int w = image_.cols, h = image_.rows;
  // Texel centres at (i + 0.5) / w; v = 0 is the bottom row.
  const float x = uv.x() * static_cast<float>(w) - 0.5f;
  const float y = (1.0f - uv.y()) * static_cast<float>(h) - 0.5f;
  const float fx = std::floor(x), fy = std::floor(y);
  const float tx = x - fx, ty = y - fy;
  auto wrap = [](long i, int n) { return static_cast<int>(((i % n) + n) % n); };
  const int x0 = wrap(static_cast<long>(fx), w), x1 = wrap(static_cast<long>(fx) + 1, w);
  const int y0 = wrap(static_cast<long>(fy), h), y1 = wrap(static_cast<long>(fy) + 1, h);
  auto texel = [&](int px, int py) -> Rgb {
    if (image_.channels() == 1) return Rgb::Constant(image_.at<float>(py, px));
    const cv::Vec3f& v = image_.at<cv::Vec3f>(py, px);
    return Rgb(v[0], v[1], v[2]);
  };
  return (1 - ty) * ((1 - tx) * texel(x0, y0) + tx * texel(x1, y0)) +
         ty * ((1 - tx) * texel(x0, y1) + tx * texel(x1, y1));
}

void TextureOptions::Check() const {
  FF_CHECK_OPTION(normal_strength >= 0 && normal_strength <= 10, "normal_strength",
                  "use 0..10 (1 is the map as stored)");
  FF_CHECK_OPTION(uv_scale > 0 && std::isfinite(uv_scale), "uv_scale",
                  "use a positive repeat count per UV unit");
  FF_CHECK_OPTION(scale_mm > 0 && std::isfinite(scale_mm), "scale_mm",
                  "use a positive tile size in mm");
  FF_CHECK_OPTION(triplanar_sharpness >= 1 && triplanar_sharpness <= 64, "triplanar_sharpness",
                  "use 1..64 (4 is the default)");
}

TextureOptions ParseTextureOptions(const recipe::Dict& dict, const std::string& base_dir) {
  const std::string dir =
      base_dir.empty() ? fs::path(dict.file()).parent_path().string() : base_dir;
  auto resolve = [&](const std::string& key) {
    std::string p = dict.GetString(key, "");
    if (p.empty() || fs::path(p).is_absolute() || dir.empty()) return p;
    return (fs::path(dir) / p).lexically_normal().string();
  };
  TextureOptions o;
  o.base_color = resolve("base_color");
  o.roughness = resolve("roughness");
  o.metallic = resolve("metallic");
  o.normal = resolve("normal");
  o.normal_convention =
      dict.GetEnum("normal_convention", "opengl", {"opengl", "directx"}) == "directx"
          ? NormalMapConvention::kDirectX
          : NormalMapConvention::kOpenGl;
  o.normal_strength = static_cast<float>(dict.GetDouble("normal_strength", o.normal_strength));
  o.mapping = dict.GetEnum("mapping", "uv", {"uv", "triplanar"}) == "triplanar"
                  ? TextureMapping::kTriplanar
                  : TextureMapping::kUv;
  // Each mapping reads only its own keys, so the other's is an unused-key error.
  if (o.mapping == TextureMapping::kUv) {
    o.uv_scale = static_cast<float>(dict.GetDouble("uv_scale", o.uv_scale));
  } else {
    o.scale_mm = static_cast<float>(dict.GetDouble("scale_mm", o.scale_mm));
    o.triplanar_sharpness =
        static_cast<float>(dict.GetDouble("triplanar_sharpness", o.triplanar_sharpness));
  }
  dict.Checked([&] { o.Check(); });
  // Load once now, so that a bad map is reported at its key before rendering.
  try {
    TextureSet::Load(o);
  } catch (const Error& e) {
    const std::string prefix = dict.path().empty() ? "" : dict.path() + ".";
    throw Error(prefix + e.field() + ": " + e.what_text(),
                dict.LocationOf(e.field()) + " (" + e.where() + ")", e.fix())
        .WithField(e.field());
  }
  return o;
}

TextureSet TextureSet::Load(const TextureOptions& options) {
  options.Check();
  TextureSet set;
  set.options_ = options;
  // Loads one map; its errors name the field.
  auto load = [](const char* field, const std::string& path, bool srgb) {
    try {
      return Texture::Load(path, srgb);
    } catch (const Error& e) {
      throw e.WithField(field);
    }
  };
  auto grey = [](const char* field, const Texture& t, const std::string& path) {
    // 8-bit data rounds each channel on its own: allow two code values.
    if (!t.IsGrey(2.0f / 255.0f)) {
      throw Error(std::string("the ") + field + " map has channels that differ", path,
                  "use a grey map (packed occlusion-roughness-metallic maps are not supported; "
                  "split the channel out)")
          .WithField(field);
    }
  };
  if (!options.base_color.empty()) {
    set.base_color_ = load("base_color", options.base_color, true);
  }
  if (!options.roughness.empty()) {
    set.roughness_ = load("roughness", options.roughness, false);
    grey("roughness", set.roughness_, options.roughness);
  }
  if (!options.metallic.empty()) {
    set.metallic_ = load("metallic", options.metallic, false);
    grey("metallic", set.metallic_, options.metallic);
  }
  if (!options.normal.empty()) {
    set.normal_ = load("normal", options.normal, false);
    if (set.normal_.channels() != 3) {
      throw Error("normal map must have three channels", options.normal,
                  "use an RGB tangent-space normal map")
          .WithField("normal");
    }
  }
  return set;
}

Vec3f TextureSet::TriplanarWeights(const Vec3f& n) const {
  const Vec3f a = n.cwiseAbs().array().pow(options_.triplanar_sharpness).matrix();
  const float sum = a.sum();
  return sum > 0.0f ? Vec3f(a / sum) : Vec3f(0.0f, 0.0f, 1.0f);
}

Rgb TextureSet::Sample(const Texture& tex, const SurfacePoint& p) const {
  if (options_.mapping == TextureMapping::kUv) return tex.LookupRgb(p.uv * options_.uv_scale);
  // Triplanar: project onto the three axis planes and blend by the normal.
  const Vec3f w = TriplanarWeights(p.frame.z);
  const Vec3f q = p.position / options_.scale_mm;
  Rgb out = Rgb::Zero();
  if (w.x() > 0) out += w.x() * tex.LookupRgb(Vec2f(q.y(), q.z()));
  if (w.y() > 0) out += w.y() * tex.LookupRgb(Vec2f(q.x(), q.z()));
  if (w.z() > 0) out += w.z() * tex.LookupRgb(Vec2f(q.x(), q.y()));
  return out;
}

ShadingOverrides TextureSet::Lookup(const SurfacePoint& p) const {
  ShadingOverrides o;
  if (base_color_.Valid()) {
    o.has_base_color = true;
    o.base_color = Sample(base_color_, p);
  }
  if (roughness_.Valid()) {
    o.has_roughness = true;
    o.roughness = Sample(roughness_, p)[0];
  }
  if (metallic_.Valid()) {
    o.has_metallic = true;
    o.metallic = Sample(metallic_, p)[0];
  }
  return o;
}

Vec3f TextureSet::DecodeNormal(const Rgb& stored) const {
  Vec3f n(2.0f * stored[0] - 1.0f, 2.0f * stored[1] - 1.0f, 2.0f * stored[2] - 1.0f);
  if (options_.normal_convention == NormalMapConvention::kDirectX) n.y() = -n.y();
  n.x() *= options_.normal_strength;
  n.y() *= options_.normal_strength;
  n.z() = std::max(n.z(), 1e-3f);  // a map pointing into the surface is a bad texel
  return n.normalized();
}

Frame PerturbFrame(const Frame& frame, const Vec3f& n_ts) {
  const Vec3f n = frame.FromLocal(n_ts).normalized();
  return Frame::FromXZ(frame.x, n);
}

Frame TextureSet::PerturbFrame(const SurfacePoint& p) const {
  if (!normal_.Valid()) return p.frame;
  if (options_.mapping == TextureMapping::kUv) {
    return render::PerturbFrame(p.frame, DecodeNormal(Sample(normal_, p)));
  }
  // Triplanar: each plane's map is in that plane's own tangent space (u, v
  // along the two other world axes, z along the axis toward the normal's
  // side); blend the three world-space normals by the projection weights.
  const Vec3f nz = p.frame.z;
  const Vec3f w = TriplanarWeights(nz);
  const Vec3f q = p.position / options_.scale_mm;
  Vec3f n = Vec3f::Zero();
  const Vec2f uvs[3] = {Vec2f(q.y(), q.z()), Vec2f(q.x(), q.z()), Vec2f(q.x(), q.y())};
  const int u_axis[3] = {1, 0, 0}, v_axis[3] = {2, 2, 1};
  for (int a = 0; a < 3; ++a) {
    if (!(w[a] > 0.0f)) continue;
    const Vec3f t = DecodeNormal(normal_.LookupRgb(uvs[a]));
    Vec3f world = Vec3f::Zero();
    world[u_axis[a]] += t.x();
    world[v_axis[a]] += t.y();
    world[a] += t.z() * std::copysign(1.0f, nz[a]);
    n += w[a] * world;
  }
  if (!(n.norm() > 1e-6f)) return p.frame;
  n.normalize();
  // Keep the perturbed normal on the same side as the surface normal.
  if (n.dot(nz) <= 0.0f) return p.frame;
  return Frame::FromXZ(p.frame.x, n);
}

}  // namespace flawforge::render
