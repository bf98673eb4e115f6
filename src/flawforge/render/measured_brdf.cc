// Measured BRDF tables (measured_brdf.h), the measurement readers of
// brdf_measurement.h, and the MeasuredBsdf kind of bsdf.h.
#include "flawforge/render/measured_brdf.h"

#include <algorithm>
#include <bit>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <numbers>
#include <sstream>
#include <string>
#include <string_view>
#include <vector>

#include "flawforge/recipe/dict.h"
#include "flawforge/render/bsdf.h"
#include "flawforge/util/error.h"
#include "flawforge/util/file.h"

namespace flawforge::render {

static_assert(std::endian::native == std::endian::little,
              "the MERL reader assumes a little-endian host, as the format");

namespace {

constexpr float kHalfPi = 0.5f * kPi;
constexpr double kPiD = std::numbers::pi;
constexpr int kMaxDim = 1024;
constexpr int64_t kMaxCells = int64_t{1} << 26;

std::string Lower(std::string s) {
  for (char& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

std::string Extension(const std::string& path) {
  return Lower(std::filesystem::path(path).extension().string());
}

}  // namespace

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

void CsvResampleOptions::Check() const {
  FF_CHECK_OPTION(n_theta_h >= 2 && n_theta_h <= kMaxDim, "n_theta_h", "use 2..1024 cells");
  FF_CHECK_OPTION(n_theta_d >= 2 && n_theta_d <= kMaxDim, "n_theta_d", "use 2..1024 cells");
  FF_CHECK_OPTION(n_phi_d >= 1 && n_phi_d <= kMaxDim, "n_phi_d", "use 1..1024 cells");
  FF_CHECK_OPTION(k_nearest >= 1 && k_nearest <= 64, "k_nearest", "use 1..64 samples");
  FF_CHECK_OPTION(max_distance > 0.0f && max_distance <= 2.0f, "max_distance",
                  "use (0, 2] radians");
  FF_CHECK_OPTION(min_samples >= 1, "min_samples", "use at least 1");
}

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

// ---------------------------------------------------------------- sampler ----

void MeasuredBrdf::Nodes(float cos_theta_o, int* lo, float* t) const {
  const float theta_o = std::acos(std::clamp(cos_theta_o, 0.0f, 1.0f));
  const float x = theta_o / kHalfPi * static_cast<float>(kSampleThetaO - 1);
  *lo = std::clamp(static_cast<int>(x), 0, kSampleThetaO - 2);
  *t = std::clamp(x - static_cast<float>(*lo), 0.0f, 1.0f);
}

void MeasuredBrdf::BuildSampler() {
  constexpr int kSub = 2;
  constexpr float kDTheta = kHalfPi / kSampleThetaI;
  constexpr float kDPhi = 2.0f * kPi / kSamplePhi;
  const size_t cells = static_cast<size_t>(kSampleThetaO) * kSampleThetaI * kSamplePhi;
  cell_pdf_.assign(cells, 0.0f);
  row_cdf_.assign(static_cast<size_t>(kSampleThetaO) * (kSampleThetaI + 1), 0.0f);
  col_cdf_.assign(static_cast<size_t>(kSampleThetaO) * kSampleThetaI * (kSamplePhi + 1), 0.0f);
  std::vector<double> mass(static_cast<size_t>(kSampleThetaI) * kSamplePhi);
  std::vector<double> solid_angle(static_cast<size_t>(kSampleThetaI));
  for (int it = 0; it < kSampleThetaI; ++it) {
    solid_angle[static_cast<size_t>(it)] =
        (std::cos(it * static_cast<double>(kDTheta)) - std::cos((it + 1) * double{kDTheta})) *
        kDPhi;
  }
  for (int node = 0; node < kSampleThetaO; ++node) {
    // The last node is grazing, where f is 0 by the horizon test; sample just above it.
    const float theta_o =
        std::min(static_cast<float>(node) / (kSampleThetaO - 1) * kHalfPi, kHalfPi - 0.005f);
    const Vec3f wo(std::sin(theta_o), 0.0f, std::cos(theta_o));
    double total = 0.0;
    for (int it = 0; it < kSampleThetaI; ++it) {
      for (int ip = 0; ip < kSamplePhi; ++ip) {
        double sum = 0.0;
        for (int a = 0; a < kSub; ++a) {
          const float theta = (static_cast<float>(it) + (a + 0.5f) / kSub) * kDTheta;
          const float st = std::sin(theta), ct = std::cos(theta);
          for (int b = 0; b < kSub; ++b) {
            const float phi = (static_cast<float>(ip) + (b + 0.5f) / kSub) * kDPhi;
            const Vec3f wi(st * std::cos(phi), st * std::sin(phi), ct);
            sum += static_cast<double>(Average(Lookup(wo, wi))) * ct;
          }
        }
        const double m = sum / (kSub * kSub) * solid_angle[static_cast<size_t>(it)];
        mass[static_cast<size_t>(it) * kSamplePhi + static_cast<size_t>(ip)] = m;
        total += m;
      }
    }
    // A floor of 1% of the mean density, so that every cell where the
    // interpolated f may be > 0 can be sampled; a black node samples uniformly.
    const double floor_density = total > 0.0 ? 0.01 * total / (2.0 * kPi) : 1.0;
    double node_total = 0.0;
    for (int it = 0; it < kSampleThetaI; ++it) {
      for (int ip = 0; ip < kSamplePhi; ++ip) {
        double& m = mass[static_cast<size_t>(it) * kSamplePhi + static_cast<size_t>(ip)];
        m += floor_density * solid_angle[static_cast<size_t>(it)];
        node_total += m;
      }
    }
    float* rows = &row_cdf_[static_cast<size_t>(node) * (kSampleThetaI + 1)];
    double row_acc = 0.0;
    rows[0] = 0.0f;
    for (int it = 0; it < kSampleThetaI; ++it) {
      float* cols = &col_cdf_[(static_cast<size_t>(node) * kSampleThetaI + it) * (kSamplePhi + 1)];
      double row_total = 0.0;
      for (int ip = 0; ip < kSamplePhi; ++ip) {
        row_total += mass[static_cast<size_t>(it) * kSamplePhi + static_cast<size_t>(ip)];
      }
      double col_acc = 0.0;
      cols[0] = 0.0f;
      for (int ip = 0; ip < kSamplePhi; ++ip) {
        const double m = mass[static_cast<size_t>(it) * kSamplePhi + static_cast<size_t>(ip)];
        col_acc += m;
        cols[ip + 1] = static_cast<float>(col_acc / row_total);
        cell_pdf_[static_cast<size_t>(SamplerCell(node, it, ip))] =
            static_cast<float>(m / node_total / solid_angle[static_cast<size_t>(it)]);
      }
      cols[kSamplePhi] = 1.0f;
      row_acc += row_total;
      rows[it + 1] = static_cast<float>(row_acc / node_total);
    }
    rows[kSampleThetaI] = 1.0f;
  }
  has_sampler_ = true;
}

namespace {

// The bucket k of `u` ∈ [0, 1) in a CDF of n buckets (cdf[0] = 0, cdf[n] = 1),
// skipping empty ones, and `u` remapped to [0, 1) within it.
int SampleCdf(const float* cdf, int n, float u, float* u_remapped) {
  const float* it = std::upper_bound(cdf + 1, cdf + n + 1, u);
  const int k = std::clamp(static_cast<int>(it - (cdf + 1)), 0, n - 1);
  const float width = cdf[k + 1] - cdf[k];
  *u_remapped = width > 0.0f ? std::clamp((u - cdf[k]) / width, 0.0f, kOneMinusEpsilon) : 0.5f;
  return k;
}

// wi's azimuth relative to wo's, in [0, 2π).
float RelativePhi(const Vec3f& wo, const Vec3f& wi) {
  const float c = CosPhi(wo), s = SinPhi(wo);
  float phi = std::atan2(-s * wi.x() + c * wi.y(), c * wi.x() + s * wi.y());
  if (phi < 0.0f) phi += 2.0f * kPi;
  return phi;
}

}  // namespace

float MeasuredBrdf::NodePdf(int node, float cos_theta_i, float phi) const {
  constexpr float kDTheta = kHalfPi / kSampleThetaI;
  constexpr float kDPhi = 2.0f * kPi / kSamplePhi;
  const float theta = std::acos(std::clamp(cos_theta_i, 0.0f, 1.0f));
  const int it = std::clamp(static_cast<int>(theta / kDTheta), 0, kSampleThetaI - 1);
  const int ip = std::clamp(static_cast<int>(phi / kDPhi), 0, kSamplePhi - 1);
  return cell_pdf_[static_cast<size_t>(SamplerCell(node, it, ip))];
}

bool MeasuredBrdf::Sample(const Vec3f& wo, const Vec2f& u, float uc, Vec3f* wi) const {
  FF_CHECK_MSG(has_sampler_, "MeasuredBrdf::BuildSampler was not called");
  if (wo.z() <= 0.0f) return false;
  int lo;
  float t;
  Nodes(wo.z(), &lo, &t);
  const int node = uc < 1.0f - t ? lo : lo + 1;
  float ux, uy;
  const int it = SampleCdf(&row_cdf_[static_cast<size_t>(node) * (kSampleThetaI + 1)],
                           kSampleThetaI, u.x(), &ux);
  const int ip =
      SampleCdf(&col_cdf_[(static_cast<size_t>(node) * kSampleThetaI + it) * (kSamplePhi + 1)],
                kSamplePhi, u.y(), &uy);
  constexpr float kDTheta = kHalfPi / kSampleThetaI;
  constexpr float kDPhi = 2.0f * kPi / kSamplePhi;
  // Uniform in solid angle within the cell: uniform in cosθ and in φ.
  const float z_hi = std::cos(static_cast<float>(it) * kDTheta);
  const float z_lo = std::cos(static_cast<float>(it + 1) * kDTheta);
  const float z = Lerp(ux, z_hi, z_lo);
  if (!(z > 0.0f)) return false;
  const float phi = (static_cast<float>(ip) + uy) * kDPhi + SphericalPhi(wo);
  *wi = SphericalDirection(SafeSqrt(1.0f - z * z), z, phi);
  return true;
}

float MeasuredBrdf::SamplePdf(const Vec3f& wo, const Vec3f& wi) const {
  FF_CHECK_MSG(has_sampler_, "MeasuredBrdf::BuildSampler was not called");
  if (wo.z() <= 0.0f || wi.z() <= 0.0f) return 0.0f;
  int lo;
  float t;
  Nodes(wo.z(), &lo, &t);
  const float phi = RelativePhi(wo, wi);
  float pdf = 0.0f;
  if (t < 1.0f) pdf += (1.0f - t) * NodePdf(lo, wi.z(), phi);
  if (t > 0.0f) pdf += t * NodePdf(lo + 1, wi.z(), phi);
  return pdf;
}

// --------------------------------------------------------------- MERL I/O ----

namespace {

// Reads the table without building the sampler.
std::shared_ptr<MeasuredBrdf> ReadMerlTable(const std::string& path) {
  const std::string data = ReadFile(path);
  const std::string fix = "give a MERL BRDF file (.binary: 3 int32 dims, then 3 blocks of doubles)";
  if (data.size() < 12) {
    throw Error(
        "MERL BRDF file is too short for its header (" + std::to_string(data.size()) + " bytes)",
        path, fix);
  }
  int32_t dims[3];
  std::memcpy(dims, data.data(), sizeof(dims));
  for (int a = 0; a < 3; ++a) {
    if (dims[a] < 1 || dims[a] > kMaxDim) {
      throw Error("MERL BRDF header has a bad dimension " + std::to_string(dims[a]) +
                      " (expected 1.." + std::to_string(kMaxDim) + ", normally 90 90 180)",
                  path, fix);
    }
  }
  const int64_t n = int64_t{dims[0]} * dims[1] * dims[2];
  if (n > kMaxCells) {
    throw Error("MERL BRDF header declares " + std::to_string(n) + " cells (at most " +
                    std::to_string(kMaxCells) + ")",
                path, fix);
  }
  const int64_t expected = 12 + 3 * n * static_cast<int64_t>(sizeof(double));
  if (static_cast<int64_t>(data.size()) != expected) {
    std::ostringstream os;
    os << "MERL BRDF file has " << data.size() << " bytes, but its header (" << dims[0] << " "
       << dims[1] << " " << dims[2] << ") needs " << expected
       << (static_cast<int64_t>(data.size()) < expected ? " (truncated)" : " (trailing data)");
    throw Error(os.str(), path, fix);
  }
  auto table = std::make_shared<MeasuredBrdf>(dims[0], dims[1], dims[2]);
  const double scale[3] = {MeasuredBrdf::kScaleR, MeasuredBrdf::kScaleG, MeasuredBrdf::kScaleB};
  const char* p = data.data() + 12;
  int64_t num_valid = 0;
  for (int ih = 0; ih < dims[0]; ++ih) {
    for (int id = 0; id < dims[1]; ++id) {
      for (int ip = 0; ip < dims[2]; ++ip) {
        const int64_t i = table->CellIndex(ih, id, ip);
        Rgb v;
        for (int ch = 0; ch < 3; ++ch) {
          double x;
          std::memcpy(&x, p + (ch * n + i) * static_cast<int64_t>(sizeof(double)), sizeof(x));
          if (!std::isfinite(x)) {
            throw Error("MERL BRDF file holds a non-finite value (cell " + std::to_string(i) +
                            ", channel " + std::to_string(ch) + ")",
                        path, "the file is corrupt or not a MERL table");
          }
          v[ch] = static_cast<float>(x * scale[ch]);
        }
        table->SetCell(ih, id, ip, v);
        if ((v >= 0.0f).all()) ++num_valid;
      }
    }
  }
  if (num_valid == 0) {
    throw Error("MERL BRDF file has no valid (non-negative) cell", path,
                "the file is corrupt or not a MERL table");
  }
  return table;
}

}  // namespace

std::shared_ptr<const MeasuredBrdf> MeasuredBrdf::ReadMerl(const std::string& path) {
  std::shared_ptr<MeasuredBrdf> table = ReadMerlTable(path);
  table->BuildSampler();
  return table;
}

void MeasuredBrdf::WriteMerl(const std::string& path) const {
  const int64_t n = num_cells();
  std::string data(static_cast<size_t>(12 + 3 * n * 8), '\0');
  const int32_t dims[3] = {n_[0], n_[1], n_[2]};
  std::memcpy(data.data(), dims, sizeof(dims));
  const double scale[3] = {kScaleR, kScaleG, kScaleB};
  char* p = data.data() + 12;
  for (int64_t i = 0; i < n; ++i) {
    for (int ch = 0; ch < 3; ++ch) {
      const double x =
          valid_[static_cast<size_t>(i)] != 0
              ? static_cast<double>(values_[static_cast<size_t>(3 * i + ch)]) / scale[ch]
              : -1.0;
      std::memcpy(p + (ch * n + i) * 8, &x, sizeof(x));
    }
  }
  WriteFileAtomic(path, data);
}

// --------------------------------------------------------------- CSV I/O ----

namespace {

std::string_view Trim(std::string_view s) {
  while (!s.empty() && std::isspace(static_cast<unsigned char>(s.front()))) s.remove_prefix(1);
  while (!s.empty() && std::isspace(static_cast<unsigned char>(s.back()))) s.remove_suffix(1);
  return s;
}

bool ParseNumber(std::string_view s, double* out) {
  s = Trim(s);
  if (!s.empty() && s.front() == '+') s.remove_prefix(1);
  if (s.empty()) return false;
  const auto [end, ec] = std::from_chars(s.data(), s.data() + s.size(), *out);
  return ec == std::errc() && end == s.data() + s.size();
}

}  // namespace

std::vector<BrdfMeasurement> ReadBrdfCsv(const std::string& path) {
  const std::string text = ReadFile(path);
  std::vector<BrdfMeasurement> out;
  const std::string fix =
      "write rows theta_i, phi_i, theta_o, phi_o (degrees), then value or r, g, b";
  int line_no = 0;
  int columns = 0;  // of the first data row; every row must match
  bool seen_content = false;
  size_t pos = 0;
  while (pos <= text.size()) {
    size_t end = text.find('\n', pos);
    if (end == std::string::npos) end = text.size();
    std::string_view line = Trim(std::string_view(text).substr(pos, end - pos));
    pos = end + 1;
    ++line_no;
    if (line.empty() || line.front() == '#') {
      if (end == text.size()) break;
      continue;
    }
    const std::string where = path + ":" + std::to_string(line_no);
    std::vector<std::string_view> fields;
    size_t start = 0;
    while (true) {
      const size_t comma = line.find(',', start);
      fields.push_back(line.substr(start, comma == std::string_view::npos ? comma : comma - start));
      if (comma == std::string_view::npos) break;
      start = comma + 1;
    }
    double v[7];
    const bool first = !seen_content;
    seen_content = true;
    if (!ParseNumber(fields[0], &v[0])) {
      // The first line may be a header of names.
      if (first) continue;
      throw Error("not a number: '" + std::string(Trim(fields[0])) + "'", where, fix);
    }
    if (fields.size() != 5 && fields.size() != 7) {
      throw Error("expected 5 or 7 comma-separated columns, got " + std::to_string(fields.size()),
                  where, fix);
    }
    if (columns == 0) columns = static_cast<int>(fields.size());
    if (static_cast<int>(fields.size()) != columns) {
      throw Error("row has " + std::to_string(fields.size()) + " columns, earlier rows " +
                      std::to_string(columns),
                  where, "give every row the same columns");
    }
    for (size_t f = 1; f < fields.size(); ++f) {
      if (!ParseNumber(fields[f], &v[f])) {
        throw Error("not a number in column " + std::to_string(f + 1) + ": '" +
                        std::string(Trim(fields[f])) + "'",
                    where, fix);
      }
    }
    for (size_t f = 0; f < fields.size(); ++f) {
      if (!std::isfinite(v[f])) {
        throw Error("non-finite value in column " + std::to_string(f + 1), where, fix);
      }
    }
    for (int f : {0, 2}) {
      if (v[f] < 0.0 || v[f] > 90.0) {
        throw Error(std::string(f == 0 ? "theta_i" : "theta_o") + " = " + std::to_string(v[f]) +
                        " is outside [0, 90] degrees",
                    where, "give polar angles from the normal, in degrees");
      }
    }
    BrdfMeasurement m;
    const double deg = kPiD / 180.0;
    m.wi = SphericalDirection(static_cast<float>(std::sin(v[0] * deg)),
                              static_cast<float>(std::cos(v[0] * deg)),
                              static_cast<float>(v[1] * deg));
    m.wo = SphericalDirection(static_cast<float>(std::sin(v[2] * deg)),
                              static_cast<float>(std::cos(v[2] * deg)),
                              static_cast<float>(v[3] * deg));
    for (int ch = 0; ch < 3; ++ch) {
      const double x = columns == 5 ? v[4] : v[4 + ch];
      if (x < 0.0) {
        throw Error("negative BRDF value " + std::to_string(x), where,
                    "give f in 1/sr, ≥ 0 (leave unmeasured angles out)");
      }
      m.value[ch] = static_cast<float>(x);
    }
    out.push_back(m);
    if (end == text.size()) break;
  }
  return out;
}

void WriteBrdfCsv(const std::string& path, const std::vector<BrdfMeasurement>& samples) {
  std::ostringstream os;
  os.precision(9);
  os << "theta_i,phi_i,theta_o,phi_o,r,g,b\n";
  const double rad = 180.0 / kPiD;
  const auto angles = [&](const Vec3f& w) {
    const double theta = std::acos(std::clamp(static_cast<double>(w.z()), -1.0, 1.0)) * rad;
    return std::pair<double, double>(theta, static_cast<double>(SphericalPhi(w)) * rad);
  };
  for (const BrdfMeasurement& m : samples) {
    const auto [ti, pi] = angles(m.wi);
    const auto [to, po] = angles(m.wo);
    os << ti << ',' << pi << ',' << to << ',' << po << ',' << m.value[0] << ',' << m.value[1] << ','
       << m.value[2] << '\n';
  }
  WriteFileAtomic(path, os.str());
}

// ------------------------------------------------------------- resampling ----

namespace {

// The Euclidean embedding of half / difference angles used for neighbours.
Vec3f Embed(const HalfDiffCoords& c) {
  return Vec3f(c.theta_h, c.theta_d * std::cos(2.0f * c.phi_d),
               c.theta_d * std::sin(2.0f * c.phi_d));
}

// A uniform grid over the embedded samples for radius-bounded k-NN queries.
class SampleGrid {
 public:
  SampleGrid(const std::vector<Vec3f>& points, float cell) : points_(points), cell_(cell) {
    lo_ = Vec3f(-0.01f, -kHalfPi - 0.01f, -kHalfPi - 0.01f);
    // Every embedded coordinate is at most pi / 2.
    const float hi = kHalfPi + 0.01f;
    for (int a = 0; a < 3; ++a) {
      dims_[a] = std::max(1, static_cast<int>(std::ceil((hi - lo_[a]) / cell_)));
    }
    std::vector<int> counts(static_cast<size_t>(dims_[0] * dims_[1] * dims_[2]) + 1, 0);
    for (const Vec3f& p : points_) ++counts[static_cast<size_t>(CellOf(p)) + 1];
    for (size_t i = 1; i < counts.size(); ++i) counts[i] += counts[i - 1];
    start_ = counts;
    order_.resize(points_.size());
    for (size_t i = 0; i < points_.size(); ++i) {
      order_[static_cast<size_t>(counts[static_cast<size_t>(CellOf(points_[i]))]++)] =
          static_cast<int>(i);
    }
  }

  // Up to `k` nearest points within `radius` of q: their indices and squared
  // distances, nearest first. Returns how many.
  int Nearest(const Vec3f& q, int k, float radius, int* idx, float* d2) const {
    int found = 0;
    int c[3];
    for (int a = 0; a < 3; ++a) c[a] = Coord(q, a);
    const int max_shell = static_cast<int>(std::ceil(radius / cell_)) + 1;
    const float r2 = radius * radius;
    for (int s = 0; s <= max_shell; ++s) {
      for (int x = c[0] - s; x <= c[0] + s; ++x) {
        if (x < 0 || x >= dims_[0]) continue;
        for (int y = c[1] - s; y <= c[1] + s; ++y) {
          if (y < 0 || y >= dims_[1]) continue;
          for (int z = c[2] - s; z <= c[2] + s; ++z) {
            if (z < 0 || z >= dims_[2]) continue;
            const int cheb = std::max({std::abs(x - c[0]), std::abs(y - c[1]), std::abs(z - c[2])});
            if (cheb != s) continue;
            const int cell = (x * dims_[1] + y) * dims_[2] + z;
            for (int j = start_[static_cast<size_t>(cell)];
                 j < start_[static_cast<size_t>(cell) + 1]; ++j) {
              const int pi = order_[static_cast<size_t>(j)];
              const float dd = (points_[static_cast<size_t>(pi)] - q).squaredNorm();
              if (dd > r2 || (found == k && dd >= d2[k - 1])) continue;
              // Insert, keeping the list sorted.
              int pos = found < k ? found++ : k - 1;
              while (pos > 0 && d2[pos - 1] > dd) {
                d2[pos] = d2[pos - 1];
                idx[pos] = idx[pos - 1];
                --pos;
              }
              d2[pos] = dd;
              idx[pos] = pi;
            }
          }
        }
      }
      // Points not yet visited are at least s·cell away.
      const float bound = static_cast<float>(s) * cell_;
      if (found == k && d2[k - 1] <= bound * bound) break;
      if (bound > radius) break;
    }
    return found;
  }

 private:
  int Coord(const Vec3f& p, int a) const {
    return std::clamp(static_cast<int>((p[a] - lo_[a]) / cell_), 0, dims_[a] - 1);
  }
  int CellOf(const Vec3f& p) const {
    return (Coord(p, 0) * dims_[1] + Coord(p, 1)) * dims_[2] + Coord(p, 2);
  }

  const std::vector<Vec3f>& points_;
  float cell_;
  Vec3f lo_;
  int dims_[3];
  std::vector<int> start_, order_;
};

}  // namespace

std::shared_ptr<MeasuredBrdf> MeasuredBrdf::Resample(const std::vector<BrdfMeasurement>& samples,
                                                     const CsvResampleOptions& options,
                                                     const std::string& where) {
  options.Check();
  if (static_cast<int>(samples.size()) < options.min_samples) {
    throw Error("too few BRDF measurements to build a table: " + std::to_string(samples.size()) +
                    " (need at least " + std::to_string(options.min_samples) + ")",
                where, "measure more directions, spread over the hemisphere");
  }
  std::vector<Vec3f> points;
  points.reserve(samples.size());
  for (const BrdfMeasurement& m : samples) points.push_back(Embed(ToHalfDiff(m.wo, m.wi)));
  const SampleGrid grid(points, options.max_distance / 3.0f);
  auto table =
      std::make_shared<MeasuredBrdf>(options.n_theta_h, options.n_theta_d, options.n_phi_d);
  const int k = options.k_nearest;
  std::vector<int> idx(static_cast<size_t>(k));
  std::vector<float> d2(static_cast<size_t>(k));
  // Keeps an exact hit from dividing by zero while letting it dominate.
  constexpr float kEps2 = 1e-6f;
  int64_t filled = 0;
  for (int ih = 0; ih < options.n_theta_h; ++ih) {
    for (int id = 0; id < options.n_theta_d; ++id) {
      for (int ip = 0; ip < options.n_phi_d; ++ip) {
        const Vec3f q = Embed(table->CellCoords(ih, id, ip));
        const int found = grid.Nearest(q, k, options.max_distance, idx.data(), d2.data());
        if (found == 0) continue;  // far from every sample: stays invalid
        Rgb sum = Rgb::Zero();
        float wsum = 0.0f;
        for (int j = 0; j < found; ++j) {
          const float w = 1.0f / (d2[static_cast<size_t>(j)] + kEps2);
          sum += w * samples[static_cast<size_t>(idx[static_cast<size_t>(j)])].value;
          wsum += w;
        }
        table->SetCell(ih, id, ip, sum / wsum);
        ++filled;
      }
    }
  }
  if (filled == 0) {
    throw Error("no table cell lies within max_distance of a measurement", where,
                "check the angles (degrees) or raise max_distance");
  }
  return table;
}

std::shared_ptr<const MeasuredBrdf> MeasuredBrdf::FromCsv(const std::string& path,
                                                          const CsvResampleOptions& options) {
  std::shared_ptr<MeasuredBrdf> table = Resample(ReadBrdfCsv(path), options, path);
  table->BuildSampler();
  return table;
}

std::shared_ptr<const MeasuredBrdf> MeasuredBrdf::Load(const std::string& path) {
  const std::string ext = Extension(path);
  if (ext == ".csv") return FromCsv(path);
  if (ext == ".binary") return ReadMerl(path);
  throw Error("unknown measured-BRDF file type '" + ext + "'", path,
              "give a MERL table (.binary) or a CSV of measurements (.csv)");
}

// ---------------------------------------------------- brdf_measurement.h ----

std::vector<BrdfMeasurement> ReadBrdfMeasurements(const std::string& path, int max_samples) {
  const std::string ext = Extension(path);
  if (ext == ".csv") return ReadBrdfCsv(path);
  if (ext != ".binary") {
    throw Error("unknown BRDF measurement file type '" + ext + "'", path,
                "give a MERL table (.binary) or a CSV of measurements (.csv)");
  }
  const std::shared_ptr<const MeasuredBrdf> table = ReadMerlTable(path);
  // Valid cells whose directions both lie above the horizon.
  std::vector<int> cells;
  for (int ih = 0; ih < table->n_theta_h(); ++ih) {
    for (int id = 0; id < table->n_theta_d(); ++id) {
      for (int ip = 0; ip < table->n_phi_d(); ++ip) {
        if (!table->CellValid(ih, id, ip)) continue;
        Vec3f wo, wi;
        FromHalfDiff(table->CellCoords(ih, id, ip), &wo, &wi);
        if (wo.z() <= 1e-4f || wi.z() <= 1e-4f) continue;
        cells.push_back(table->CellIndex(ih, id, ip));
      }
    }
  }
  const size_t count = cells.size();
  const size_t take = max_samples > 0 ? std::min(count, static_cast<size_t>(max_samples)) : count;
  std::vector<BrdfMeasurement> out;
  out.reserve(take);
  const int nd = table->n_theta_d(), np = table->n_phi_d();
  for (size_t j = 0; j < take; ++j) {
    // Evenly spread over the valid cells (all of them when take == count).
    const size_t pick = take == count ? j : static_cast<size_t>((j + 0.5) * count / take);
    const int cell = cells[pick];
    const int ip = cell % np, id = (cell / np) % nd, ih = cell / (np * nd);
    BrdfMeasurement m;
    FromHalfDiff(table->CellCoords(ih, id, ip), &m.wo, &m.wi);
    m.value = table->Cell(ih, id, ip);
    out.push_back(m);
  }
  return out;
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
