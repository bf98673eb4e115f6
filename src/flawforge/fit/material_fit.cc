#include "flawforge/fit/material_fit.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <exception>
#include <nlohmann/json.hpp>
#include <nlopt.hpp>
#include <set>

#include "flawforge/image/io.h"
#include "flawforge/render/aov.h"
#include "flawforge/render/integrator.h"
#include "flawforge/render/material_io.h"
#include "flawforge/render/sensor.h"
#include "flawforge/util/error.h"
#include "flawforge/util/file.h"
#include "flawforge/util/log.h"
#include "flawforge/util/thread_pool.h"

namespace flawforge::fit {
namespace {

using Clock = std::chrono::steady_clock;

const std::vector<std::string> kGlobalMethods = {"crs2_lm", "direct_l", "none"};
const std::vector<std::string> kLocalMethods = {"bobyqa", "neldermead", "none"};

bool Contains(const std::vector<std::string>& v, const std::string& s) {
  return std::find(v.begin(), v.end(), s) != v.end();
}

std::string Join(const std::vector<std::string>& v) {
  std::string out;
  for (const auto& s : v) out += (out.empty() ? "" : ", ") + s;
  return out;
}

double Seconds(Clock::time_point since) {
  return std::chrono::duration<double>(Clock::now() - since).count();
}

// One fitted parameter: where it is in Material::Params() and its bounds.
struct ParamSlot {
  std::string name;
  size_t index = 0;  // in Material::Params()
  int size = 1;
  double min = 0.0, max = 1.0;
};

// Resolves `options.params` against `material` (Check() has passed).
std::vector<ParamSlot> ResolveParams(render::Material& material,
                                     const MaterialFitOptions& options) {
  const std::vector<render::MaterialParam> all = material.Params();
  std::vector<ParamSlot> slots;
  for (const std::string& name : options.params) {
    for (size_t i = 0; i < all.size(); ++i) {
      if (all[i].name != name) continue;
      ParamSlot s{name, i, all[i].size, all[i].min, all[i].max};
      const auto b = options.bounds.find(name);
      if (b != options.bounds.end()) {
        s.min = b->second.first;
        s.max = b->second.second;
      }
      slots.push_back(s);
    }
  }
  return slots;
}

// `material` with the parameters set from x ∈ [0, 1]^n (normalised to the bounds).
render::Material Apply(const render::Material& base, const std::vector<ParamSlot>& slots,
                       const double* x) {
  render::Material m = base;
  std::vector<render::MaterialParam> all = m.Params();
  size_t k = 0;
  for (const ParamSlot& s : slots) {
    for (int c = 0; c < s.size; ++c, ++k) {
      const double t = std::clamp(x[k], 0.0, 1.0);
      all[s.index].value[c] = static_cast<float>(s.min + t * (s.max - s.min));
    }
  }
  return m;
}

// The normalised coordinates of `material`'s values (clamped into the bounds).
std::vector<double> Normalise(render::Material material, const std::vector<ParamSlot>& slots) {
  std::vector<render::MaterialParam> all = material.Params();
  std::vector<double> x;
  for (const ParamSlot& s : slots) {
    for (int c = 0; c < s.size; ++c) {
      const double v = all[s.index].value[c];
      x.push_back(std::clamp((v - s.min) / (s.max - s.min), 0.0, 1.0));
    }
  }
  return x;
}

std::vector<std::string> ValueNames(const std::vector<ParamSlot>& slots) {
  static const char* const kRgb[3] = {"r", "g", "b"};
  std::vector<std::string> names;
  for (const ParamSlot& s : slots) {
    for (int c = 0; c < s.size; ++c) {
      names.push_back(s.size == 3   ? s.name + "." + kRgb[c]
                      : s.size == 1 ? s.name
                                    : s.name + "." + std::to_string(c));
    }
  }
  return names;
}

std::vector<double> Values(render::Material material, const std::vector<ParamSlot>& slots) {
  std::vector<render::MaterialParam> all = material.Params();
  std::vector<double> v;
  for (const ParamSlot& s : slots) {
    for (int c = 0; c < s.size; ++c) v.push_back(all[s.index].value[c]);
  }
  return v;
}

// Renders for a material and scores them: the objective.
class Evaluator {
 public:
  Evaluator(const render::BuiltScene& built, const render::IntegratorOptions& integrator,
            const render::SensorOptions& sensor, ThreadPool& pool,
            const std::vector<cv::Mat>& photos, const std::vector<cv::Mat>& masks, Loss loss,
            bool exposure)
      : built_(built),
        integrator_(integrator),
        pool_(pool),
        photos_(photos),
        masks_(masks),
        loss_(loss),
        exposure_(exposure),
        sensor_enabled_(sensor.enabled) {
    // A camera records exposure · gain · vignetting times the scene radiance,
    // up to full scale (as render/sensor.h, without noise and quantisation).
    if (!sensor_enabled_) return;
    const int w = photos.front().cols, h = photos.front().rows;
    sensor_scale_.create(h, w, CV_32FC1);
    for (int y = 0; y < h; ++y) {
      for (int x = 0; x < w; ++x) {
        sensor_scale_.at<float>(y, x) = static_cast<float>(
            sensor.exposure * sensor.gain * render::VignettingFactor(sensor, x, y, w, h));
      }
    }
  }

  // One image per photo for `material`, in the photos' channel count (no gain).
  std::vector<cv::Mat> Render(const render::Material& material) const {
    render::RenderedImages r = render::RenderDirect(*built_.scene, *built_.camera, built_.lights,
                                                    material, integrator_, pool_, &built_.textures);
    std::vector<cv::Mat> images;
    if (photos_.size() == r.images.size()) {
      images = std::move(r.images);
    } else {
      // One photo lit by every light of the rig.
      cv::Mat sum = r.images[0].clone();
      for (size_t k = 1; k < r.images.size(); ++k) sum += r.images[k];
      images.push_back(sum);
    }
    for (size_t k = 0; k < images.size(); ++k) {
      cv::Mat im = MatchChannels(images[k], photos_[k].channels());
      if (sensor_enabled_) {
        const cv::Mat scale = im.channels() == 1 ? sensor_scale_ : MatchChannels(sensor_scale_, 3);
        im = im.mul(scale);
      }
      images[k] = im;
    }
    return images;
  }

  struct Score {
    std::vector<double> loss, gain;
    double total = 0.0;
  };

  // Scores `images` (Render's) against the photos; applies the gains to them.
  Score Evaluate(std::vector<cv::Mat>* images) const {
    Score s;
    for (size_t k = 0; k < images->size(); ++k) {
      cv::Mat& im = (*images)[k];
      const double g = exposure_ ? ExposureGain(im, photos_[k], GainMask(k)) : 1.0;
      if (g != 1.0) im *= g;
      // A photo cannot hold more than full scale.
      if (sensor_enabled_) im = cv::min(im, 1.0);
      s.gain.push_back(g);
      s.loss.push_back(ImageLoss(loss_, im, photos_[k], masks_[k], &pool_));
      s.total += s.loss.back();
    }
    return s;
  }

 private:
  // The compared pixels of photo k that are not clipped (they would bias the gain).
  cv::Mat GainMask(size_t k) const {
    cv::Mat peak = photos_[k];
    if (peak.channels() == 3) {
      std::vector<cv::Mat> c;
      cv::split(peak, c);
      peak = cv::max(cv::max(c[0], c[1]), c[2]);
    }
    cv::Mat unclipped = peak < 0.999f;
    if (!masks_[k].empty()) unclipped &= masks_[k];
    // All clipped: fall back to every compared pixel rather than none.
    if (cv::countNonZero(unclipped) == 0) return masks_[k];
    return unclipped;
  }

  const render::BuiltScene& built_;
  const render::IntegratorOptions& integrator_;
  ThreadPool& pool_;
  const std::vector<cv::Mat>& photos_;
  const std::vector<cv::Mat>& masks_;
  Loss loss_;
  bool exposure_;
  bool sensor_enabled_;
  cv::Mat sensor_scale_;  // CV_32FC1 (empty: sensor disabled)
};

// The state NLopt's callback sees: the best point so far and progress.
struct Search {
  const Evaluator* evaluator = nullptr;
  const render::Material* base = nullptr;
  const std::vector<ParamSlot>* slots = nullptr;
  double progress_interval_s = 2.0;
  const char* phase = "";
  int phase_budget = 0;
  int phase_evals = 0;
  int evaluations = 0;
  std::vector<double> best_x;
  double best = HUGE_VAL;
  Clock::time_point start, last_print;
  std::exception_ptr error;
  nlopt::opt* opt = nullptr;

  void Print() {
    const double s = Seconds(start);
    char line[200];
    std::snprintf(line, sizeof(line),
                  "fit-material: %s %d/%d evaluations, best loss %.6g, %.1f renders/s", phase,
                  phase_evals, phase_budget, best, s > 0 ? evaluations / s : 0.0);
    FF_LOG(Info) << line;
    last_print = Clock::now();
  }
};

double Objective(unsigned n, const double* x, double* grad, void* data) {
  (void)grad;  // derivative-free methods only
  auto* search = static_cast<Search*>(data);
  try {
    std::vector<cv::Mat> images =
        search->evaluator->Render(Apply(*search->base, *search->slots, x));
    const double total = search->evaluator->Evaluate(&images).total;
    ++search->evaluations;
    ++search->phase_evals;
    if (total < search->best) {
      search->best = total;
      search->best_x.assign(x, x + n);
    }
    if (search->progress_interval_s > 0 &&
        Seconds(search->last_print) >= search->progress_interval_s) {
      search->Print();
    }
    return std::isfinite(total) ? total : HUGE_VAL;
  } catch (...) {
    // NLopt would swallow the exception; keep it and stop.
    search->error = std::current_exception();
    search->opt->force_stop();
    return HUGE_VAL;
  }
}

std::string ResultName(nlopt::result r) {
  switch (r) {
    case nlopt::SUCCESS:
      return "success";
    case nlopt::STOPVAL_REACHED:
      return "stopval_reached";
    case nlopt::FTOL_REACHED:
      return "ftol_reached";
    case nlopt::XTOL_REACHED:
      return "xtol_reached";
    case nlopt::MAXEVAL_REACHED:
      return "maxeval_reached";
    case nlopt::MAXTIME_REACHED:
      return "maxtime_reached";
    default:
      return "failure " + std::to_string(static_cast<int>(r));
  }
}

// Runs one NLopt phase from search->best_x; returns NLopt's result.
std::string RunPhase(Search* search, nlopt::algorithm algorithm, const char* phase, int max_evals,
                     double xtol, uint64_t seed) {
  const unsigned n = static_cast<unsigned>(search->best_x.size());
  nlopt::opt opt(algorithm, n);
  opt.set_lower_bounds(std::vector<double>(n, 0.0));
  opt.set_upper_bounds(std::vector<double>(n, 1.0));
  opt.set_min_objective(Objective, search);
  opt.set_maxeval(max_evals);
  if (xtol > 0) opt.set_xtol_abs(xtol);
  if (algorithm == nlopt::LN_BOBYQA || algorithm == nlopt::LN_NELDERMEAD) {
    opt.set_initial_step(0.1);
  }
  // CRS2's random points come from NLopt's generator: seed it for a repeatable fit.
  nlopt::srand(static_cast<unsigned long>(seed));
  search->opt = &opt;
  search->phase = phase;
  search->phase_budget = max_evals;
  search->phase_evals = 0;
  std::vector<double> x = search->best_x;
  double f = 0.0;
  std::string result;
  try {
    result = ResultName(opt.optimize(x, f));
  } catch (const nlopt::roundoff_limited&) {
    result = "roundoff_limited";
  } catch (const nlopt::forced_stop&) {
    result = "forced_stop";
  } catch (const std::exception& e) {
    if (!search->error) throw InternalError(std::string("NLopt failed: ") + e.what());
  }
  search->opt = nullptr;
  if (search->error) std::rethrow_exception(search->error);
  if (search->progress_interval_s > 0) search->Print();
  return result;
}

nlopt::algorithm GlobalAlgorithm(const std::string& m) {
  return m == "direct_l" ? nlopt::GN_DIRECT_L : nlopt::GN_CRS2_LM;
}

nlopt::algorithm LocalAlgorithm(const std::string& m, size_t n) {
  // Powell's BOBYQA needs two variables at least.
  if (m == "neldermead" || n < 2) return nlopt::LN_NELDERMEAD;
  return nlopt::LN_BOBYQA;
}

std::string SizeText(int w, int h) { return std::to_string(w) + "x" + std::to_string(h); }

}  // namespace

void MaterialFitOptions::Check(render::Material material) const {
  try {
    (void)ParseLoss(loss);
  } catch (const Error& e) {
    throw Error(e.what_text(), {}, e.fix()).WithField("loss");
  }
  if (!Contains(kGlobalMethods, global_method)) {
    throw Error("unknown global method '" + global_method + "'", {},
                "use one of: " + Join(kGlobalMethods))
        .WithField("global.method");
  }
  if (!Contains(kLocalMethods, local_method)) {
    throw Error("unknown local method '" + local_method + "'", {},
                "use one of: " + Join(kLocalMethods))
        .WithField("local.method");
  }
  FF_CHECK_OPTION(global_max_evals >= 0, "global.max_evals", "give a budget >= 0");
  FF_CHECK_OPTION(local_max_evals >= 0, "local.max_evals", "give a budget >= 0");
  const int global_budget = global_method == "none" ? 0 : global_max_evals;
  const int local_budget = local_method == "none" ? 0 : local_max_evals;
  if (global_budget + local_budget == 0) {
    throw Error("the fit has no evaluations to spend", {},
                "give global.max_evals or local.max_evals > 0 with a method other than none")
        .WithField("global.max_evals");
  }
  FF_CHECK_OPTION(local_xtol >= 0 && local_xtol < 1, "local.xtol", "give a value in [0, 1)");
  FF_CHECK_OPTION(spp >= 0, "spp", "give 0 (the scene's render.spp) or more samples per pixel");
  FF_CHECK_OPTION(max_shift_px > 0, "max_shift_px", "give a positive number of pixels");
  FF_CHECK_OPTION(progress_interval_s >= 0, "progress_interval_s", "give seconds >= 0");
  FF_CHECK_OPTION(!mask.empty(), "mask", "use all, part or an image path");
  if (params.empty()) {
    throw Error("no parameters to fit", {}, "list some in fit.params, e.g. [metallic, roughness]")
        .WithField("params");
  }
  const std::vector<render::MaterialParam> all = material.Params();
  std::vector<std::string> names;
  names.reserve(all.size());
  for (const auto& p : all) names.push_back(p.name);
  std::set<std::string> seen;
  for (const std::string& name : params) {
    if (!seen.insert(name).second) {
      throw Error("parameter '" + name + "' is listed twice", {}, "list each parameter once")
          .WithField("params");
    }
    if (!Contains(names, name)) {
      throw Error("unknown fit parameter '" + name + "' for this material type", {},
                  "use some of: " + Join(names))
          .WithField("params");
    }
  }
  for (const auto& [name, b] : bounds) {
    // (clang before 16 cannot capture a structured binding, so via a reference.)
    const std::string& bound = name;
    const auto it =
        std::find_if(all.begin(), all.end(), [&](const auto& p) { return p.name == bound; });
    if (!seen.count(name) || it == all.end()) {
      throw Error("bounds given for '" + name + "', which is not fitted", {},
                  "add it to fit.params or remove its bounds")
          .WithField("bounds");
    }
    char text[200];
    if (!(b.first < b.second)) {
      std::snprintf(text, sizeof(text), "bounds [%g, %g] of '%s' are empty", b.first, b.second,
                    name.c_str());
      throw Error(text, {}, "give [min, max] with min < max").WithField("bounds");
    }
    if (b.first < it->min || b.second > it->max) {
      std::snprintf(text, sizeof(text), "bounds [%g, %g] of '%s' lie outside its range [%g, %g]",
                    b.first, b.second, name.c_str(), it->min, it->max);
      throw Error(text, {}, "give bounds inside the parameter's range").WithField("bounds");
    }
  }
}

MaterialFitOptions ParseMaterialFitOptions(const recipe::Dict& fit) {
  MaterialFitOptions o;
  o.params = fit.GetStrings("params", o.params);
  const recipe::Dict bounds = fit.Child("bounds");
  for (const std::string& key : bounds.Keys()) {
    const std::vector<double> b = bounds.GetDoubles(key, {});
    if (b.size() != 2) bounds.Fail(key, "must be [min, max]", "write " + key + ": [0.1, 0.9]");
    o.bounds[key] = {b[0], b[1]};
  }
  o.loss = fit.GetEnum("loss", o.loss, {"ssim", "l1", "l2", "ms_ssim"});
  const recipe::Dict global = fit.Child("global");
  o.global_method = global.GetEnum("method", o.global_method, kGlobalMethods);
  o.global_max_evals = static_cast<int>(global.GetInt("max_evals", o.global_max_evals));
  const recipe::Dict local = fit.Child("local");
  o.local_method = local.GetEnum("method", o.local_method, kLocalMethods);
  o.local_max_evals = static_cast<int>(local.GetInt("max_evals", o.local_max_evals));
  o.local_xtol = local.GetDouble("xtol", o.local_xtol);
  o.spp = static_cast<int>(fit.GetInt("spp", o.spp));
  o.exposure = fit.GetBool("exposure", o.exposure);
  o.align = fit.GetBool("align", o.align);
  o.max_shift_px = fit.GetDouble("max_shift_px", o.max_shift_px);
  o.mask = fit.GetString("mask", o.mask);
  if (o.mask != "all" && o.mask != "part") {
    const fs::path p(o.mask);
    if (p.is_relative()) o.mask = (fs::path(fit.file()).parent_path() / p).string();
  }
  const int64_t seed = fit.GetInt("seed", static_cast<int64_t>(o.seed));
  if (seed < 0) fit.Fail("seed", "must be >= 0", "use a non-negative integer seed");
  o.seed = static_cast<uint64_t>(seed);
  o.progress_interval_s = fit.GetDouble("progress_interval_s", o.progress_interval_s);
  return o;
}

MaterialFitResult FitMaterial(const render::SceneOptions& scene, const std::vector<cv::Mat>& photos,
                              const MaterialFitOptions& options) {
  options.Check(scene.material);
  const Loss loss = ParseLoss(options.loss);
  const int width = scene.camera.width_px, height = scene.camera.height_px;
  if (photos.empty()) throw Error("no photos given", {}, "give at least one --photo");
  for (size_t k = 0; k < photos.size(); ++k) {
    if (photos[k].cols != width || photos[k].rows != height) {
      throw Error("photo " + std::to_string(k) + " is " + SizeText(photos[k].cols, photos[k].rows) +
                      " px but the scene renders " + SizeText(width, height) + " px",
                  {},
                  "give photos of the camera's size, or set camera width_px / height_px (or "
                  "render width / height) to the photos'");
    }
  }

  render::BuiltScene built = render::BuildScene(scene);
  if (photos.size() != built.lights.size() && photos.size() != 1) {
    throw Error("got " + std::to_string(photos.size()) + " photos for a rig of " +
                    std::to_string(built.lights.size()) + " lights",
                {},
                "give one photo per light, in the order of the scene's lights (each lit by "
                "its light alone), or one photo lit by all lights");
  }
  ThreadPool pool(scene.render.threads);
  render::IntegratorOptions integrator = render::MakeIntegratorOptions(scene);
  if (options.spp > 0) integrator.spp = options.spp;

  // The pixels compared, before alignment.
  cv::Mat mask;
  if (options.mask == "part") {
    mask = render::RenderAov(*built.scene, *built.camera, pool).mask.clone();
    mask = mask != 0;
  } else if (options.mask != "all") {
    const fs::path p(options.mask);
    cv::Mat m = MatchChannels(image::ReadLinear(p.string(), image::ColorSpace::kLinear), 1);
    if (m.cols != width || m.rows != height) {
      throw Error("the mask is " + SizeText(m.cols, m.rows) + " px but the scene renders " +
                      SizeText(width, height) + " px",
                  p.string(), "give a mask of the photos' size");
    }
    mask = m > 0;
  }

  render::Material base = scene.material;
  std::vector<ParamSlot> slots = ResolveParams(base, options);
  // Start from the scene's material, clamped into the bounds.
  std::vector<double> x0 = Normalise(base, slots);
  render::Material start = Apply(base, slots, x0.data());
  {
    const std::vector<double> given = Values(base, slots), clamped = Values(start, slots);
    const std::vector<std::string> names = ValueNames(slots);
    for (size_t i = 0; i < given.size(); ++i) {
      if (given[i] != clamped[i]) {
        FF_LOG(Warning) << "fit-material: the scene's " << names[i] << " = " << given[i]
                        << " lies outside its bounds; starting from " << clamped[i];
      }
    }
  }

  MaterialFitResult result;
  result.start = start;
  result.value_names = ValueNames(slots);
  const Clock::time_point t0 = Clock::now();

  std::vector<cv::Mat> aligned = photos;
  std::vector<cv::Mat> masks(photos.size(), mask);
  Evaluator evaluator(built, integrator, scene.sensor, pool, aligned, masks, loss,
                      options.exposure);
  std::vector<cv::Mat> start_images = evaluator.Render(start);
  result.alignment.assign(photos.size(), Alignment{});
  if (options.align) {
    for (size_t k = 0; k < photos.size(); ++k) {
      result.alignment[k] = EstimateShift(start_images[k], photos[k], options.max_shift_px,
                                          "photo " + std::to_string(k));
      cv::Mat valid;
      aligned[k] = ApplyAlignment(photos[k], result.alignment[k], &valid);
      masks[k] = mask.empty() ? valid : (valid & mask);
      FF_LOG(Info) << "fit-material: photo " << k << " shifted by ("
                   << result.alignment[k].shift_px.x << ", " << result.alignment[k].shift_px.y
                   << ") px, response " << result.alignment[k].response;
    }
  }
  const Evaluator::Score start_score = evaluator.Evaluate(&start_images);
  result.loss_start = start_score.loss;
  result.gain_start = start_score.gain;
  result.total_start = start_score.total;
  result.renders_start = start_images;

  Search search;
  search.evaluator = &evaluator;
  search.base = &base;
  search.slots = &slots;
  search.progress_interval_s = options.progress_interval_s;
  search.best_x = x0;
  search.best = start_score.total;
  search.evaluations = 1;
  search.start = search.last_print = Clock::now();
  const size_t n = x0.size();

  if (options.global_method != "none" && options.global_max_evals > 0) {
    result.global_result = RunPhase(&search, GlobalAlgorithm(options.global_method), "global",
                                    options.global_max_evals, 0.0, options.seed);
    result.global_evals = search.phase_evals;
  }
  if (options.local_method != "none" && options.local_max_evals > 0) {
    result.local_result = RunPhase(&search, LocalAlgorithm(options.local_method, n), "local",
                                   options.local_max_evals, options.local_xtol, options.seed);
    result.local_evals = search.phase_evals;
  }

  result.fitted = Apply(base, slots, search.best_x.data());
  result.values_start = Values(start, slots);
  result.values_fitted = Values(result.fitted, slots);
  std::vector<cv::Mat> fitted_images = evaluator.Render(result.fitted);
  const Evaluator::Score fitted_score = evaluator.Evaluate(&fitted_images);
  result.loss_fitted = fitted_score.loss;
  result.gain_fitted = fitted_score.gain;
  result.total_fitted = fitted_score.total;
  result.renders_fitted = fitted_images;
  result.photos = aligned;
  result.evaluations = search.evaluations + 1;
  result.seconds = Seconds(t0);
  result.evaluations_per_second = result.evaluations / std::max(result.seconds, 1e-9);
  result.renders_per_second = result.evaluations_per_second * static_cast<double>(photos.size());
  return result;
}

render::SceneOptions LoadSceneAllowingFit(const std::string& path) {
  const recipe::Dict root = recipe::Dict::Load(path);
  if (root.Has("fit")) ParseMaterialFitOptions(root.Child("fit"));
  return render::ParseScene(root);
}

MaterialFitResult RunFitMaterial(const FitMaterialRequest& request) {
  if (request.scene_path.empty()) throw Error("no scene recipe given", {}, "give SCENE.yaml");
  if (request.output_path.empty()) {
    throw Error("no output material file given", {}, "give one with -o material.yaml");
  }
  if (request.photo_paths.empty()) throw Error("no photos given", {}, "give --photo IMG");
  const recipe::Dict root = recipe::Dict::Load(request.scene_path);
  const recipe::Dict fit_dict = root.Child("fit");
  MaterialFitOptions options = ParseMaterialFitOptions(fit_dict);
  // ParseScene reports unused keys of the whole recipe, `fit:` included.
  render::SceneOptions scene = render::ParseScene(root);
  if (request.threads >= 0) scene.render.threads = request.threads;
  if (request.override_options) request.override_options(&options);
  fit_dict.Checked([&] { options.Check(scene.material); });

  std::vector<cv::Mat> photos;
  for (const std::string& p : request.photo_paths) photos.push_back(LoadPhoto(p));
  MaterialFitResult r = FitMaterial(scene, photos, options);

  const fs::path out(request.output_path);
  const fs::path dir = out.parent_path().empty() ? fs::path(".") : out.parent_path();
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec) throw Error("cannot create the output folder: " + ec.message(), dir.string());

  char comment[400];
  std::snprintf(comment, sizeof(comment),
                "written by flawforge fit-material from %s and %zu photo(s)\n"
                "loss %s: %.6g at the start, %.6g fitted (sum over photos)",
                request.scene_path.c_str(), photos.size(), options.loss.c_str(), r.total_start,
                r.total_fitted);
  render::WriteMaterialFile(out.string(), r.fitted, scene.textures, comment);

  nlohmann::json params_start = nlohmann::json::object(), params_fitted = nlohmann::json::object();
  for (size_t i = 0; i < r.value_names.size(); ++i) {
    params_start[r.value_names[i]] = r.values_start[i];
    params_fitted[r.value_names[i]] = r.values_fitted[i];
  }
  nlohmann::json per_photo = nlohmann::json::array();
  for (size_t k = 0; k < photos.size(); ++k) {
    char name[32];
    std::snprintf(name, sizeof(name), "fit_%02zu.png", k);
    image::Write((dir / name).string(),
                 SideBySide({r.photos[k], r.renders_start[k], r.renders_fitted[k]}));
    per_photo.push_back({{"photo", request.photo_paths[k]},
                         {"loss_start", r.loss_start[k]},
                         {"loss_fitted", r.loss_fitted[k]},
                         {"exposure_gain_start", r.gain_start[k]},
                         {"exposure_gain_fitted", r.gain_fitted[k]},
                         {"shift_px", {r.alignment[k].shift_px.x, r.alignment[k].shift_px.y}},
                         {"align_response", r.alignment[k].response},
                         {"image", name}});
  }
  const nlohmann::json report = {{"scene", request.scene_path},
                                 {"material", out.filename().string()},
                                 {"loss", options.loss},
                                 {"params", options.params},
                                 {"total_loss_start", r.total_start},
                                 {"total_loss_fitted", r.total_fitted},
                                 {"params_start", params_start},
                                 {"params_fitted", params_fitted},
                                 {"photos", per_photo},
                                 {"evaluations", r.evaluations},
                                 {"global",
                                  {{"method", options.global_method},
                                   {"evaluations", r.global_evals},
                                   {"result", r.global_result}}},
                                 {"local",
                                  {{"method", options.local_method},
                                   {"evaluations", r.local_evals},
                                   {"result", r.local_result}}},
                                 {"seconds", r.seconds},
                                 {"renders_per_second", r.renders_per_second},
                                 {"evaluations_per_second", r.evaluations_per_second},
                                 {"align", options.align},
                                 {"exposure", options.exposure}};
  WriteFileAtomic(dir / "fit_report.json", report.dump(2) + "\n");
  return r;
}

}  // namespace flawforge::fit
