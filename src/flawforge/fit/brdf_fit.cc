#include "flawforge/fit/brdf_fit.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <limits>
#include <nlohmann/json.hpp>
#include <nlopt.hpp>
#include <sstream>

#include "flawforge/render/material_io.h"
#include "flawforge/util/error.h"
#include "flawforge/util/file.h"
#include "flawforge/util/log.h"
#include "flawforge/util/rng.h"

namespace flawforge::fit {

using render::BrdfMeasurement;
using render::Material;
using render::MaterialType;
using render::Rgb;
using render::Vec2f;
using render::Vec3f;

namespace fs = std::filesystem;

BrdfModel ParseBrdfModel(const std::string& name) {
  for (BrdfModel m :
       {BrdfModel::kPrincipled, BrdfModel::kGgx, BrdfModel::kLafortune, BrdfModel::kWard}) {
    if (name == BrdfModelName(m)) return m;
  }
  throw Error("unknown BRDF model '" + name + "'", "--model",
              "use one of principled, ggx, lafortune, ward");
}

const char* BrdfModelName(BrdfModel model) {
  switch (model) {
    case BrdfModel::kPrincipled:
      return "principled";
    case BrdfModel::kGgx:
      return "ggx";
    case BrdfModel::kLafortune:
      return "lafortune";
    case BrdfModel::kWard:
      return "ward";
  }
  return "?";
}

BrdfMetric ParseBrdfMetric(const std::string& name) {
  if (name == "log") return BrdfMetric::kLog;
  if (name == "cosine") return BrdfMetric::kCosine;
  throw Error("unknown fit metric '" + name + "'", "--metric", "use log or cosine");
}

const char* BrdfMetricName(BrdfMetric metric) {
  return metric == BrdfMetric::kLog ? "log" : "cosine";
}

void BrdfFitOptions::Check() const {
  FF_CHECK_OPTION(lafortune_lobes >= 1 && lafortune_lobes <= render::kMaxLafortuneLobes,
                  "lafortune_lobes", "use 1 to 3 lobes");
  FF_CHECK_OPTION(max_samples >= 0, "max_samples", "use 0 (all) or a positive count");
  FF_CHECK_OPTION(num_starts >= 0 && num_starts <= 1000, "num_starts", "use 0 to 1000 starts");
  FF_CHECK_OPTION(start_evaluations >= 10, "start_evaluations", "use at least 10");
  FF_CHECK_OPTION(polish_evaluations >= 10, "polish_evaluations", "use at least 10");
}

void FitBrdfCommandOptions::Check() const {
  FF_CHECK_OPTION(!input.empty(), "input", "give the measurements or a material file");
  FF_CHECK_OPTION(!output.empty(), "output", "give the material file to write with -o");
  fit.Check();
}

// ------------------------------------------------------------- measurements ----

std::vector<BrdfMeasurement> SelectMeasurements(const std::vector<BrdfMeasurement>& in,
                                                int max_samples) {
  std::vector<BrdfMeasurement> valid;
  valid.reserve(in.size());
  for (BrdfMeasurement m : in) {
    if (!m.wi.allFinite() || !m.wo.allFinite() || !m.value.allFinite()) continue;
    if ((m.value < 0.0f).any()) continue;
    const float li = m.wi.norm(), lo = m.wo.norm();
    if (!(li > 0.5f && lo > 0.5f && li < 2.0f && lo < 2.0f)) continue;  // not directions
    m.wi /= li;
    m.wo /= lo;
    if (m.wi.z() <= 1e-4f || m.wo.z() <= 1e-4f) continue;
    valid.push_back(m);
  }
  if (max_samples <= 0 || valid.size() <= static_cast<size_t>(max_samples)) return valid;
  // An even stride keeps the reader's spread over the domain.
  std::vector<BrdfMeasurement> out;
  out.reserve(static_cast<size_t>(max_samples));
  const double step = static_cast<double>(valid.size()) / max_samples;
  for (int i = 0; i < max_samples; ++i) {
    out.push_back(valid[static_cast<size_t>((i + 0.5) * step)]);
  }
  return out;
}

double BrdfFitError(const render::Bsdf& bsdf, const std::vector<BrdfMeasurement>& measurements,
                    BrdfMetric metric) {
  if (measurements.empty()) return 0.0;
  double sum = 0.0;
  for (const BrdfMeasurement& m : measurements) {
    const Eigen::Array3d f = bsdf.Eval(m.wo, m.wi).cast<double>();
    const Eigen::Array3d v = m.value.cast<double>();
    const double c = m.wi.z();
    if (metric == BrdfMetric::kLog) {
      sum += ((f * c).log1p() - (v * c).log1p()).square().sum();
    } else {
      sum += ((f - v) * c).square().sum();
    }
  }
  return sum / (3.0 * static_cast<double>(measurements.size()));
}

Eigen::Array3d BrdfRmsRelativeError(const render::Bsdf& bsdf,
                                    const std::vector<BrdfMeasurement>& measurements) {
  Eigen::Array3d num = Eigen::Array3d::Zero(), den = Eigen::Array3d::Zero();
  for (const BrdfMeasurement& m : measurements) {
    const Eigen::Array3d f = bsdf.Eval(m.wo, m.wi).cast<double>();
    const Eigen::Array3d v = m.value.cast<double>();
    const double c = m.wi.z();
    num += c * (f - v).square();
    den += c * v.square();
  }
  Eigen::Array3d out;
  for (int ch = 0; ch < 3; ++ch) {
    out[ch] = den[ch] > 0.0 ? std::sqrt(num[ch] / den[ch]) : (num[ch] > 0.0 ? 1.0 : 0.0);
  }
  return out;
}

std::vector<BrdfMeasurement> SampleMaterialBrdf(const Material& material, int num_samples) {
  FF_CHECK(num_samples > 0);
  const render::Bsdf bsdf = render::MakeBsdf(material);
  // wo on an n × n grid (uniform in solid angle, θo ≤ 87°), 2·half wi each.
  const int half_side = num_samples >= 128 ? 4 : 2;
  const int half = half_side * half_side;
  const int n_wo =
      std::max(2, static_cast<int>(std::lround(std::sqrt(num_samples / (2.0 * half)))));
  const float min_cos = std::cos(87.0f * render::kPi / 180.0f);
  Rng rng(0x6272646669740001ull, 0, Stream::kUser);  // fixed: conversion is a pure function
  std::vector<BrdfMeasurement> out;
  out.reserve(static_cast<size_t>(n_wo) * n_wo * 2 * half);
  for (int io = 0; io < n_wo * n_wo; ++io) {
    const Vec2f uo = render::StratifiedSample2D(io, n_wo, n_wo, Vec2f(0.5f, 0.5f));
    const float z = min_cos + (1.0f - min_cos) * uo.x();
    const Vec3f wo =
        render::SphericalDirection(render::SafeSqrt(1.0f - z * z), z, 2.0f * render::kPi * uo.y());
    for (int k = 0; k < 2 * half; ++k) {
      const Vec2f u = render::StratifiedSample2D(k % half, half_side, half_side,
                                                 Vec2f(rng.UniformF(), rng.UniformF()));
      Vec3f wi;
      if (k < half) {
        wi = render::SampleCosineHemisphere(u);
      } else {
        const float uc = (static_cast<float>(k - half) + 0.5f) / static_cast<float>(half);
        const render::BsdfSample s = bsdf.Sample(wo, u, uc);
        if (!s.valid()) continue;
        wi = s.wi;
      }
      if (wi.z() <= 1e-3f) continue;
      const Rgb f = bsdf.Eval(wo, wi);
      if (!f.allFinite()) continue;
      out.push_back({wi, wo, f});
    }
  }
  return out;
}

std::vector<BrdfMeasurement> LoadBrdfMeasurements(const std::string& path, int max_samples) {
  std::error_code ec;
  if (!fs::is_regular_file(path, ec)) {
    throw Error("BRDF measurements not found", path,
                "give a MERL .binary table, a .csv of samples or a material .yaml");
  }
  std::string ext = fs::path(path).extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  if (ext == ".yaml" || ext == ".yml") {
    const render::MaterialFile file = render::LoadMaterialFile(path);
    return SampleMaterialBrdf(file.material, max_samples > 0 ? max_samples : 4000);
  }
  return render::ReadBrdfMeasurements(path, max_samples);
}

// -------------------------------------------------------------------- fitting ----

namespace {

// One searched scalar: a float inside the work material, mapped from [0, 1].
struct Coordinate {
  std::string name;
  float* value = nullptr;
  float min = 0.0f, max = 1.0f;
  bool log_scale = false;

  float Decode(double x) const {
    const double t = std::clamp(x, 0.0, 1.0);
    if (log_scale) return static_cast<float>(min * std::pow(double{max} / min, t));
    return static_cast<float>(min + t * (max - min));
  }
  double Encode(float v) const {
    const float c = std::clamp(v, min, max);
    if (log_scale) return std::log(double{c} / min) / std::log(double{max} / min);
    return max > min ? (c - min) / double{max - min} : 0.0;
  }
};

// The model's starting material (a plausible middle of its space).
Material StartMaterial(const BrdfFitOptions& o) {
  Material m;
  switch (o.model) {
    case BrdfModel::kPrincipled:
      m.type = MaterialType::kPrincipled;
      m.base_color = Rgb::Constant(0.5f);
      m.metallic = 0.5f;
      m.roughness = 0.4f;
      break;
    case BrdfModel::kGgx:
      m.type = MaterialType::kConductor;
      m.conductor_use_ior = false;
      m.conductor_f0 = Rgb::Constant(0.6f);
      m.specular_tint = Rgb::Constant(1.0f);  // f82 = 1: Schlick
      m.roughness = 0.4f;
      break;
    case BrdfModel::kWard:
      m.type = MaterialType::kWard;
      m.base_color = Rgb::Constant(0.3f);
      m.ward_ks = Rgb::Constant(0.2f);
      m.ward_alpha_x = m.ward_alpha_y = 0.15f;
      break;
    case BrdfModel::kLafortune:
      m.type = MaterialType::kLafortune;
      m.base_color = Rgb::Constant(0.2f);
      m.lafortune_num_lobes = o.lafortune_lobes;
      for (int j = 0; j < o.lafortune_lobes; ++j) {
        render::LafortuneLobe& l = m.lafortune_lobes[j];
        l.cx = l.cy = -1.0f;
        l.cz = 1.0f;
        l.n = 20.0f * std::pow(8.0f, static_cast<float>(j));  // 20, 160, 1280
        l.rho = Rgb::Constant(0.6f / static_cast<float>(o.lafortune_lobes));
      }
      break;
  }
  return m;
}

// Which of Material::Params() the model fits, as unit-cube coordinates.
std::vector<Coordinate> Coordinates(Material* m, const BrdfFitOptions& o) {
  std::vector<std::string> names;
  switch (o.model) {
    case BrdfModel::kPrincipled:
      names = {"base_color", "metallic", "roughness", "specular_ior_level"};
      break;
    case BrdfModel::kGgx:
      names = {"f0", "roughness"};
      break;
    case BrdfModel::kWard:
    case BrdfModel::kLafortune:
      break;  // all of them
  }
  if (o.anisotropic && (o.model == BrdfModel::kPrincipled || o.model == BrdfModel::kGgx)) {
    names.push_back("anisotropic");
    names.push_back("anisotropic_rotation");
  }
  std::vector<Coordinate> out;
  for (const render::MaterialParam& p : m->Params()) {
    if (!names.empty() && std::find(names.begin(), names.end(), p.name) == names.end()) continue;
    const bool log_scale = p.name == "alpha_x" || p.name == "alpha_y" ||
                           (p.name.size() > 2 && p.name.compare(p.name.size() - 2, 2, ".n") == 0);
    for (int i = 0; i < p.size; ++i) {
      Coordinate c;
      c.name = p.size == 1 ? p.name : p.name + "[" + std::to_string(i) + "]";
      c.value = p.value + i;
      c.min = p.min;
      c.max = p.name == "anisotropic_rotation" ? 0.5f : p.max;  // a lobe repeats after ½ turn
      c.log_scale = log_scale;
      out.push_back(c);
    }
  }
  return out;
}

// Scales diffuse + specular down to ≤ 1 per channel (Ward, Lafortune).
void ConserveEnergy(Material* m) {
  if (m->type != MaterialType::kWard && m->type != MaterialType::kLafortune) return;
  for (int ch = 0; ch < 3; ++ch) {
    float sum = m->base_color[ch];
    if (m->type == MaterialType::kWard) {
      sum += m->ward_ks[ch];
    } else {
      for (int j = 0; j < m->lafortune_num_lobes; ++j) sum += m->lafortune_lobes[j].rho[ch];
    }
    if (sum <= 1.0f) continue;
    const float s = 1.0f / sum * (1.0f - 1e-6f);
    m->base_color[ch] *= s;
    m->ward_ks[ch] *= s;
    for (auto& l : m->lafortune_lobes) l.rho[ch] *= s;
  }
}

// The objective over unit-cube coordinates, keeping the best point seen (so
// that a stop by NLopt's round-off guard loses nothing).
class Objective {
 public:
  Objective(const std::vector<BrdfMeasurement>& data, BrdfMetric metric, Material work,
            const BrdfFitOptions& options)
      : data_(data), metric_(metric), work_(std::move(work)) {
    coords_ = Coordinates(&work_, options);
  }
  Objective(const Objective&) = delete;
  Objective& operator=(const Objective&) = delete;

  int dims() const { return static_cast<int>(coords_.size()); }
  const std::vector<Coordinate>& coords() const { return coords_; }

  // The material at unit-cube point x.
  Material At(const std::vector<double>& x) {
    for (size_t i = 0; i < coords_.size(); ++i) *coords_[i].value = coords_[i].Decode(x[i]);
    ConserveEnergy(&work_);
    return work_;
  }
  std::vector<double> Encode() const {
    std::vector<double> x(coords_.size());
    for (size_t i = 0; i < coords_.size(); ++i) x[i] = coords_[i].Encode(*coords_[i].value);
    return x;
  }
  double operator()(const std::vector<double>& x) {
    ++evaluations_;
    const double e = BrdfFitError(render::MakeBsdf(At(x)), data_, metric_);
    if (!std::isfinite(e)) return 1e30;
    if (e < best_) {
      best_ = e;
      best_x_ = x;
    }
    return e;
  }
  void ResetBest() { best_ = std::numeric_limits<double>::infinity(); }
  double best() const { return best_; }
  const std::vector<double>& best_x() const { return best_x_; }
  int evaluations() const { return evaluations_; }

 private:
  const std::vector<BrdfMeasurement>& data_;
  BrdfMetric metric_;
  Material work_;
  std::vector<Coordinate> coords_;
  double best_ = std::numeric_limits<double>::infinity();
  std::vector<double> best_x_;
  int evaluations_ = 0;
};

double NloptObjective(const std::vector<double>& x, std::vector<double>& /*grad*/, void* data) {
  return (*static_cast<Objective*>(data))(x);
}

// BOBYQA from x0 for at most `max_eval` evaluations; the best point and value.
std::pair<std::vector<double>, double> LocalSearch(Objective* obj, const std::vector<double>& x0,
                                                   int max_eval, double step, double xtol) {
  const int n = obj->dims();
  nlopt::opt opt(nlopt::LN_BOBYQA, static_cast<unsigned>(n));
  opt.set_lower_bounds(std::vector<double>(n, 0.0));
  opt.set_upper_bounds(std::vector<double>(n, 1.0));
  opt.set_min_objective(NloptObjective, obj);
  opt.set_maxeval(max_eval);
  opt.set_xtol_rel(xtol);
  opt.set_ftol_rel(1e-12);
  // BOBYQA's first simplex must fit inside the box around x0.
  std::vector<double> steps(n);
  for (int i = 0; i < n; ++i) {
    steps[i] = std::min(step, std::max(std::max(x0[i], 1.0 - x0[i]) * 0.9, 1e-3));
  }
  opt.set_initial_step(steps);
  obj->ResetBest();
  std::vector<double> x = x0;
  double f = 0.0;
  try {
    opt.optimize(x, f);
  } catch (const std::exception& e) {
    // Round-off limited or similar: the best point seen stands.
    FF_LOG(Debug) << "fit-brdf: BOBYQA stopped: " << e.what();
  }
  if (obj->best_x().empty()) return {x0, (*obj)(x0)};
  return {obj->best_x(), obj->best()};
}

}  // namespace

BrdfFitResult FitBrdf(const std::vector<BrdfMeasurement>& measurements,
                      const BrdfFitOptions& options) {
  options.Check();
  const auto t0 = std::chrono::steady_clock::now();
  const std::vector<BrdfMeasurement> data = SelectMeasurements(measurements, options.max_samples);
  if (data.empty()) {
    throw Error("no valid BRDF measurement among " + std::to_string(measurements.size()),
                "fit-brdf input",
                "give measurements with both directions above the surface and finite values ≥ 0");
  }
  Objective obj(data, options.metric, StartMaterial(options), options);
  const int n = obj.dims();

  // Starts: the model's own, then random points of the unit cube.
  std::vector<std::vector<double>> starts = {obj.Encode()};
  Rng rng(options.seed, 0, static_cast<uint32_t>(Stream::kUser) + 17);
  for (int s = 0; s < options.num_starts; ++s) {
    std::vector<double> x(n);
    for (double& v : x) v = 0.05 + 0.9 * rng.Uniform();
    starts.push_back(std::move(x));
  }
  std::vector<std::pair<double, std::vector<double>>> found;
  for (const auto& x0 : starts) {
    auto [x, f] = LocalSearch(&obj, x0, options.start_evaluations, 0.15, 1e-4);
    found.emplace_back(f, std::move(x));
  }
  std::stable_sort(found.begin(), found.end(),
                   [](const auto& a, const auto& b) { return a.first < b.first; });
  found.resize(std::min<size_t>(found.size(), 3));
  std::vector<double> best_x = found.front().second;
  double best_f = found.front().first;
  for (const auto& [f0, x0] : found) {
    auto [x, f] = LocalSearch(&obj, x0, options.polish_evaluations, 0.02, 1e-8);
    if (f < best_f) {
      best_f = f;
      best_x = x;
    }
  }

  BrdfFitResult r;
  r.material = obj.At(best_x);
  const render::Bsdf bsdf = render::MakeBsdf(r.material);
  r.error = BrdfFitError(bsdf, data, options.metric);
  r.rms_relative_error = BrdfRmsRelativeError(bsdf, data);
  r.evaluations = obj.evaluations();
  r.num_samples = static_cast<int>(data.size());
  r.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return r;
}

// ------------------------------------------------------------------ command ----

namespace {

nlohmann::json ParamsJson(Material material) {
  nlohmann::json j = nlohmann::json::object();
  for (const render::MaterialParam& p : material.Params()) {
    if (p.size == 1) {
      j[p.name] = *p.value;
    } else {
      j[p.name] = std::vector<float>(p.value, p.value + p.size);
    }
  }
  return j;
}

}  // namespace

BrdfFitResult RunFitBrdf(const FitBrdfCommandOptions& options) {
  options.Check();
  const std::vector<BrdfMeasurement> measurements =
      LoadBrdfMeasurements(options.input, options.fit.max_samples);
  BrdfFitResult r;
  try {
    r = FitBrdf(measurements, options.fit);
  } catch (const Error& e) {
    throw e.WithWhere(options.input);
  }
  const Eigen::Array3d& rel = r.rms_relative_error;
  std::ostringstream comment;
  comment << "written by flawforge fit-brdf from " << fs::path(options.input).filename().string()
          << "\nmodel " << BrdfModelName(options.fit.model) << ", metric "
          << BrdfMetricName(options.fit.metric) << ": error " << r.error
          << ", RMS relative error (r, g, b) " << rel[0] << ", " << rel[1] << ", " << rel[2] << "\n"
          << r.num_samples << " samples, " << r.evaluations << " evaluations";
  render::WriteMaterialFile(options.output, r.material, render::TextureOptions{}, comment.str());
  if (!options.report.empty()) {
    const nlohmann::json report = {
        {"input", options.input},
        {"output", options.output},
        {"model", BrdfModelName(options.fit.model)},
        {"material_type",
         options.fit.model == BrdfModel::kGgx ? "conductor" : BrdfModelName(options.fit.model)},
        {"metric", BrdfMetricName(options.fit.metric)},
        {"error", r.error},
        {"rms_relative_error", {rel[0], rel[1], rel[2]}},
        {"num_samples", r.num_samples},
        {"num_measurements", measurements.size()},
        {"evaluations", r.evaluations},
        {"seconds", r.seconds},
        {"parameters", ParamsJson(r.material)}};
    WriteFileAtomic(options.report, report.dump(2) + "\n");
  }
  return r;
}

}  // namespace flawforge::fit
