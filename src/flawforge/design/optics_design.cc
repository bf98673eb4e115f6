#include "flawforge/design/optics_design.h"

#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <functional>
#include <map>
#include <memory>
#include <nlopt.hpp>
#include <opencv2/imgproc.hpp>
#include <string>
#include <vector>

#include "flawforge/design/design_report.h"
#include "flawforge/pipeline/output_folder.h"
#include "flawforge/ps/curvature.h"
#include "flawforge/ps/integrate.h"
#include "flawforge/ps/solver.h"
#include "flawforge/render/aov.h"
#include "flawforge/render/integrator.h"
#include "flawforge/render/sensor.h"
#include "flawforge/util/error.h"
#include "flawforge/util/file.h"
#include "flawforge/util/rng.h"
#include "flawforge/util/thread_pool.h"

namespace flawforge::design {
namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

double Seconds(Clock::time_point since) {
  return std::chrono::duration<double>(Clock::now() - since).count();
}

// The light rig a freed `lights:` describes, before it becomes LightOptions.
struct LightTemplate {
  std::string type = "ring";
  int count = 8;
  double elevation_deg = 45.0;
  double azimuth_deg = 0.0;
  double size_mm = 10.0;
  double distance_mm = 100.0;
  // Irradiance of each light on a surface facing it.
  double irradiance = 1.0;
};

LightTemplate TemplateFromScene(const render::LightOptions& l) {
  LightTemplate t;
  if (l.type == "ring") {
    t.type = "ring";
    t.count = l.count;
    t.elevation_deg = l.elevation_deg;
    t.azimuth_deg = l.start_azimuth_deg;
    t.irradiance = l.irradiance.front();
  } else if (l.type == "directional") {
    t.type = "directional";
    t.elevation_deg = l.elevation_deg;
    t.azimuth_deg = l.azimuth_deg;
    t.irradiance = l.irradiance.front();
  } else if (l.type == "dome") {
    t.type = "dome";
    t.irradiance = l.radiance.front() * M_PI;
  } else if (l.type == "rect") {
    t.type = "area";
    t.size_mm = l.width_mm;
  }
  return t;
}

std::vector<double> ToStd(const Eigen::Vector3d& v) { return {v.x(), v.y(), v.z()}; }

// The lights of `t` in the frame of `scene`'s camera.
std::vector<render::LightOptions> MakeLightOptions(const LightTemplate& t,
                                                   const render::SceneOptions& scene) {
  render::LightOptions o;
  if (t.type == "ring") {
    o.type = "ring";
    o.count = t.count;
    o.elevation_deg = t.elevation_deg;
    o.start_azimuth_deg = t.azimuth_deg;
    o.irradiance = {t.irradiance};
    return {o};
  }
  if (t.type == "directional") {
    o.type = "directional";
    o.elevation_deg = t.elevation_deg;
    o.azimuth_deg = t.azimuth_deg;
    o.irradiance = {t.irradiance};
    return {o};
  }
  if (t.type == "dome") {
    // A uniform dome of radiance L gives π L on a surface facing the camera,
    // as much as one directional light of irradiance π L at normal incidence.
    o.type = "dome";
    o.radiance = {t.irradiance / M_PI};
    return {o};
  }
  // Area: `count` square lights at `distance_mm` from the look-at point, in a
  // ring at the elevation, facing it; radiance such that each gives about the
  // template's irradiance there (L = E d² / A, a small source).
  const render::Camera camera(scene.camera);
  const Eigen::Matrix3d world_from_camera = camera.camera_from_world().rotation().transpose();
  const auto& la = scene.camera.look_at_mm;
  const Eigen::Vector3d look_at =
      la.size() == 3 ? Eigen::Vector3d(la[0], la[1], la[2]) : Eigen::Vector3d::Zero();
  std::vector<render::LightOptions> out;
  const double el = t.elevation_deg * M_PI / 180.0;
  for (int k = 0; k < t.count; ++k) {
    const double az = (t.azimuth_deg + 360.0 * k / t.count) * M_PI / 180.0;
    const Eigen::Vector3d d_camera(std::cos(el) * std::cos(az), std::cos(el) * std::sin(az),
                                   std::sin(el));
    const Eigen::Vector3d d = world_from_camera * d_camera;
    // The light's "up": the camera's z axis unless the light sits on it.
    Eigen::Vector3d up = world_from_camera * Eigen::Vector3d::UnitZ();
    if (std::abs(up.dot(d)) > 0.95) up = world_from_camera * Eigen::Vector3d::UnitY();
    render::LightOptions r;
    r.type = "rect";
    r.center_mm = ToStd(look_at + t.distance_mm * d);
    r.look_at_mm = ToStd(look_at);
    r.width_mm = r.height_mm = t.size_mm;
    r.up = ToStd(up);
    r.radiance = {t.irradiance * t.distance_mm * t.distance_mm / (t.size_mm * t.size_mm)};
    out.push_back(r);
  }
  return out;
}

// The ring, dome, ... a rig's light parameters describe.
bool FreesLights(const DesignSpace& space) {
  return std::any_of(space.parameters.begin(), space.parameters.end(),
                     [](const DesignParameter& p) { return p.name.rfind("lights.", 0) == 0; });
}

cv::Mat Luminance(const cv::Mat& bgr) {
  if (bgr.channels() == 1) return bgr;
  cv::Mat grey;
  cv::transform(bgr, grey, cv::Matx13f(0.0722f, 0.7152f, 0.2126f));
  return grey;
}

cv::Mat GreyRamp(const cv::Mat& value, const cv::Mat& mask) {
  double lo = 0.0, hi = 1.0;
  cv::minMaxLoc(value, &lo, &hi, nullptr, nullptr, mask);
  cv::Mat grey;
  value.convertTo(grey, CV_8U, hi > lo ? 255.0 / (hi - lo) : 0.0,
                  hi > lo ? -255.0 * lo / (hi - lo) : 0.0);
  grey.setTo(0, mask == 0);
  cv::Mat bgr;
  cv::cvtColor(grey, bgr, cv::COLOR_GRAY2BGR);
  return bgr;
}

double Median(std::vector<double> v) {
  if (v.empty()) return std::nan("");
  std::sort(v.begin(), v.end());
  const size_t n = v.size();
  return n % 2 == 1 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

void Summarise(double threshold, RigScore* s) {
  const double nan = std::nan("");
  s->min_visible_depth_um = nan;
  s->threshold_depth_um = nan;
  std::vector<double> cnr;
  double sum = 0.0, visible = 0.0, cd = 0.0, dd = 0.0;
  for (const DefectScore& d : s->defects) {
    cnr.push_back(d.cnr);
    sum += d.cnr;
    cd += d.cnr * d.depth_um;
    dd += d.depth_um * d.depth_um;
    if (d.cnr >= threshold) {
      visible += 1.0;
      if (std::isnan(s->min_visible_depth_um) || d.depth_um < s->min_visible_depth_um) {
        s->min_visible_depth_um = d.depth_um;
      }
    }
  }
  const double n = static_cast<double>(s->defects.size());
  s->mean_cnr = n > 0 ? sum / n : 0.0;
  s->median_cnr = n > 0 ? Median(cnr) : 0.0;
  s->visible_fraction = n > 0 ? visible / n : 0.0;
  if (cd > 0.0 && dd > 0.0) s->threshold_depth_um = threshold / (cd / dd);
}

std::string Num(double v) {
  if (std::isnan(v)) return "";
  char buf[32];
  std::snprintf(buf, sizeof(buf), "%.6g", v);
  return buf;
}

// `rig` with the values its light type ignores set to 0 (a dome's count,
// elevation and azimuth; a ring's size and distance), so that rigs that
// render the same compare equal.
Rig EffectiveRig(const DesignSpace& space, const Rig& rig) {
  std::string type;
  for (size_t i = 0; i < rig.size(); ++i) {
    if (space.parameters[i].name == "lights.type") type = space.parameters[i].Format(rig[i]);
  }
  if (type.empty()) return rig;
  Rig out = rig;
  for (size_t i = 0; i < rig.size(); ++i) {
    const std::string& name = space.parameters[i].name;
    const bool area_only = name == "lights.size_mm" || name == "lights.distance_mm";
    const bool ignored =
        (type == "dome" && (name == "lights.count" || name == "lights.elevation_deg" ||
                            name == "lights.azimuth_offset_deg" || area_only)) ||
        (type == "directional" && (name == "lights.count" || area_only)) ||
        (type == "ring" && area_only);
    if (ignored) out[i] = 0.0;
  }
  return out;
}

}  // namespace

render::SceneOptions ApplyRig(const render::SceneOptions& scene, const DesignSpace& space,
                              const Rig& rig) {
  FF_CHECK(rig.size() == space.parameters.size());
  render::SceneOptions s = scene;
  LightTemplate t = TemplateFromScene(scene.lights.front());
  for (size_t i = 0; i < rig.size(); ++i) {
    const DesignParameter& p = space.parameters[i];
    const double v = p.integer ? std::round(rig[i]) : rig[i];
    if (p.name == "lights.type") {
      t.type = p.Format(v);
    } else if (p.name == "lights.count") {
      t.count = static_cast<int>(v);
    } else if (p.name == "lights.elevation_deg") {
      t.elevation_deg = v;
    } else if (p.name == "lights.azimuth_offset_deg") {
      t.azimuth_deg = v;
    } else if (p.name == "lights.size_mm") {
      t.size_mm = v;
    } else if (p.name == "lights.distance_mm") {
      t.distance_mm = v;
    } else if (p.name == "camera.pixel_size_um") {
      const double aspect = static_cast<double>(scene.camera.height_px) / scene.camera.width_px;
      s.camera.width_px =
          std::max(8, static_cast<int>(std::lround(scene.camera.field_of_view_mm * 1000.0 / v)));
      s.camera.height_px = std::max(8, static_cast<int>(std::lround(s.camera.width_px * aspect)));
    } else if (p.name == "sensor.exposure") {
      s.sensor.exposure = v;
    } else if (p.name == "sensor.gain") {
      s.sensor.gain = v;
    } else if (p.name == "sensor.read_noise_electrons") {
      s.sensor.read_noise_electrons = v;
    } else if (p.name == "sensor.full_well_electrons") {
      s.sensor.full_well_electrons = v;
    } else {
      FF_CHECK_MSG(false, "unknown design parameter " << p.name);
    }
  }
  if (FreesLights(space)) s.lights = MakeLightOptions(t, s);
  return s;
}

void DesignOpticsOptions::Check() const {
  FF_CHECK_OPTION(!scene_path.empty(), "scene", "give the scene recipe");
  FF_CHECK_OPTION(!space_path.empty(), "space", "give the design space with --space SPACE.yaml");
  FF_CHECK_OPTION(!output_dir.empty(), "output", "give the output folder with -o");
  FF_CHECK_OPTION(threads >= 0, "threads", "use 0 (all cores) or a thread count");
}

// ---------------------------------------------------------------------------
// RigEvaluator

struct RigEvaluator::State {
  // One camera's geometry pass of one sample, and what the scoring needs of it.
  struct View {
    std::unique_ptr<render::Camera> camera;
    render::AovImages aov;
    // One CV_8UC1 mask per defect of the sample (empty: not in view).
    std::vector<cv::Mat> defect_masks;
    // Intact surface: on the part, outside every defect.
    cv::Mat intact;
  };
  struct Sample {
    render::BuiltScene built;
    std::map<std::pair<int, int>, View> views;
  };
  render::SceneOptions scene;
  DesignSpace space;
  int threads = 0;
  std::unique_ptr<ThreadPool> pool;
  std::vector<std::unique_ptr<Sample>> samples;
  DesignTimings timings;

  View& GetView(int s, const render::CameraOptions& camera) {
    if (!samples[s]) {
      samples[s] = std::make_unique<Sample>();
      samples[s]->built = render::BuildScene(scene, static_cast<uint64_t>(s));
    }
    Sample& sample = *samples[s];
    const std::pair<int, int> key(camera.width_px, camera.height_px);
    auto it = sample.views.find(key);
    if (it != sample.views.end()) return it->second;
    View v;
    v.camera = std::make_unique<render::Camera>(camera);
    v.aov = render::RenderAov(*sample.built.scene, *v.camera, *pool);
    const cv::Mat& id = v.aov.defect_id;
    for (size_t i = 0; i < sample.built.defects.size(); ++i) {
      cv::Mat m = id == static_cast<int>(i);
      v.defect_masks.push_back(cv::countNonZero(m) > 0 ? m : cv::Mat());
    }
    v.intact = (v.aov.mask != 0) & (id < 0);
    return sample.views.emplace(key, std::move(v)).first->second;
  }
};

RigEvaluator::RigEvaluator(const render::SceneOptions& scene, const DesignSpace& space, int threads)
    : state_(new State) {
  state_->scene = scene;
  state_->scene.render.threads = threads;
  state_->space = space;
  state_->threads = threads;
  state_->pool = std::make_unique<ThreadPool>(threads);
  state_->samples.resize(static_cast<size_t>(space.samples));
}

RigEvaluator::~RigEvaluator() { delete state_; }

const DesignTimings& RigEvaluator::timings() const { return state_->timings; }

RigScore RigEvaluator::Evaluate(const render::SceneOptions& rig_scene, RigImages* images) {
  State& st = *state_;
  const DesignSpace& space = st.space;
  RigScore score;
  for (int s = 0; s < space.samples; ++s) {
    auto t0 = Clock::now();
    State::View& view = st.GetView(s, rig_scene.camera);
    const render::BuiltScene& built = st.samples[s]->built;
    const auto& la = rig_scene.camera.look_at_mm;
    const Eigen::Vector3d look_at =
        la.size() == 3 ? Eigen::Vector3d(la[0], la[1], la[2]) : Eigen::Vector3d::Zero();
    const std::vector<render::Light> lights =
        render::MakeLights(rig_scene.lights, *view.camera, look_at);
    // Each sample has its own render and noise streams, the same for every rig.
    const uint64_t sample_seed = MixSeed(space.seed, static_cast<uint64_t>(s));
    render::IntegratorOptions integrator = render::MakeIntegratorOptions(rig_scene);
    integrator.seed = sample_seed;
    render::RenderedImages rendered =
        render::RenderDirect(*built.scene, *view.camera, lights, rig_scene.material, integrator,
                             *st.pool, &built.textures);
    render::SensorOptions sensor = rig_scene.sensor;
    sensor.seed = sample_seed;
    std::vector<cv::Mat> digital;
    for (size_t k = 0; k < rendered.images.size(); ++k) {
      digital.push_back(render::ApplySensor(rendered.images[k], sensor, k));
    }
    st.timings.render_s += Seconds(t0);

    // The maps the defects are scored in: one list of channels per map
    // (raw: one map per capture; otherwise one map).
    t0 = Clock::now();
    std::vector<std::vector<cv::Mat>> maps;
    // Per map, the intact surface its rings may use.
    std::vector<cv::Mat> allowed_of;
    cv::Mat allowed = view.intact;
    cv::Mat shown;
    CnrOptions cnr = space.cnr;
    if (space.processing == "raw") {
      for (const cv::Mat& d : digital) {
        maps.push_back({Luminance(d)});
        // A clipped pixel says nothing of the noise: the rings leave them
        // out, and a flat ring still has the quantisation's noise.
        allowed_of.push_back(sensor.enabled ? allowed & (maps.back()[0] < 0.999f) : allowed);
      }
      if (sensor.enabled) {
        const double lsb = 1.0 / (std::ldexp(1.0, sensor.bit_depth) - 1.0);
        cnr.min_noise_variance = lsb * lsb / 12.0;
      }
    } else {
      ps::Capture capture;
      capture.images = digital;
      capture.mask = view.aov.mask;
      const Eigen::Matrix3f camera_from_world =
          view.camera->camera_from_world().rotation().cast<float>();
      for (const render::Light& l : lights) {
        Eigen::Vector3f d = l.kind == render::LightKind::kDirectional
                                ? l.direction
                                : (l.position - look_at.cast<float>()).normalized();
        d = (camera_from_world * d).normalized();
        capture.light_directions.emplace_back(d.x(), d.y(), d.z());
        capture.light_intensities.emplace_back(1.0, 1.0, 1.0);
      }
      capture.material = std::make_shared<render::Material>(rig_scene.material);
      ps::SolverOptions solver;
      solver.solver = space.ps_solver;
      solver.threads = st.threads;
      const ps::SolverResult solved = ps::Solve(capture, solver);
      allowed = allowed & (solved.valid != 0);
      if (space.processing == "normals") {
        std::vector<cv::Mat> xyz;
        cv::split(solved.normal, xyz);
        maps.push_back({xyz[0], xyz[1]});
        if (images && s == 0) {
          cv::Mat bgr;
          cv::Mat rgb01 = (solved.normal + cv::Scalar::all(1.0)) * 0.5;
          cv::cvtColor(rgb01, bgr, cv::COLOR_RGB2BGR);
          bgr.convertTo(shown, CV_8UC3, 255.0);
        }
      } else {
        const cv::Mat height = ps::HeightFromNormals(solved.normal, solved.valid, {});
        if (space.processing == "height") {
          maps.push_back({height});
        } else {
          ps::CurvatureOptions c;
          c.smoothing_sigma_px = 1.0;
          maps.push_back({ps::ComputeCurvature(height, solved.valid, c).mean});
        }
        if (images && s == 0) shown = GreyRamp(maps.back()[0], solved.valid);
      }
    }
    if (allowed_of.empty()) allowed_of.push_back(allowed);
    st.timings.processing_s += Seconds(t0);

    t0 = Clock::now();
    for (size_t i = 0; i < view.defect_masks.size(); ++i) {
      const cv::Mat& mask = view.defect_masks[i];
      if (mask.empty()) {
        ++score.unscored;
        continue;
      }
      DefectScore d;
      d.sample = s;
      d.defect = static_cast<int>(i);
      d.type = built.defects[i].type;
      d.depth_um = built.defects[i].max_depth_um;
      d.cnr = -1.0;
      cv::Mat ring;
      for (size_t m = 0; m < maps.size(); ++m) {
        const cv::Mat& allowed_here = allowed_of[std::min(m, allowed_of.size() - 1)];
        if (ring.empty() || allowed_of.size() > 1) ring = IntactRing(mask, allowed_here, cnr);
        const double c = DefectCnr(maps[m], mask, ring, cnr);
        if (c > d.cnr) {
          d.cnr = c;
          if (space.processing == "raw") d.best_capture = static_cast<int>(m);
        }
      }
      if (d.cnr < 0.0) {
        ++score.unscored;
        continue;
      }
      score.defects.push_back(d);
    }
    st.timings.scoring_s += Seconds(t0);

    if (images && s == 0) {
      images->captures.clear();
      for (size_t k = 0; k < digital.size() && k < 8; ++k) {
        cv::Mat c8;
        digital[k].convertTo(c8, CV_8U, 255.0);
        images->captures.push_back(c8);
      }
      if (space.processing == "raw") {
        int best = 0;
        for (const DefectScore& d : score.defects) {
          if (d.sample == 0) {
            best = std::max(0, d.best_capture);
            break;
          }
        }
        shown = images->captures.empty() ? cv::Mat() : images->captures[best];
      }
      images->map = shown;
      images->defect_mask = (view.aov.defect_id >= 0);
    }
  }
  Summarise(space.cnr_threshold, &score);
  ++st.timings.rigs_rendered;
  return score;
}

// ---------------------------------------------------------------------------
// Files

std::string DesignsCsv(const DesignSpace& space, const std::vector<DesignRow>& rows) {
  std::string out = "rig,source";
  for (const DesignParameter& p : space.parameters) out += "," + p.name;
  out +=
      ",mean_cnr,median_cnr,visible_fraction,min_visible_depth_um,threshold_depth_um,defects,"
      "unscored\n";
  for (size_t i = 0; i < rows.size(); ++i) {
    const DesignRow& r = rows[i];
    out += std::to_string(i) + "," + r.source;
    for (size_t k = 0; k < space.parameters.size(); ++k) {
      out += ",";
      if (k < r.rig.size()) out += space.parameters[k].Format(r.rig[k]);
    }
    const RigScore& s = r.score;
    out += "," + Num(s.mean_cnr) + "," + Num(s.median_cnr) + "," + Num(s.visible_fraction) + "," +
           Num(s.min_visible_depth_um) + "," + Num(s.threshold_depth_um) + "," +
           std::to_string(s.defects.size()) + "," + std::to_string(s.unscored) + "\n";
  }
  return out;
}

namespace {

std::string DefectsCsv(const std::vector<DesignRow>& rows) {
  std::string out = "rig,sample,defect,type,depth_um,cnr,best_capture\n";
  for (size_t i = 0; i < rows.size(); ++i) {
    for (const DefectScore& d : rows[i].score.defects) {
      out += std::to_string(i) + "," + std::to_string(d.sample) + "," + std::to_string(d.defect) +
             "," + d.type + "," + Num(d.depth_um) + "," + Num(d.cnr) + "," +
             (d.best_capture >= 0 ? std::to_string(d.best_capture) : std::string()) + "\n";
    }
  }
  return out;
}

YAML::Node Seq(const std::vector<double>& v) {
  YAML::Node n(YAML::NodeType::Sequence);
  for (const double x : v) n.push_back(x);
  n.SetStyle(YAML::EmitterStyle::Flow);
  return n;
}

YAML::Node LightNode(const render::LightOptions& l) {
  YAML::Node n;
  n["type"] = l.type;
  const auto power = [](const std::vector<double>& v) {
    return v.size() == 1 ? YAML::Node(v[0]) : Seq(v);
  };
  if (l.type == "ring") {
    n["count"] = l.count;
    n["elevation_deg"] = l.elevation_deg;
    n["start_azimuth_deg"] = l.start_azimuth_deg;
    n["irradiance"] = power(l.irradiance);
  } else if (l.type == "directional") {
    n["azimuth_deg"] = l.azimuth_deg;
    n["elevation_deg"] = l.elevation_deg;
    n["irradiance"] = power(l.irradiance);
  } else if (l.type == "dome") {
    n["radiance"] = power(l.radiance);
  } else {
    n["center_mm"] = Seq(l.center_mm);
    n["look_at_mm"] = Seq(l.look_at_mm);
    n["width_mm"] = l.width_mm;
    n["height_mm"] = l.height_mm;
    n["up"] = Seq(l.up);
    n["radiance"] = power(l.radiance);
  }
  n.SetStyle(YAML::EmitterStyle::Flow);
  return n;
}

// A path of the scene file, made absolute so that best.yaml finds it from OUT.
void AbsolutePath(YAML::Node node, const fs::path& scene_dir) {
  if (!node || !node.IsScalar()) return;
  const fs::path p(node.as<std::string>());
  if (p.is_relative() && fs::exists(scene_dir / p)) {
    node = fs::absolute(scene_dir / p).lexically_normal().string();
  }
}

}  // namespace

std::string BestSceneYaml(const std::string& scene_path, const render::SceneOptions& scene,
                          const DesignSpace& space, const Rig& rig) {
  YAML::Node root;
  try {
    root = YAML::LoadFile(scene_path);
  } catch (const YAML::Exception& e) {
    throw Error("cannot read the scene recipe: " + std::string(e.what()), scene_path,
                "check that the file exists and is YAML");
  }
  const render::SceneOptions best = ApplyRig(scene, space, rig);
  if (FreesLights(space)) {
    YAML::Node lights(YAML::NodeType::Sequence);
    for (const render::LightOptions& l : best.lights) lights.push_back(LightNode(l));
    root["lights"] = lights;
  }
  for (const DesignParameter& p : space.parameters) {
    if (p.name == "camera.pixel_size_um") {
      // The image size in one place: the camera's.
      if (root["render"] && root["render"].IsMap()) {
        root["render"].remove("width");
        root["render"].remove("height");
      }
      root["camera"]["width_px"] = best.camera.width_px;
      root["camera"]["height_px"] = best.camera.height_px;
    } else if (p.name.rfind("sensor.", 0) == 0) {
      const std::string key = p.name.substr(7);
      const render::SensorOptions& s = best.sensor;
      const double v = key == "exposure"              ? s.exposure
                       : key == "gain"                ? s.gain
                       : key == "full_well_electrons" ? s.full_well_electrons
                                                      : s.read_noise_electrons;
      root["sensor"][key] = v;
    }
  }
  // The material's files, found from OUT too.
  const fs::path scene_dir = fs::path(scene_path).parent_path();
  if (YAML::Node m = root["material"]; m && m.IsMap()) {
    AbsolutePath(m["file"], scene_dir);
    if (YAML::Node t = m["textures"]; t && t.IsMap()) {
      for (auto it = t.begin(); it != t.end(); ++it) AbsolutePath(it->second, scene_dir);
    }
  }
  YAML::Emitter e;
  e << root;
  std::string text = "# The best rig of `flawforge design-optics` for " +
                     fs::path(scene_path).filename().string() + " (designs.csv, report.html).\n";
  for (size_t i = 0; i < rig.size(); ++i) {
    text += "#   " + space.parameters[i].name + ": " + space.parameters[i].Format(rig[i]) + "\n";
  }
  return text + e.c_str() + "\n";
}

// ---------------------------------------------------------------------------
// The search

DesignOpticsResult RunDesignOptics(const DesignOpticsOptions& options) {
  options.Check();
  render::SceneOptions scene = render::LoadScene(options.scene_path);
  const DesignSpace space = LoadDesignSpace(options.space_path, scene);
  scene.seed = space.seed;
  scene.sensor.seed = space.seed;
  pipeline::OutputFolder folder(options.output_dir, "design-optics");
  const fs::path out(options.output_dir);

  RigEvaluator evaluator(scene, space, options.threads);
  DesignOpticsResult result;
  RigImages baseline_images;
  result.rows.push_back({"baseline", {}, evaluator.Evaluate(scene, &baseline_images)});
  // A rig already scored (or one that differs only in parameters its light
  // type ignores, such as a dome's elevation) is not rendered again.
  std::map<Rig, size_t> seen;
  const auto evaluate = [&](const Rig& rig, const std::string& source) -> const RigScore& {
    const Rig key = EffectiveRig(space, rig);
    const auto it = seen.find(key);
    if (it != seen.end()) {
      const size_t row = it->second;
      if (result.rows[row].rig != rig) result.rows.push_back({source, rig, result.rows[row].score});
      return result.rows[row].score;
    }
    result.rows.push_back({source, rig, evaluator.Evaluate(ApplyRig(scene, space, rig))});
    seen[key] = result.rows.size() - 1;
    return result.rows.back().score;
  };
  if (space.search == "grid") {
    for (const Rig& rig : GridRigs(space)) evaluate(rig, "grid");
  } else {
    // Every combination of the discrete parameters (labels, integers) is a
    // start; NLopt's subplex searches the continuous ones from the middle of
    // their ranges, with an equal share of the budget per start.
    DesignSpace discrete_space = space;
    std::vector<size_t> continuous;
    discrete_space.parameters.clear();
    std::vector<size_t> discrete;
    for (size_t i = 0; i < space.parameters.size(); ++i) {
      const DesignParameter& p = space.parameters[i];
      if (p.categorical() || p.integer || p.lo == p.hi) {
        discrete.push_back(i);
        discrete_space.parameters.push_back(p);
      } else {
        continuous.push_back(i);
      }
    }
    const std::vector<Rig> starts = GridRigs(discrete_space);
    const int per_start = std::max(1, space.max_evaluations / static_cast<int>(starts.size()));
    nlopt::srand(space.seed);
    for (const Rig& start : starts) {
      Rig rig(space.parameters.size());
      for (size_t k = 0; k < discrete.size(); ++k) rig[discrete[k]] = start[k];
      const auto place = [&](const std::vector<double>& x) {
        for (size_t k = 0; k < continuous.size(); ++k) {
          const DesignParameter& p = space.parameters[continuous[k]];
          rig[continuous[k]] = p.lo + std::clamp(x[k], 0.0, 1.0) * (p.hi - p.lo);
        }
        return rig;
      };
      const unsigned n = static_cast<unsigned>(continuous.size());
      if (n == 0 || per_start == 1) {
        evaluate(place(std::vector<double>(n, 0.5)), "optimize");
        continue;
      }
      nlopt::opt opt(nlopt::LN_SBPLX, n);
      opt.set_lower_bounds(std::vector<double>(n, 0.0));
      opt.set_upper_bounds(std::vector<double>(n, 1.0));
      opt.set_maxeval(per_start);
      opt.set_xtol_abs(1e-3);
      opt.set_initial_step(std::vector<double>(n, 0.25));
      using Objective = std::function<double(const std::vector<double>&)>;
      Objective objective = [&](const std::vector<double>& x) {
        return evaluate(place(x), "optimize").mean_cnr;
      };
      opt.set_max_objective([](const std::vector<double>& x, std::vector<double>& /*grad*/,
                               void* data) { return (*static_cast<Objective*>(data))(x); },
                            &objective);
      std::vector<double> x(n, 0.5);
      double best = 0.0;
      try {
        opt.optimize(x, best);
      } catch (const nlopt::roundoff_limited&) {
        // The best point so far stands.
      }
    }
  }
  // The best searched rig (rows[0] is the baseline).
  result.best = result.rows.size() > 1 ? 1 : 0;
  for (size_t i = 1; i < result.rows.size(); ++i) {
    if (result.rows[i].score.mean_cnr > result.rows[result.best].score.mean_cnr) result.best = i;
  }
  RigImages best_images;
  const DesignRow& best = result.rows[result.best];
  evaluator.Evaluate(result.best == 0 ? scene : ApplyRig(scene, space, best.rig), &best_images);
  result.timings = evaluator.timings();

  result.designs_csv = (out / "designs.csv").string();
  result.defects_csv = (out / "defects.csv").string();
  result.best_yaml = (out / "best.yaml").string();
  result.report_html = (out / "report.html").string();
  WriteFileAtomic(result.designs_csv, DesignsCsv(space, result.rows));
  WriteFileAtomic(result.defects_csv, DefectsCsv(result.rows));
  WriteFileAtomic(result.best_yaml, BestSceneYaml(options.scene_path, scene, space, best.rig));
  const DesignReportInput report{options.scene_path, &space,           &result.rows,
                                 result.best,        &baseline_images, &best_images};
  WriteFileAtomic(result.report_html, DesignReportHtml(report));
  folder.Done();
  return result;
}

}  // namespace flawforge::design
