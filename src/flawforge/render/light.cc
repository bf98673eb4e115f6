#include "flawforge/render/light.h"

#include <algorithm>
#include <cmath>
#include <string>

#include "flawforge/render/math.h"
#include "flawforge/render/sampling.h"
#include "flawforge/util/error.h"

namespace flawforge::render {
namespace {

constexpr double kDegToRad = 3.14159265358979323846 / 180.0;

Eigen::Vector3d ToVec3(const std::vector<double>& v) { return {v[0], v[1], v[2]}; }

Eigen::Array3f ToRgb(const std::vector<double>& v) {
  if (v.size() == 1) return Eigen::Array3f::Constant(static_cast<float>(v[0]));
  return Eigen::Array3f(static_cast<float>(v[0]), static_cast<float>(v[1]),
                        static_cast<float>(v[2]));
}

bool IsPoint(const std::vector<double>& v) {
  return v.size() == 3 &&
         std::all_of(v.begin(), v.end(), [](double x) { return std::isfinite(x); });
}

void CheckPower(const std::vector<double>& v, const char* field) {
  FF_CHECK_OPTION(v.size() == 1 || v.size() == 3, field, "give one value or [r, g, b]");
  bool positive = false;
  for (double x : v) {
    FF_CHECK_OPTION(std::isfinite(x) && x >= 0.0, field,
                    "give finite, non-negative power (a light cannot emit negative light)");
    positive = positive || x > 0.0;
  }
  FF_CHECK_OPTION(positive, field,
                  "a light with zero power only makes black images; give it a positive power "
                  "or remove it");
}

// Direction toward a light at (azimuth, elevation) in the camera frame, world frame.
Eigen::Vector3f CameraDirection(const Camera& camera, double azimuth_deg, double elevation_deg) {
  const double az = azimuth_deg * kDegToRad, el = elevation_deg * kDegToRad;
  const Eigen::Vector3d local(std::cos(el) * std::cos(az), std::cos(el) * std::sin(az),
                              std::sin(el));
  return (camera.world_from_camera().linear() * local).normalized().cast<float>();
}

// Intersection of the ray (p, wi) with the rectangle: distance and |cos| at
// the light, or false.
bool HitRect(const Light& l, const Eigen::Vector3f& p, const Eigen::Vector3f& wi, float* t,
             float* cos_light) {
  const float denom = wi.dot(l.direction);
  if (denom == 0.0f) return false;
  const float dist = (l.position - p).dot(l.direction) / denom;
  if (!(dist > 0.0f)) return false;
  const Eigen::Vector3f q = p + dist * wi - l.position;
  const float a = q.dot(l.edge_u) / l.edge_u.squaredNorm();
  const float b = q.dot(l.edge_v) / l.edge_v.squaredNorm();
  if (std::abs(a) > 1.0f || std::abs(b) > 1.0f) return false;
  // The light emits along +direction: a ray from p sees the emitting face when wi·n < 0.
  const float c = l.two_sided ? std::abs(denom) : -denom;
  if (!(c > 0.0f)) return false;
  *t = dist;
  *cos_light = c;
  return true;
}

float RectArea(const Light& l) { return 4.0f * l.edge_u.norm() * l.edge_v.norm(); }

// A power: one number (grey) or [r, g, b]. Dict has no "number or list"
// getter, so the scalar read is tried first and a list is the fallback.
std::vector<double> GetRgb(const recipe::Dict& d, const std::string& key,
                           const std::vector<double>& def) {
  if (!d.Has(key)) return def;
  try {
    return {d.GetDouble(key, def[0])};
  } catch (const Error&) {
    return d.GetDoubles(key, def);
  }
}

}  // namespace

LightSample Light::SampleLi(const Eigen::Vector3f& point, const Eigen::Vector3f& normal,
                            const Eigen::Vector2f& u) const {
  LightSample s;
  switch (kind) {
    case LightKind::kDirectional:
      s.wi = direction;
      s.radiance = power;
      s.pdf = 1.0f;
      return s;
    case LightKind::kPoint:
    case LightKind::kSpot: {
      const Eigen::Vector3f d = position - point;
      const float r2 = d.squaredNorm();
      if (!(r2 > 0.0f)) return s;
      s.distance = std::sqrt(r2);
      s.wi = d / s.distance;
      float falloff = 1.0f;
      if (kind == LightKind::kSpot) {
        const float cos_theta = direction.dot(-s.wi);
        if (cos_theta <= cos_outer) {
          falloff = 0.0f;
        } else if (cos_theta < cos_inner) {
          // Smoothstep in cosθ, so the rim has no visible edge.
          const float x = (cos_theta - cos_outer) / (cos_inner - cos_outer);
          falloff = x * x * (3.0f - 2.0f * x);
        }
      }
      s.radiance = power * (falloff / r2);
      s.pdf = 1.0f;
      return s;
    }
    case LightKind::kRect: {
      s.delta = false;
      const Eigen::Vector3f q =
          position + (2.0f * u.x() - 1.0f) * edge_u + (2.0f * u.y() - 1.0f) * edge_v;
      const Eigen::Vector3f d = q - point;
      const float r2 = d.squaredNorm();
      if (!(r2 > 0.0f)) return s;
      const float dist = std::sqrt(r2);
      const Eigen::Vector3f wi = d / dist;
      const float denom = wi.dot(direction);
      const float cos_light = two_sided ? std::abs(denom) : -denom;
      if (!(cos_light > 0.0f)) return s;
      s.wi = wi;
      s.distance = dist;
      s.radiance = power;
      // Area density 1/A turned into solid angle: r² / (|cos θ_l| A).
      s.pdf = r2 / (cos_light * RectArea(*this));
      return s;
    }
    case LightKind::kDome: {
      s.delta = false;
      s.radiance = power;
      if (dome_sampling == DomeSampling::kCosine) {
        const Vec3f local = SampleCosineHemisphere(u);
        s.wi = Frame::FromZ(normal).FromLocal(local).normalized();
        s.pdf = CosineHemispherePdf(local.z());
      } else {
        s.wi = SampleUniformSphere(u);
        s.pdf = UniformSpherePdf();
      }
      if (!(s.pdf > 0.0f)) s.radiance = Eigen::Array3f::Zero();
      return s;
    }
  }
  return s;
}

float Light::PdfLi(const Eigen::Vector3f& point, const Eigen::Vector3f& normal,
                   const Eigen::Vector3f& wi) const {
  switch (kind) {
    case LightKind::kRect: {
      float t = 0.0f, cos_light = 0.0f;
      if (!HitRect(*this, point, wi, &t, &cos_light)) return 0.0f;
      return t * t / (cos_light * RectArea(*this));
    }
    case LightKind::kDome:
      return dome_sampling == DomeSampling::kCosine ? CosineHemispherePdf(wi.dot(normal))
                                                    : UniformSpherePdf();
    default:
      return 0.0f;
  }
}

Eigen::Array3f Light::Le(const Eigen::Vector3f& point, const Eigen::Vector3f& wi,
                         float* distance) const {
  *distance = std::numeric_limits<float>::infinity();
  if (kind == LightKind::kDome) return power;
  if (kind != LightKind::kRect) return Eigen::Array3f::Zero();
  float t = 0.0f, cos_light = 0.0f;
  if (!HitRect(*this, point, wi, &t, &cos_light)) return Eigen::Array3f::Zero();
  *distance = t;
  return power;
}

void LightOptions::Check() const {
  FF_CHECK_OPTION(type == "directional" || type == "point" || type == "spot" || type == "rect" ||
                      type == "ring" || type == "dome",
                  "type", "use directional, point, spot, rect, ring or dome");
  FF_CHECK_OPTION(std::isfinite(azimuth_deg), "azimuth_deg", "give a finite angle");
  FF_CHECK_OPTION(std::isfinite(elevation_deg) && elevation_deg >= -90.0 && elevation_deg <= 90.0,
                  "elevation_deg", "give an elevation in [-90, 90] degrees");
  const bool directional_ring = type == "ring" && radius_mm == 0.0;
  if (type == "directional" || directional_ring) {
    CheckPower(irradiance, "irradiance");
  } else if (type == "point" || type == "spot" || type == "ring") {
    CheckPower(intensity, "intensity");
  } else {
    CheckPower(radiance, "radiance");
  }
  if (type == "directional") {
    FF_CHECK_OPTION(direction.empty() || (IsPoint(direction) && ToVec3(direction).norm() > 0.0),
                    "direction", "give a non-zero direction [x, y, z] toward the light");
  }
  if (type == "point" || type == "spot") {
    FF_CHECK_OPTION(IsPoint(position_mm), "position_mm", "give three finite numbers [x, y, z]");
  }
  if (type == "spot" || type == "rect") {
    FF_CHECK_OPTION(IsPoint(look_at_mm), "look_at_mm", "give three finite numbers [x, y, z]");
    const auto& from = type == "spot" ? position_mm : center_mm;
    FF_CHECK_OPTION(IsPoint(from) && (ToVec3(look_at_mm) - ToVec3(from)).norm() > 0.0, "look_at_mm",
                    "the light must aim at a point other than its own position");
  }
  if (type == "spot") {
    FF_CHECK_OPTION(std::isfinite(cone_deg) && cone_deg > 0.0 && cone_deg < 90.0, "cone_deg",
                    "give a cone half angle in (0, 90) degrees");
    FF_CHECK_OPTION(std::isfinite(falloff_deg) && falloff_deg >= 0.0 && falloff_deg <= cone_deg,
                    "falloff_deg", "give a soft edge in [0, cone_deg] degrees");
  }
  if (type == "rect") {
    FF_CHECK_OPTION(IsPoint(center_mm), "center_mm", "give three finite numbers [x, y, z]");
    FF_CHECK_OPTION(std::isfinite(width_mm) && width_mm > 0.0, "width_mm",
                    "give a positive width, mm");
    FF_CHECK_OPTION(std::isfinite(height_mm) && height_mm > 0.0, "height_mm",
                    "give a positive height, mm");
    FF_CHECK_OPTION(IsPoint(up) && ToVec3(up).norm() > 0.0, "up", "give a non-zero direction");
  }
  if (type == "ring") {
    FF_CHECK_OPTION(count >= 1 && count <= 4096, "count", "give 1 to 4096 lights");
    FF_CHECK_OPTION(std::isfinite(radius_mm) && radius_mm >= 0.0, "radius_mm",
                    "give a radius >= 0 mm (0: a ring of directional lights)");
    FF_CHECK_OPTION(std::isfinite(ring_height_mm), "height_mm", "give a finite height, mm");
    FF_CHECK_OPTION(std::isfinite(start_azimuth_deg), "start_azimuth_deg", "give a finite angle");
  }
  if (type == "dome") {
    FF_CHECK_OPTION(sampling == "cosine" || sampling == "uniform", "sampling",
                    "use sampling: cosine or sampling: uniform");
  }
}

LightOptions ParseLightOptions(const recipe::Dict& d) {
  LightOptions o;
  o.type = d.GetEnum("type", o.type, {"directional", "point", "spot", "rect", "ring", "dome"});
  // Only the keys of this type are read, so a misplaced key is reported as unused.
  if (o.type == "directional") {
    o.direction = d.GetDoubles("direction", o.direction);
    o.azimuth_deg = d.GetDouble("azimuth_deg", o.azimuth_deg);
    o.elevation_deg = d.GetDouble("elevation_deg", o.elevation_deg);
    o.irradiance = GetRgb(d, "irradiance", o.irradiance);
  } else if (o.type == "point" || o.type == "spot") {
    o.position_mm = d.GetDoubles("position_mm", o.position_mm);
    o.intensity = GetRgb(d, "intensity", o.intensity);
    if (o.type == "spot") {
      o.look_at_mm = d.GetDoubles("look_at_mm", o.look_at_mm);
      o.cone_deg = d.GetDouble("cone_deg", o.cone_deg);
      o.falloff_deg = d.GetDouble("falloff_deg", o.falloff_deg);
    }
  } else if (o.type == "rect") {
    o.center_mm = d.GetDoubles("center_mm", o.center_mm);
    o.look_at_mm = d.GetDoubles("look_at_mm", o.look_at_mm);
    o.width_mm = d.GetDouble("width_mm", o.width_mm);
    o.height_mm = d.GetDouble("height_mm", o.height_mm);
    o.up = d.GetDoubles("up", o.up);
    o.two_sided = d.GetBool("two_sided", o.two_sided);
    o.radiance = GetRgb(d, "radiance", o.radiance);
  } else if (o.type == "ring") {
    o.count = static_cast<int>(d.GetInt("count", o.count));
    o.radius_mm = d.GetDouble("radius_mm", o.radius_mm);
    o.start_azimuth_deg = d.GetDouble("start_azimuth_deg", o.start_azimuth_deg);
    if (o.radius_mm > 0.0) {
      o.ring_height_mm = d.GetDouble("height_mm", o.ring_height_mm);
      o.intensity = GetRgb(d, "intensity", o.intensity);
    } else {
      o.elevation_deg = d.GetDouble("elevation_deg", 45.0);
      o.irradiance = GetRgb(d, "irradiance", o.irradiance);
    }
  } else {
    o.radiance = GetRgb(d, "radiance", o.radiance);
    o.sampling = d.GetEnum("sampling", o.sampling, {"cosine", "uniform"});
  }
  d.Checked([&] { o.Check(); });
  return o;
}

std::vector<LightOptions> ParseLights(const std::vector<recipe::Dict>& items) {
  std::vector<LightOptions> out;
  out.reserve(items.size());
  for (const recipe::Dict& item : items) out.push_back(ParseLightOptions(item));
  return out;
}

std::vector<Light> MakeLights(const std::vector<LightOptions>& options, const Camera& camera,
                              const Eigen::Vector3d& look_at_mm) {
  if (options.empty()) {
    throw Error("the scene has no lights, so every image would be black", "lights",
                "add at least one item to lights:, e.g. {type: directional, elevation_deg: 45}");
  }
  std::vector<Light> lights;
  const Eigen::Matrix3d r = camera.world_from_camera().linear();
  for (size_t i = 0; i < options.size(); ++i) {
    const LightOptions& o = options[i];
    o.Check();
    const std::string name = "lights[" + std::to_string(i) + "]";
    Light l;
    l.name = name;
    if (o.type == "directional") {
      l.kind = LightKind::kDirectional;
      l.direction = o.direction.empty() ? CameraDirection(camera, o.azimuth_deg, o.elevation_deg)
                                        : ToVec3(o.direction).normalized().cast<float>();
      l.power = ToRgb(o.irradiance);
      lights.push_back(l);
    } else if (o.type == "point" || o.type == "spot") {
      l.kind = o.type == "point" ? LightKind::kPoint : LightKind::kSpot;
      l.position = ToVec3(o.position_mm).cast<float>();
      l.power = ToRgb(o.intensity);
      if (o.type == "spot") {
        l.direction = (ToVec3(o.look_at_mm) - ToVec3(o.position_mm)).normalized().cast<float>();
        l.cos_outer = static_cast<float>(std::cos(o.cone_deg * kDegToRad));
        l.cos_inner = static_cast<float>(std::cos((o.cone_deg - o.falloff_deg) * kDegToRad));
      }
      lights.push_back(l);
    } else if (o.type == "rect") {
      l.kind = LightKind::kRect;
      const Eigen::Vector3d n = (ToVec3(o.look_at_mm) - ToVec3(o.center_mm)).normalized();
      Eigen::Vector3d ey = ToVec3(o.up) - n * n.dot(ToVec3(o.up));
      if (ey.norm() < 1e-9) ey = n.unitOrthogonal();
      ey.normalize();
      const Eigen::Vector3d ex = ey.cross(n);
      l.position = ToVec3(o.center_mm).cast<float>();
      l.direction = n.cast<float>();
      l.edge_u = (ex * (0.5 * o.width_mm)).cast<float>();
      l.edge_v = (ey * (0.5 * o.height_mm)).cast<float>();
      l.two_sided = o.two_sided;
      l.power = ToRgb(o.radiance);
      lights.push_back(l);
    } else if (o.type == "ring") {
      for (int k = 0; k < o.count; ++k) {
        Light rl;
        rl.name = name + ".ring[" + std::to_string(k) + "]";
        const double az = o.start_azimuth_deg + 360.0 * k / o.count;
        if (o.radius_mm > 0.0) {
          rl.kind = LightKind::kPoint;
          const double a = az * kDegToRad;
          const Eigen::Vector3d local(o.radius_mm * std::cos(a), o.radius_mm * std::sin(a),
                                      o.ring_height_mm);
          rl.position = (look_at_mm + r * local).cast<float>();
          rl.power = ToRgb(o.intensity);
        } else {
          rl.kind = LightKind::kDirectional;
          rl.direction = CameraDirection(camera, az, o.elevation_deg);
          rl.power = ToRgb(o.irradiance);
        }
        lights.push_back(rl);
      }
    } else {
      l.kind = LightKind::kDome;
      l.power = ToRgb(o.radiance);
      l.dome_sampling =
          o.sampling == "cosine" ? DomeSampling::kCosine : DomeSampling::kUniformSphere;
      lights.push_back(l);
    }
  }
  return lights;
}

}  // namespace flawforge::render
