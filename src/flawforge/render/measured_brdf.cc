// Measured BRDF tables (measured_brdf.h): half / difference coordinates,
// the cells and their trilinear lookup; the MeasuredBsdf kind of bsdf.h and
// the keys of `type: measured`. The sampler, the file formats and the
// resampling of measurements are in measured_brdf_{sampler,io,resample}.cc.
#include "flawforge/render/measured_brdf.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include "flawforge/recipe/dict.h"
#include "flawforge/render/bsdf.h"
#include "flawforge/render/measured_brdf_internal.h"
#include "flawforge/util/error.h"

namespace flawforge::render {

using measured_internal::kHalfPi;
using measured_internal::kMaxCells;

// ------------------------------------------------------------ coordinates ----

HalfDiffCoords ToHalfDiff(const Vec3f& wo, const Vec3f& wi) {
  Vec3f h = wo + wi;
  const float len = h.norm();
  h = len > 1e-7f ? Vec3f(h / len) : Vec3f::UnitZ();
  const float cos_h = std::clamp(h.z(), -1.0f, 1.0f);
  const float sin_h = SafeSqrt(1.0f - cos_h * cos_h);
  float cos_phi = 1.0f, sin_phi = 0.0f;
  if (sin_h > 1e-7f) {
    cos_phi = h.x() / sin_h;
    sin_phi = h.y() / sin_h;
  }
  // d = R_y(-θh) R_z(-φh) wi.
  const float x1 = cos_phi * wi.x() + sin_phi * wi.y();
  const float y1 = -sin_phi * wi.x() + cos_phi * wi.y();
  const float z1 = wi.z();
  const float dx = x1 * cos_h - z1 * sin_h;
  const float dz = x1 * sin_h + z1 * cos_h;
  HalfDiffCoords c;
  c.theta_h = std::acos(cos_h);
  c.theta_d = std::acos(std::clamp(dz, -1.0f, 1.0f));
  float phi = std::atan2(y1, dx);
  if (phi < 0.0f) phi += 2.0f * kPi;
  c.phi_d = phi;
  return c;
}

void FromHalfDiff(const HalfDiffCoords& c, Vec3f* wo, Vec3f* wi) {
  const float st = std::sin(c.theta_d), ct = std::cos(c.theta_d);
  const Vec3f d(st * std::cos(c.phi_d), st * std::sin(c.phi_d), ct);
  const float sh = std::sin(c.theta_h), ch = std::cos(c.theta_h);
  // wi = R_y(θh) d; h = R_y(θh) ẑ.
  *wi = Vec3f(d.x() * ch + d.z() * sh, d.y(), -d.x() * sh + d.z() * ch);
  const Vec3f h(sh, 0.0f, ch);
  *wo = Vec3f(2.0f * wi->dot(h) * h - *wi).normalized();
}

// ------------------------------------------------------------------ table ----

MeasuredBrdf::MeasuredBrdf(int n_theta_h, int n_theta_d, int n_phi_d)
    : n_{n_theta_h, n_theta_d, n_phi_d} {
  FF_CHECK(n_theta_h >= 1 && n_theta_d >= 1 && n_phi_d >= 1);
  FF_CHECK(int64_t{n_theta_h} * n_theta_d * n_phi_d <= kMaxCells);
  values_.assign(static_cast<size_t>(num_cells()) * 3, -1.0f);
  valid_.assign(static_cast<size_t>(num_cells()), 0);
}

HalfDiffCoords MeasuredBrdf::CellCoords(int ih, int id, int ip) const {
  return CoordsAt(Vec3f(static_cast<float>(ih), static_cast<float>(id), static_cast<float>(ip)));
}

Vec3f MeasuredBrdf::ContinuousIndex(const HalfDiffCoords& c) const {
  float phi = std::fmod(c.phi_d, kPi);
  if (phi < 0.0f) phi += kPi;
  return Vec3f(static_cast<float>(n_[0]) * SafeSqrt(c.theta_h / kHalfPi),
               static_cast<float>(n_[1]) * (c.theta_d / kHalfPi),
               static_cast<float>(n_[2]) * (phi / kPi));
}

HalfDiffCoords MeasuredBrdf::CoordsAt(const Vec3f& index) const {
  HalfDiffCoords c;
  c.theta_h = Sqr(index.x() / static_cast<float>(n_[0])) * kHalfPi;
  c.theta_d = index.y() / static_cast<float>(n_[1]) * kHalfPi;
  c.phi_d = index.z() / static_cast<float>(n_[2]) * kPi;
  return c;
}

void MeasuredBrdf::SetCell(int ih, int id, int ip, const Rgb& value) {
  const size_t i = static_cast<size_t>(CellIndex(ih, id, ip));
  const bool valid = (value >= 0.0f).all() && value.isFinite().all();
  for (int ch = 0; ch < 3; ++ch) values_[3 * i + ch] = valid ? value[ch] : -1.0f;
  valid_[i] = valid ? 1 : 0;
  has_sampler_ = false;
}

Rgb MeasuredBrdf::Cell(int ih, int id, int ip) const {
  const size_t i = static_cast<size_t>(CellIndex(ih, id, ip));
  return Rgb(values_[3 * i], values_[3 * i + 1], values_[3 * i + 2]);
}

Rgb MeasuredBrdf::LookupHalfDiff(const HalfDiffCoords& c) const {
  const Vec3f x = ContinuousIndex(c);
  int i0[3], i1[3];
  float w[3];
  for (int a = 0; a < 2; ++a) {
    const float xa = std::clamp(x[a], 0.0f, static_cast<float>(n_[a] - 1));
    i0[a] = std::min(static_cast<int>(xa), n_[a] - 1);
    i1[a] = std::min(i0[a] + 1, n_[a] - 1);
    w[a] = xa - static_cast<float>(i0[a]);
  }
  // φd is periodic (period π): the cell after the last is the first.
  const float xp = std::clamp(x[2], 0.0f, static_cast<float>(n_[2]));
  i0[2] = std::min(static_cast<int>(xp), n_[2] - 1);
  w[2] = std::clamp(xp - static_cast<float>(i0[2]), 0.0f, 1.0f);
  i1[2] = i0[2] + 1 == n_[2] ? 0 : i0[2] + 1;

  Rgb sum = Rgb::Zero();
  float wsum = 0.0f;
  for (int corner = 0; corner < 8; ++corner) {
    const int ih = corner & 1 ? i1[0] : i0[0];
    const int id = corner & 2 ? i1[1] : i0[1];
    const int ip = corner & 4 ? i1[2] : i0[2];
    const float wc = (corner & 1 ? w[0] : 1.0f - w[0]) * (corner & 2 ? w[1] : 1.0f - w[1]) *
                     (corner & 4 ? w[2] : 1.0f - w[2]);
    const size_t i = static_cast<size_t>(CellIndex(ih, id, ip));
    if (wc <= 0.0f || valid_[i] == 0) continue;
    sum += wc * Rgb(values_[3 * i], values_[3 * i + 1], values_[3 * i + 2]);
    wsum += wc;
  }
  // Where only invalid cells carry weight the BRDF is unknown: 0.
  if (!(wsum > 1e-6f)) return Rgb::Zero();
  return sum / wsum;
}

Rgb MeasuredBrdf::Lookup(const Vec3f& wo, const Vec3f& wi) const {
  if (wo.z() <= 0.0f || wi.z() <= 0.0f) return Rgb::Zero();
  return LookupHalfDiff(ToHalfDiff(wo, wi));
}

// ------------------------------------------------------------ MeasuredBsdf ----

Rgb MeasuredBsdf::Eval(const Vec3f& wo, const Vec3f& wi) const {
  return tint * table->Lookup(wo, wi);
}

BsdfSample MeasuredBsdf::Sample(const Vec3f& wo, const Vec2f& u2, float uc) const {
  BsdfSample s;
  if (!table->Sample(wo, u2, uc, &s.wi)) return s;
  s.pdf = table->SamplePdf(wo, s.wi);
  if (!(s.pdf > 0.0f)) return BsdfSample{};
  s.f = Eval(wo, s.wi);
  s.flags = Flags();
  return s;
}

float MeasuredBsdf::Pdf(const Vec3f& wo, const Vec3f& wi) const { return table->SamplePdf(wo, wi); }

// ---------------------------------------------------------------- material ----

namespace internal {

void ParseMeasuredKeys(const recipe::Dict& dict, Material* m) {
  // `file:` means "include a material file" everywhere; the table is `table:`.
  if (dict.Has("file")) {
    dict.Fail("file", "a measured material names its BRDF table with 'table:', not 'file:'",
              "rename 'file:' to 'table:' ('file:' alone includes a material file)");
  }
  std::string path = dict.RequireString("table");
  if (path.empty()) dict.Fail("table", "'table' is empty", "name a .binary or .csv BRDF file");
  const std::filesystem::path dir = std::filesystem::path(dict.file()).parent_path();
  if (!std::filesystem::path(path).is_absolute() && !dir.empty()) {
    path = (dir / path).lexically_normal().string();
  }
  try {
    m->measured = MeasuredBrdf::Load(path);
  } catch (const Error& e) {
    throw Error(e.what_text(), dict.LocationOf("table") + " (" + e.where() + ")", e.fix());
  }
  m->measured_file = path;
  const std::vector<double> tint = dict.GetDoubles("tint", {1.0, 1.0, 1.0});
  if (tint.size() != 3)
    dict.Fail("tint", "must have three values (linear R, G, B)", "write [r, g, b]");
  m->measured_tint =
      Rgb(static_cast<float>(tint[0]), static_cast<float>(tint[1]), static_cast<float>(tint[2]));
}

}  // namespace internal

}  // namespace flawforge::render
