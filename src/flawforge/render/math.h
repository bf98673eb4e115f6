// Small inline vector maths for the render core: vector and colour types, a
// shading frame, and the spherical-coordinate helpers of the local frame.
//
// Why Eigen and not a hand-written Vec3f: Eigen::Vector3f is a plain struct of
// three floats (no padding, no heap, no alignment demands), and with
// optimisation on its fixed-size expressions compile to the same scalar code a
// hand-written Vec3f gives; it is already the project's linear-algebra library
// (geometry/ uses it), so meshes, transforms and BSDFs share one type with no
// conversions at the module boundary. The one pitfall is expression templates
// held in `auto`: in render code always name the result type (`Vec3f v = ...`).
// Colours are Eigen::Array3f, whose * and / are per channel.
//
// Local shading frame convention (as pbrt): z is the shading normal, x the
// tangent, y the bitangent; theta is measured from +z, phi from +x toward +y.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>

namespace flawforge::render {

// A direction or point in 3-D.
using Vec3f = Eigen::Vector3f;
// A 2-D sample or texture coordinate.
using Vec2f = Eigen::Vector2f;
// A linear-RGB colour (per-channel arithmetic).
using Rgb = Eigen::Array3f;

inline constexpr float kPi = 3.14159265358979323846f;
inline constexpr float kInvPi = 0.31830988618379067154f;
inline constexpr float kInv2Pi = 0.15915494309189533577f;
inline constexpr float kInv4Pi = 0.07957747154594766788f;
// The largest float below 1, so that samples built from [0, 1) stay in range.
inline constexpr float kOneMinusEpsilon = 0x1.fffffep-1f;

// x².
inline float Sqr(float x) { return x * x; }
// sqrt(max(x, 0)): tolerates a slightly negative argument from rounding.
inline float SafeSqrt(float x) { return std::sqrt(std::max(x, 0.0f)); }
// Linear interpolation a + t (b - a).
inline float Lerp(float t, float a, float b) { return a + t * (b - a); }
// The mean of a colour's channels.
inline float Average(const Rgb& c) { return (c[0] + c[1] + c[2]) * (1.0f / 3.0f); }

// Spherical helpers for a unit vector in the local shading frame.
inline float CosTheta(const Vec3f& w) { return w.z(); }
inline float Cos2Theta(const Vec3f& w) { return w.z() * w.z(); }
inline float AbsCosTheta(const Vec3f& w) { return std::abs(w.z()); }
inline float Sin2Theta(const Vec3f& w) { return std::max(0.0f, 1.0f - Cos2Theta(w)); }
inline float SinTheta(const Vec3f& w) { return std::sqrt(Sin2Theta(w)); }
inline float Tan2Theta(const Vec3f& w) { return Sin2Theta(w) / Cos2Theta(w); }
// cos(phi); 1 at the pole, where phi is undefined.
inline float CosPhi(const Vec3f& w) {
  const float s = SinTheta(w);
  return s == 0.0f ? 1.0f : std::clamp(w.x() / s, -1.0f, 1.0f);
}
// sin(phi); 0 at the pole.
inline float SinPhi(const Vec3f& w) {
  const float s = SinTheta(w);
  return s == 0.0f ? 0.0f : std::clamp(w.y() / s, -1.0f, 1.0f);
}
// phi in [0, 2π).
inline float SphericalPhi(const Vec3f& w) {
  const float p = std::atan2(w.y(), w.x());
  return p < 0.0f ? p + 2.0f * kPi : p;
}
// The unit vector with the given polar angle (as sin, cos) and azimuth.
inline Vec3f SphericalDirection(float sin_theta, float cos_theta, float phi) {
  return Vec3f(std::clamp(sin_theta, -1.0f, 1.0f) * std::cos(phi),
               std::clamp(sin_theta, -1.0f, 1.0f) * std::sin(phi),
               std::clamp(cos_theta, -1.0f, 1.0f));
}
// Whether two local directions lie on the same side of the surface.
inline bool SameHemisphere(const Vec3f& a, const Vec3f& b) { return a.z() * b.z() > 0.0f; }
// Mirror reflection of `wo` about the unit normal `n` (both pointing away).
inline Vec3f Reflect(const Vec3f& wo, const Vec3f& n) { return 2.0f * wo.dot(n) * n - wo; }

// An orthonormal shading frame: tangent x, bitangent y, normal z, in world space.
struct Frame {
  Vec3f x = Vec3f::UnitX();
  Vec3f y = Vec3f::UnitY();
  Vec3f z = Vec3f::UnitZ();

  // A frame around the unit normal `n` with an arbitrary but continuous tangent
  // (the branchless basis of Duff et al. 2017, no division by a small number).
  static Frame FromZ(const Vec3f& n) {
    const float sign = std::copysign(1.0f, n.z());
    const float a = -1.0f / (sign + n.z());
    const float b = n.x() * n.y() * a;
    Frame f;
    f.x = Vec3f(1.0f + sign * n.x() * n.x() * a, sign * b, -sign * n.x());
    f.y = Vec3f(b, sign + n.y() * n.y() * a, -n.y());
    f.z = n;
    return f;
  }
  // A frame with normal `n` and tangent along `tangent` projected onto the
  // tangent plane (Gram-Schmidt), so anisotropic lobes follow the surface's
  // tangent (e.g. a UV direction or a brushing direction). Falls back to
  // FromZ when `tangent` is (nearly) parallel to `n`.
  static Frame FromXZ(const Vec3f& tangent, const Vec3f& n) {
    Vec3f t = tangent - n * n.dot(tangent);
    const float len = t.norm();
    if (!(len > 1e-6f)) return FromZ(n);
    t /= len;
    Frame f;
    f.x = t;
    f.y = n.cross(t);
    f.z = n;
    return f;
  }
  // World -> local (shading) coordinates.
  Vec3f ToLocal(const Vec3f& v) const { return Vec3f(v.dot(x), v.dot(y), v.dot(z)); }
  // Local (shading) -> world coordinates.
  Vec3f FromLocal(const Vec3f& v) const { return v.x() * x + v.y() * y + v.z() * z; }
};

}  // namespace flawforge::render
