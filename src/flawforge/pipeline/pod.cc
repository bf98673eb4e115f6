#include "flawforge/pipeline/pod.h"

#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <exception>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <utility>
#include <vector>

#include "flawforge/image/io.h"
#include "flawforge/pipeline/generate.h"
#include "flawforge/report/pod_report.h"
#include "flawforge/util/error.h"
#include "flawforge/util/file.h"
#include "flawforge/util/thread_pool.h"

namespace flawforge::pipeline {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

constexpr char kSweepFix[] = "use --sweep depth_um=START:STOP:COUNT, e.g. depth_um=5:100:20";

double ParseNumber(const std::string& text, const std::string& whole) {
  char* end = nullptr;
  const double v = std::strtod(text.c_str(), &end);
  if (text.empty() || end == nullptr || *end != '\0' || !std::isfinite(v)) {
    throw Error("bad number '" + text + "' in '" + whole + "'", "--sweep", kSweepFix);
  }
  return v;
}

// Sets the depth key of every map in every `defects` sequence under `node`;
// returns how many were set.
int SetDepths(YAML::Node node, double depth_um) {
  int n = 0;
  if (node.IsMap()) {
    for (auto it = node.begin(); it != node.end(); ++it) {
      const std::string key = it->first.as<std::string>("");
      YAML::Node value = it->second;
      if (key == "defects" && value.IsSequence()) {
        for (YAML::Node d : value) {
          if (!d.IsMap()) continue;
          for (const char* depth_key : {"depth_um", "max_depth_um"}) {
            if (d[depth_key]) {
              d[depth_key] = depth_um;
              ++n;
              break;
            }
          }
        }
      } else {
        n += SetDepths(value, depth_um);
      }
    }
  } else if (node.IsSequence()) {
    for (YAML::Node child : node) n += SetDepths(child, depth_um);
  }
  return n;
}

double SizeOf(const dataset::DefectRecord& d, const std::string& size) {
  return size == "area" ? d.area_mm2 : d.max_depth_um;
}

}  // namespace

std::vector<double> PodSweep::Values() const {
  std::vector<double> v;
  v.reserve(static_cast<size_t>(std::max(count, 0)));
  for (int i = 0; i < count; ++i) {
    v.push_back(count == 1 ? start : start + (stop - start) * i / (count - 1));
  }
  return v;
}

PodSweep ParsePodSweep(const std::string& text) {
  const auto eq = text.find('=');
  if (eq == std::string::npos) {
    throw Error("the sweep '" + text + "' has no '='", "--sweep", kSweepFix);
  }
  PodSweep s;
  s.key = text.substr(0, eq);
  if (s.key != "depth_um") {
    throw Error("cannot sweep '" + s.key + "': only the defects' depth is swept", "--sweep",
                kSweepFix);
  }
  const std::string range = text.substr(eq + 1);
  const auto c1 = range.find(':');
  const auto c2 = c1 == std::string::npos ? c1 : range.find(':', c1 + 1);
  if (c1 == std::string::npos || c2 == std::string::npos ||
      range.find(':', c2 + 1) != std::string::npos) {
    throw Error("the sweep '" + text + "' is not START:STOP:COUNT", "--sweep", kSweepFix);
  }
  s.start = ParseNumber(range.substr(0, c1), text);
  s.stop = ParseNumber(range.substr(c1 + 1, c2 - c1 - 1), text);
  const double count = ParseNumber(range.substr(c2 + 1), text);
  if (count != std::floor(count) || count < 1 || count > 10000) {
    throw Error("the sweep's COUNT must be a whole number from 1 to 10000", "--sweep", kSweepFix);
  }
  s.count = static_cast<int>(count);
  if (!(s.start > 0.0) || s.stop < s.start) {
    throw Error("the sweep needs 0 < START <= STOP (depths in µm)", "--sweep", kSweepFix);
  }
  if (s.count == 1 && s.stop != s.start) {
    throw Error("a sweep of one value needs START = STOP", "--sweep", kSweepFix);
  }
  if (s.count > 1 && s.stop == s.start) {
    throw Error("a sweep of several values needs START < STOP", "--sweep", kSweepFix);
  }
  return s;
}

recipe::Recipe WithDefectDepth(const recipe::Recipe& recipe, double depth_um) {
  YAML::Node root = YAML::Load(recipe.text);
  if (SetDepths(root, depth_um) == 0) {
    throw Error("no defect of the recipe has a depth (depth_um or max_depth_um) to sweep",
                recipe.path,
                "sweep a recipe whose defects list a depth (pit, scratch, crack, corrosion, "
                "dent), or leave --sweep out to use the recipe's own distributions");
  }
  YAML::Emitter out;
  out << root;
  return recipe::ParseRecipe(std::string(out.c_str()) + "\n", recipe.path, recipe.base_dir);
}

void PodRunOptions::Check() const {
  FF_CHECK_OPTION(!recipe_path.empty(), "recipe", "name the recipe (--recipe)");
  FF_CHECK_OPTION(!output_dir.empty(), "output", "name the output folder (-o)");
  FF_CHECK_OPTION(per_level >= 1, "per-level", "use at least 1 sample per sweep value");
  FF_CHECK_OPTION(!count.has_value() || *count >= 1, "count", "use a positive sample count");
  FF_CHECK_OPTION(size == "depth" || size == "area", "size", "use depth or area");
  if (!sweep.empty()) ParsePodSweep(sweep);
  fit.Check();
}

PodRunResult RunPod(const PodRunOptions& o, double threshold, const PodScorer& score) {
  o.Check();
  recipe::Recipe base = recipe::LoadRecipe(o.recipe_path);
  if (o.seed) base.seed = *o.seed;
  // One plan per sweep value (or one for the recipe as it is); sample
  // indices run on across plans, so that every sample has its own seed.
  std::vector<std::pair<double, recipe::Recipe>> levels;
  int64_t per_plan = o.count.value_or(base.count);
  std::optional<PodSweep> sweep;
  if (!o.sweep.empty()) {
    sweep = ParsePodSweep(o.sweep);
    for (const double v : sweep->Values()) levels.emplace_back(v, WithDefectDepth(base, v));
    per_plan = o.per_level;
  } else {
    levels.emplace_back(std::nan(""), base);
  }
  const fs::path out(o.output_dir);
  fs::create_directories(out / "samples");

  struct Made {
    int64_t index = 0;
    std::string path;
    // The sample's largest defect (by size); empty type for a defect-free sample.
    std::string type;
    double size = 0.0;
  };
  // Every sample's plan (one per sweep value) and index, made on the pool:
  // sample i's image and record depend only on i, so the files are the same
  // on any number of threads.
  std::vector<Plan> plans;
  for (auto& [value, rec] : levels) {
    rec.count = per_plan;
    rec.seed = base.seed;  // a swept recipe is parsed again from its text
    plans.push_back(BuildPlan(rec));
  }
  // Sample i is sample i of plan i / per_plan: indices run on across sweep values.
  const auto total = static_cast<size_t>(per_plan) * plans.size();
  std::vector<Made> made(total);
  std::vector<char> several_defects(total, 0);
  std::vector<std::exception_ptr> failed(total);
  ThreadPool pool(o.threads);
  ParallelFor(pool, 0, static_cast<int64_t>(total), [&](int64_t index) {
    try {
      const Plan& plan = plans[static_cast<size_t>(index / per_plan)];
      const dataset::Sample sample = plan.generator->Generate(index);
      Made m;
      m.index = index;
      char name[32];
      std::snprintf(name, sizeof(name), "%06lld.png", static_cast<long long>(index));
      m.path = (out / "samples" / name).string();
      image::Write(m.path, image::ToFixed(sample.image, sample.bit_depth, sample.encoding));
      for (const auto& d : sample.defects) {
        const double s = SizeOf(d, o.size);
        if (!std::isfinite(s) || s <= 0.0) {
          throw Error("the " + d.type + " defect of sample " + std::to_string(index) + " has no " +
                          (o.size == "area" ? "area" : "depth") + " to measure POD by",
                      o.recipe_path,
                      o.size == "area" ? "use defects that cover pixels"
                                       : "use --size area, or defect types with a depth");
        }
        if (m.type.empty() || s > m.size) {
          m.type = d.type;
          m.size = s;
        }
      }
      several_defects[static_cast<size_t>(index)] = sample.defects.size() > 1 ? 1 : 0;
      made[static_cast<size_t>(index)] = std::move(m);
    } catch (...) {
      failed[static_cast<size_t>(index)] = std::current_exception();
    }
  });
  // The first failing sample's error, whichever thread met it first.
  for (const std::exception_ptr& e : failed) {
    if (e) std::rethrow_exception(e);
  }
  PodRunResult result;
  result.threshold = threshold;
  const int64_t several = std::count(several_defects.begin(), several_defects.end(), 1);
  result.samples = static_cast<int64_t>(made.size());
  std::vector<std::string> paths;
  paths.reserve(made.size());
  for (const auto& m : made) paths.push_back(m.path);
  const std::vector<double> scores = score(paths);
  FF_CHECK(scores.size() == made.size());

  std::map<std::string, PodTypeResult> by_type;
  for (size_t i = 0; i < made.size(); ++i) {
    const bool hit = scores[i] >= threshold;
    if (made[i].type.empty()) {
      ++result.defect_free;
      result.false_calls += hit ? 1 : 0;
      continue;
    }
    PodTypeResult& t = by_type[made[i].type];
    t.type = made[i].type;
    t.points.push_back({made[i].index, made[i].type, made[i].size, scores[i], hit});
  }
  if (by_type.empty()) {
    throw Error("no generated sample has a defect", o.recipe_path,
                "give the recipe's defects a count of at least 1");
  }
  if (several > 0) {
    result.warnings.push_back(
        std::to_string(several) + " sample(s) hold several defects; each gives one point, its " +
        "largest defect: a POD recipe is clearest with one defect per sample (count: 1)");
  }
  report::PodReportInput page;
  page.title = "flawforge pod: " + fs::path(o.recipe_path).filename().string();
  page.size_name = o.size == "area" ? "defect area" : "max depth";
  page.size_unit = o.size == "area" ? "mm²" : "µm";
  json types = json::object();
  for (auto& [name, t] : by_type) {
    std::vector<metrics::HitMiss> data;
    for (const auto& p : t.points) data.push_back({p.size, p.hit});
    metrics::PodOptions fo = o.fit;
    fo.seed = base.seed;
    t.fit = metrics::FitPod(data, fo);
    if (!t.fit.ok() || !t.fit.a90_bounded) result.warnings.push_back(name + ": " + t.fit.message);
    json tj = metrics::ToJson(t.fit);
    json pts = json::array();
    for (const auto& p : t.points) {
      pts.push_back({{"sample", p.sample}, {"size", p.size}, {"score", p.score}, {"hit", p.hit}});
    }
    tj["hit_miss"] = pts;
    types[name] = tj;
    page.sections.push_back({name, data, t.fit});
    result.types.push_back(t);
  }

  json j;
  j["model"] = o.model_name;
  j["recipe"] = fs::path(o.recipe_path).filename().string();
  j["recipe_sha256"] = base.sha256;
  j["seed"] = base.seed;
  j["size"] = o.size;
  j["size_unit"] = page.size_unit;
  j["threshold"] = threshold;
  j["link"] = metrics::PodLinkName(o.fit.link);
  j["bound"] = o.fit.bound;
  j["confidence"] = o.fit.confidence;
  j["sweep"] =
      sweep ? json{{"key", sweep->key}, {"values", sweep->Values()}, {"per_value", o.per_level}}
            : json(nullptr);
  j["samples"] = result.samples;
  j["defect_free_samples"] = result.defect_free;
  j["false_calls"] = result.false_calls;
  j["types"] = types;
  j["warnings"] = result.warnings;
  WriteFileAtomic(out / "pod.json", j.dump(2) + "\n");

  page.warnings = result.warnings;
  page.provenance = {
      {"model", o.model_name},
      {"recipe", o.recipe_path + " (sha256 " + base.sha256.substr(0, 12) + ")"},
      {"seed", std::to_string(base.seed)},
      {"samples", std::to_string(result.samples)},
      {"threshold", std::to_string(threshold)},
      {"sizes", sweep ? o.sweep + " (" + std::to_string(o.per_level) + " per value)"
                      : std::string("the recipe's distributions")},
      {"fit", std::string(metrics::PodLinkName(o.fit.link)) + " link, bound " + o.fit.bound},
      {"defect-free samples", std::to_string(result.defect_free) + " (" +
                                  std::to_string(result.false_calls) + " flagged: false calls)"}};
  report::WritePodReportHtml(page, (out / "report.html").string());
  return result;
}

}  // namespace flawforge::pipeline
