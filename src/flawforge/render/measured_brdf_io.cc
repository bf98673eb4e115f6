// Measured BRDF files: the MERL binary format and CSVs of scattered
// measurements (measured_brdf.h), loading by extension, and the measurement
// readers of brdf_measurement.h.
#include <algorithm>
#include <bit>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <memory>
#include <numbers>
#include <sstream>
#include <string>
#include <string_view>
#include <vector>

#include "flawforge/render/brdf_measurement.h"
#include "flawforge/render/measured_brdf.h"
#include "flawforge/render/measured_brdf_internal.h"
#include "flawforge/util/error.h"
#include "flawforge/util/file.h"

namespace flawforge::render {

static_assert(std::endian::native == std::endian::little,
              "the MERL reader assumes a little-endian host, as the format");

namespace {

using measured_internal::kMaxCells;
using measured_internal::kMaxDim;

constexpr double kPiD = std::numbers::pi;

std::string Lower(std::string s) {
  for (char& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

std::string Extension(const std::string& path) {
  return Lower(std::filesystem::path(path).extension().string());
}

// --------------------------------------------------------------- MERL I/O ----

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

}  // namespace flawforge::render
