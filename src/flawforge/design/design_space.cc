// SPACE.yaml: which rig parameters a design-optics run frees (optics_design.h).
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

#include "flawforge/design/optics_design.h"
#include "flawforge/util/error.h"

namespace flawforge::design {
namespace {

// What a parameter may be.
struct ParameterSpec {
  const char* key;
  // Labels of a categorical parameter (null: numeric).
  std::vector<std::string> labels;
  bool integer = false;
  // Numeric values must lie in (lo, hi] (lo_inclusive: [lo, hi]).
  double lo = 0.0, hi = 1e9;
  bool lo_inclusive = false;
  const char* fix = "";
};

const std::vector<ParameterSpec>& LightSpecs() {
  static const std::vector<ParameterSpec> specs = {
      {"type", {"ring", "directional", "dome", "area"}, false, 0, 0, false, ""},
      {"count", {}, true, 1, 64, true, "use a light count from 1 to 64"},
      {"elevation_deg", {}, false, 0, 90, false, "use elevations in (0, 90] degrees"},
      {"azimuth_offset_deg", {}, false, -360, 360, true, "use azimuths in [-360, 360] degrees"},
      {"size_mm", {}, false, 0, 1e4, false, "use a positive size in mm"},
      {"distance_mm", {}, false, 0, 1e5, false, "use a positive distance in mm"},
  };
  return specs;
}

const std::vector<ParameterSpec>& CameraSpecs() {
  static const std::vector<ParameterSpec> specs = {
      {"pixel_size_um", {}, false, 0, 1e5, false, "use a positive pixel size in µm"},
  };
  return specs;
}

const std::vector<ParameterSpec>& SensorSpecs() {
  static const std::vector<ParameterSpec> specs = {
      {"exposure", {}, false, 0, 1e6, false, "use a positive exposure"},
      {"gain", {}, false, 0, 1e6, false, "use a positive gain"},
      {"read_noise_electrons", {}, false, 0, 1e6, true, "use 0 or more electrons"},
      {"full_well_electrons", {}, false, 0, 1e9, false, "use a positive electron count"},
  };
  return specs;
}

bool ParseNumber(const std::string& s, double* out) {
  char* end = nullptr;
  *out = std::strtod(s.c_str(), &end);
  return end != s.c_str() && *end == '\0' && std::isfinite(*out);
}

DesignParameter ReadParameter(const recipe::Dict& d, const std::string& section,
                              const ParameterSpec& spec) {
  DesignParameter p;
  p.name = section + "." + spec.key;
  p.where = d.LocationOf(spec.key);
  p.integer = spec.integer;
  p.labels = spec.labels;
  const std::string key = spec.key;
  std::vector<std::string> items;
  bool is_range = false;
  try {
    items = d.GetStrings(key, {});
  } catch (const Error&) {
    is_range = true;  // a mapping: {range: [lo, hi], steps: N}
  }
  if (is_range) {
    const recipe::Dict r = d.Child(key);
    if (p.categorical()) {
      r.Fail("range", p.name + " takes labels, not a range",
             "list the labels, e.g. " + key + ": [ring, dome]");
    }
    if (!r.Has("range")) {
      r.Fail("range", p.name + " has no 'range'", "write " + key + ": {range: [lo, hi], steps: 5}");
    }
    const std::vector<double> range = r.GetDoubles("range", {});
    const int64_t steps = r.GetInt("steps", 5);
    if (range.size() != 2) {
      r.Fail("range", "'range' must be two numbers", "write range: [lo, hi]");
    }
    if (!(range[0] <= range[1])) {
      r.Fail("range", "the range of " + p.name + " is empty (lo > hi)",
             "write range: [lo, hi] with lo <= hi");
    }
    if (steps < 1 || steps > 1000) {
      r.Fail("steps", "steps must be 1 to 1000", "use e.g. steps: 5");
    }
    for (int64_t i = 0; i < steps; ++i) {
      const double t = steps == 1 ? 0.5 : static_cast<double>(i) / static_cast<double>(steps - 1);
      double v = range[0] + t * (range[1] - range[0]);
      if (p.integer) v = std::round(v);
      if (std::find(p.values.begin(), p.values.end(), v) == p.values.end()) p.values.push_back(v);
    }
    p.where = r.LocationOf("range");
  } else {
    if (items.empty()) {
      d.Fail(key, p.name + " is empty", "give at least one value, e.g. " + key + ": [15, 45]");
    }
    for (const std::string& item : items) {
      if (p.categorical()) {
        const auto it = std::find(p.labels.begin(), p.labels.end(), item);
        if (it == p.labels.end()) {
          std::string allowed;
          for (const std::string& l : p.labels) allowed += (allowed.empty() ? "" : ", ") + l;
          d.Fail(key, "unknown " + p.name + " '" + item + "'", "use one of: " + allowed);
        }
        p.values.push_back(static_cast<double>(it - p.labels.begin()));
        continue;
      }
      double v = 0.0;
      if (!ParseNumber(item, &v)) {
        d.Fail(key, p.name + " value '" + item + "' is not a number",
               "write numbers, e.g. " + key + ": [15, 45]");
      }
      if (p.integer && v != std::round(v)) {
        d.Fail(key, p.name + " must be whole numbers (got " + item + ")", "use integers");
      }
      p.values.push_back(v);
    }
  }
  if (!p.categorical()) {
    for (const double v : p.values) {
      const bool above = spec.lo_inclusive ? v >= spec.lo : v > spec.lo;
      if (!above || v > spec.hi) {
        d.Fail(key, p.name + " value " + p.Format(v) + " is out of range", spec.fix);
      }
    }
    p.lo = *std::min_element(p.values.begin(), p.values.end());
    p.hi = *std::max_element(p.values.begin(), p.values.end());
  } else {
    p.lo = 0.0;
    p.hi = static_cast<double>(p.labels.size() - 1);
  }
  return p;
}

void ReadSection(const recipe::Dict& root, const std::string& section,
                 const std::vector<ParameterSpec>& specs, DesignSpace* space) {
  if (!root.Has(section)) return;
  const recipe::Dict d = root.Child(section);
  for (const ParameterSpec& spec : specs) {
    if (d.Has(spec.key)) space->parameters.push_back(ReadParameter(d, section, spec));
  }
}

const DesignParameter* Find(const DesignSpace& space, const std::string& name) {
  for (const DesignParameter& p : space.parameters) {
    if (p.name == name) return &p;
  }
  return nullptr;
}

// The light types a run can take: the freed ones, or the scene's.
std::vector<std::string> LightTypes(const DesignSpace& space, const render::SceneOptions& scene,
                                    const recipe::Dict& root) {
  if (const DesignParameter* t = Find(space, "lights.type")) {
    std::vector<std::string> out;
    for (const double v : t->values) out.push_back(t->labels[static_cast<size_t>(v)]);
    return out;
  }
  const render::LightOptions& l = scene.lights.front();
  if (l.type == "ring" && l.radius_mm <= 0.0) return {"ring"};
  if (l.type == "directional" || l.type == "dome") return {l.type};
  if (l.type == "rect") return {"area"};
  root.Fail("lights",
            "the scene's first light is a " + l.type +
                (l.type == "ring" ? " of point lights" : std::string(" light")) +
                ", which design-optics cannot vary",
            "free lights.type in SPACE.yaml (ring, directional, dome or area)");
}

}  // namespace

std::string DesignParameter::Format(double v) const {
  if (categorical()) {
    const auto i =
        static_cast<size_t>(std::clamp(std::lround(v), 0L, static_cast<long>(labels.size()) - 1));
    return labels[i];
  }
  char buf[32];
  std::snprintf(buf, sizeof(buf), "%.6g", integer ? std::round(v) : v);
  return buf;
}

void DesignSpace::Check() const {
  FF_CHECK_OPTION(samples >= 1 && samples <= 10000, "samples", "use 1 to 10000 defect samples");
  FF_CHECK_OPTION(cnr_threshold > 0.0, "cnr_threshold", "use a positive threshold, e.g. 3");
  FF_CHECK_OPTION(max_evaluations >= 1, "max_evaluations", "use at least 1 evaluation");
  cnr.Check();
}

DesignSpace ParseDesignSpace(const recipe::Dict& root, const render::SceneOptions& scene) {
  DesignSpace s;
  if (!root.Has("version")) {
    root.Fail("version", "the space has no 'version'", "add 'version: 1' at the top");
  }
  if (root.GetInt("version", 1) != 1) {
    root.Fail("version", "unsupported space version", "use 'version: 1'");
  }
  s.samples = static_cast<int>(root.GetInt("samples", s.samples));
  const int64_t seed = root.GetInt("seed", static_cast<int64_t>(scene.seed));
  if (seed < 0) root.Fail("seed", "must be >= 0", "use a non-negative integer seed");
  s.seed = static_cast<uint64_t>(seed);
  s.processing =
      root.GetEnum("processing", s.processing, {"raw", "normals", "height", "curvature"});
  s.cnr_threshold = root.GetDouble("cnr_threshold", s.cnr_threshold);
  s.search = root.GetEnum("search", s.search, {"grid", "optimize"});
  s.max_evaluations = static_cast<int>(root.GetInt("max_evaluations", s.max_evaluations));
  s.ps_solver = root.GetEnum("ps_solver", s.ps_solver, {"lambertian", "robust", "material"});
  const recipe::Dict ring = root.Child("ring");
  s.cnr.gap_px = static_cast<int>(ring.GetInt("gap_px", s.cnr.gap_px));
  s.cnr.ring_width_radii = ring.GetDouble("width_radii", s.cnr.ring_width_radii);
  s.cnr.min_ring_px = static_cast<int>(ring.GetInt("min_px", s.cnr.min_ring_px));
  s.cnr.max_ring_px = static_cast<int>(ring.GetInt("max_px", s.cnr.max_ring_px));
  ring.Checked([&] { s.cnr.Check(); });
  root.Checked([&] { s.Check(); });

  ReadSection(root, "lights", LightSpecs(), &s);
  ReadSection(root, "camera", CameraSpecs(), &s);
  ReadSection(root, "sensor", SensorSpecs(), &s);
  root.ReportUnused();

  // Parameters the scene (or the other parameters) cannot take.
  const bool frees_lights =
      std::any_of(s.parameters.begin(), s.parameters.end(),
                  [](const DesignParameter& p) { return p.name.rfind("lights.", 0) == 0; });
  if (frees_lights) {
    const std::vector<std::string> types = LightTypes(s, scene, root);
    const auto has = [&](const char* t) {
      return std::find(types.begin(), types.end(), t) != types.end();
    };
    const auto fail = [](const DesignParameter& p, const std::string& what,
                         const std::string& fix) { throw Error(what, p.where, fix); };
    if (const DesignParameter* p = Find(s, "lights.count"); p && !has("ring") && !has("area")) {
      fail(*p, "lights.count applies to ring and area lights, and no rig here has one",
           "drop lights.count, or add ring or area to lights.type");
    }
    for (const char* key : {"lights.size_mm", "lights.distance_mm"}) {
      if (const DesignParameter* p = Find(s, key); p && !has("area")) {
        fail(*p, std::string(key) + " applies to area lights, and no rig here has one",
             std::string("drop ") + key + ", or add area to lights.type");
      }
    }
    if (const DesignParameter* p = Find(s, "lights.elevation_deg");
        p && types == std::vector<std::string>{"dome"}) {
      fail(*p, "lights.elevation_deg does not apply to a dome",
           "drop lights.elevation_deg, or add ring, directional or area to lights.type");
    }
    if (s.processing != "raw") {
      for (const char* t : {"dome", "directional"}) {
        if (!has(t)) continue;
        const DesignParameter* p = Find(s, "lights.type");
        throw Error(
            std::string("a ") + t + " rig gives one capture, and processing '" + s.processing +
                "' needs photometric stereo (3 or more lights)",
            p ? p->where : root.LocationOf("processing"),
            "use ring or area lights with processing " + s.processing + ", or processing: raw");
      }
      const DesignParameter* count = Find(s, "lights.count");
      const int scene_count = scene.lights.front().count;
      if (count ? count->lo < 3 : scene_count < 3) {
        throw Error("photometric stereo needs 3 or more lights, and lights.count can be fewer",
                    count ? count->where : root.LocationOf("processing"),
                    "use lights.count of 3 or more, or processing: raw");
      }
    }
  } else if (s.processing != "raw") {
    const bool directional =
        std::all_of(scene.lights.begin(), scene.lights.end(), [](const render::LightOptions& l) {
          return l.type == "directional" || (l.type == "ring" && l.radius_mm <= 0.0);
        });
    if (!directional) {
      root.Fail(
          "processing",
          "processing '" + s.processing + "' needs directional lights, and the scene has others",
          "free lights.type (ring or area), or use processing: raw");
    }
  }
  if (const DesignParameter* p = Find(s, "camera.pixel_size_um")) {
    if (scene.camera.type != "orthographic" || scene.camera.field_of_view_mm <= 0.0) {
      throw Error(
          "camera.pixel_size_um needs an orthographic camera with field_of_view_mm, and "
          "the scene's camera is not one",
          p->where,
          "give the scene's camera type: orthographic and field_of_view_mm, or drop "
          "camera.pixel_size_um");
    }
  }
  if (!scene.sensor.enabled) {
    for (const DesignParameter& p : s.parameters) {
      if (p.name.rfind("sensor.", 0) == 0) {
        throw Error(
            p.name + " is freed, but the scene's sensor is disabled (no noise, no exposure)",
            p.where, "enable the scene's sensor (sensor: {enabled: true}) or drop " + p.name);
      }
    }
  }
  return s;
}

DesignSpace LoadDesignSpace(const std::string& path, const render::SceneOptions& scene) {
  return ParseDesignSpace(recipe::Dict::Load(path), scene);
}

std::vector<Rig> GridRigs(const DesignSpace& space) {
  std::vector<Rig> rigs(1);
  for (const DesignParameter& p : space.parameters) {
    std::vector<Rig> next;
    for (const Rig& r : rigs) {
      for (const double v : p.values) {
        Rig n = r;
        n.push_back(v);
        next.push_back(std::move(n));
      }
    }
    rigs = std::move(next);
  }
  return rigs;
}

}  // namespace flawforge::design
