// `flawforge design-optics SCENE.yaml --space SPACE.yaml -o OUT`: which
// inspection rig shows a scene's defects best. The rig parameters a SPACE.yaml
// frees (lights, camera sampling, sensor) are swept on a grid or optimised by
// NLopt (derivative-free); every rig renders the same defect samples, each
// render goes through the sensor model and the chosen processing, and each
// defect is scored by its contrast-to-noise ratio (cnr.h).
//
//   version: 1
//   samples: 3              # defect draws of the scene (sample indices 0..2)
//   seed: 7                 # optional: replaces the scene's seed
//   processing: raw         # raw | normals | height | curvature
//   cnr_threshold: 3        # a defect counts as visible at CNR >= this
//   search: grid            # grid | optimize (NLopt, LN_SBPLX)
//   max_evaluations: 40     # optimize: rigs rendered at most
//   ps_solver: lambertian   # normals / height / curvature: lambertian | robust | material
//   lights:
//     type: [ring, dome]                       # ring | directional | dome | area
//     count: [4, 8]                            # ring and area
//     elevation_deg: {range: [15, 75], steps: 5}
//     azimuth_offset_deg: [0, 22.5]
//     size_mm: [5, 20]                         # area: side of each square light
//     distance_mm: 100                         # area: from the look-at point
//   camera:
//     pixel_size_um: [35, 70]                  # on the part (orthographic, field_of_view_mm)
//   sensor:
//     exposure: [0.5, 1, 2]
//     read_noise_electrons: [2, 10]
//
// A value is a number or label (fixed), a list (the grid; the optimiser
// searches between its smallest and largest number), or {range: [lo, hi],
// steps: N} (N evenly spaced grid values; the optimiser's bounds). Parameters
// left out keep the scene's rig: its first `lights:` entry gives the type,
// count, elevation, azimuth and power of a freed light rig; with no `lights`
// key at all the scene's lights are kept as they are.
//
// Writes OUT/designs.csv (one row per rig: rig 0 the scene's own rig, the
// baseline, then every rig of the search), OUT/defects.csv (one row per rig
// and defect: depth and CNR), OUT/best.yaml (the scene with the best rig, a
// valid `flawforge render` recipe) and OUT/report.html.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "flawforge/design/cnr.h"
#include "flawforge/recipe/dict.h"
#include "flawforge/render/scene.h"

namespace flawforge::design {

// One parameter the space frees.
struct DesignParameter {
  // Dotted name: "lights.elevation_deg", "lights.type", "sensor.exposure".
  std::string name;
  // Grid values of a numeric parameter.
  std::vector<double> values;
  // Labels of a categorical parameter (values then holds their indices).
  std::vector<std::string> labels;
  // Optimiser bounds (numeric): the smallest and largest grid value.
  double lo = 0.0, hi = 0.0;
  // Whether the value is rounded to an integer (counts, bit depth).
  bool integer = false;
  // file:line:column of the key in SPACE.yaml.
  std::string where;
  bool categorical() const { return !labels.empty(); }
  // The value `v` as written in designs.csv and best.yaml.
  std::string Format(double v) const;
};

// A parsed SPACE.yaml.
struct DesignSpace {
  // Defect draws scored per rig (sample indices 0 .. samples - 1).
  int samples = 3;
  // Seed of the defects, the renders and the sensor noise (the scene's unless given).
  uint64_t seed = 0;
  // What the defects are seen in: "raw", "normals", "height" or "curvature".
  std::string processing = "raw";
  // A defect is visible at CNR >= this.
  double cnr_threshold = 3.0;
  // "grid" (every combination of the values) or "optimize" (NLopt).
  std::string search = "grid";
  // optimize: most rigs rendered (the baseline not counted).
  int max_evaluations = 40;
  // Photometric-stereo solver for normals, height and curvature.
  std::string ps_solver = "lambertian";
  // Where each defect's ring of intact surface lies.
  CnrOptions cnr;
  // The freed parameters, in file order (lights, camera, sensor).
  std::vector<DesignParameter> parameters;
  // Throws flawforge::Error naming the bad field.
  void Check() const;
};

// Reads SPACE.yaml's root against the scene it will vary: every key read,
// unknown keys, empty ranges and parameters the scene cannot take are
// flawforge::Errors with file:line and a fix.
DesignSpace ParseDesignSpace(const recipe::Dict& root, const render::SceneOptions& scene);
// Loads and parses SPACE.yaml.
DesignSpace LoadDesignSpace(const std::string& path, const render::SceneOptions& scene);

// A point of the space: one value per DesignSpace::parameters entry (a label's
// index for categorical ones).
using Rig = std::vector<double>;

// Every rig of the grid, the last parameter varying fastest.
std::vector<Rig> GridRigs(const DesignSpace& space);

// The scene with `rig` applied: its lights, camera size or sensor replaced.
render::SceneOptions ApplyRig(const render::SceneOptions& scene, const DesignSpace& space,
                              const Rig& rig);

// The score of one defect under one rig.
struct DefectScore {
  int sample = 0;
  // Index of the defect in its sample.
  int defect = 0;
  std::string type;
  double depth_um = 0.0;
  // Contrast-to-noise ratio (for raw: of the best capture).
  double cnr = 0.0;
  // raw: index of the capture that gave it; else -1.
  int best_capture = -1;
};

// The score of one rig.
struct RigScore {
  // Every scored defect (sample order, then defect order).
  std::vector<DefectScore> defects;
  // Defects drawn but left unscored (outside the view, or no ring around them).
  int unscored = 0;
  // Mean CNR over the scored defects: what the search maximises.
  double mean_cnr = 0.0;
  // Median CNR.
  double median_cnr = 0.0;
  // Share of the scored defects with CNR >= the threshold.
  double visible_fraction = 0.0;
  // Smallest depth among the visible defects, µm (NaN: none visible).
  double min_visible_depth_um = 0.0;
  // Depth at which the least-squares line CNR = k × depth reaches the
  // threshold, µm (NaN: k <= 0): a detection limit between the sampled depths.
  double threshold_depth_um = 0.0;
};

// Images of sample 0 kept for the report.
struct RigImages {
  // The captures after the sensor (8-bit BGR, one per light, at most 8).
  std::vector<cv::Mat> captures;
  // The processed map shown (8-bit BGR): raw: the best capture; normals:
  // (n + 1) / 2; height and curvature: a grey ramp.
  cv::Mat map;
  // CV_8UC1 defect mask of sample 0.
  cv::Mat defect_mask;
};

// Where an evaluation's time went, seconds (summed over every rig).
struct DesignTimings {
  double render_s = 0.0;
  double processing_s = 0.0;
  double scoring_s = 0.0;
  // Rigs rendered (each over every sample).
  int rigs_rendered = 0;
};

// Renders rigs of one scene over the space's samples, building each sample's
// geometry once (and its geometry pass once per camera).
class RigEvaluator {
 public:
  // `threads` workers for the renderer and the solver (0: all cores).
  RigEvaluator(const render::SceneOptions& scene, const DesignSpace& space, int threads);
  ~RigEvaluator();
  RigEvaluator(const RigEvaluator&) = delete;
  RigEvaluator& operator=(const RigEvaluator&) = delete;
  // Scores the scene `rig_scene` (ApplyRig's); fills `images` from sample 0 if given.
  RigScore Evaluate(const render::SceneOptions& rig_scene, RigImages* images = nullptr);
  const DesignTimings& timings() const;

 private:
  struct State;
  State* state_;
};

// What `flawforge design-optics` was asked to do.
struct DesignOpticsOptions {
  std::string scene_path;
  std::string space_path;
  // Output folder (new or empty).
  std::string output_dir;
  // Worker threads (0: all cores).
  int threads = 0;
  // Throws flawforge::Error naming the missing field.
  void Check() const;
};

// One row of designs.csv.
struct DesignRow {
  // "baseline" (the scene's rig) or "grid" / "optimize".
  std::string source;
  // Parameter values (empty for the baseline).
  Rig rig;
  RigScore score;
};

// What RunDesignOptics did.
struct DesignOpticsResult {
  std::vector<DesignRow> rows;
  // Index into rows of the best rig (highest mean CNR; the first of equals).
  size_t best = 0;
  DesignTimings timings;
  // The files written.
  std::string designs_csv, defects_csv, best_yaml, report_html;
};

// Runs the search and writes OUT. Throws flawforge::Error for a bad scene or
// space, or an output folder that is not new or empty.
DesignOpticsResult RunDesignOptics(const DesignOpticsOptions& options);

// designs.csv's text for `rows` of `space`.
std::string DesignsCsv(const DesignSpace& space, const std::vector<DesignRow>& rows);

// The scene file's YAML text with the lights, camera and sensor of `rig`
// (parameters of `space`) in place of its own, for `flawforge render`.
std::string BestSceneYaml(const std::string& scene_path, const render::SceneOptions& scene,
                          const DesignSpace& space, const Rig& rig);

}  // namespace flawforge::design
