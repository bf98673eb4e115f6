// design-optics on a scene whose answer is known: a matte (Lambertian) plate
// with shallow dents, whose walls tilt the surface a little, so that a light
// nearer the surface (raking) changes their shading more than a steep one.
#include "flawforge/design/optics_design.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <limits>
#include <string>

#include "flawforge/pipeline/render.h"
#include "flawforge/testing/test_util.h"
#include "flawforge/util/file.h"

namespace flawforge::design {
namespace {

using testing::ErrorOf;
using testing::ScratchDir;

// Two dents of 5–40 µm per sample on a 10 mm matte plate, 64 px, an 8 mm view.
constexpr const char* kPlate = R"(version: 1
seed: 3
part: {type: plate, width_mm: 10, height_mm: 10, edge_length_mm: 0.5}
defects:
  - {type: dent, count: 2, depth_um: {uniform: [5, 40]}, radius_mm: 1.0}
refine: {max_edge_um: 80, margin_mm: 0.1}
material: {type: lambert, albedo: [0.8, 0.8, 0.8]}
camera: {type: orthographic, field_of_view_mm: 8, position_mm: [0, 0, 100],
         look_at_mm: [0, 0, 0], up: [0, 1, 0]}
lights:
  - {type: ring, count: 4, elevation_deg: 45, irradiance: 2.0}
render: {width: 64, height: 64, spp: 1, bounces: 0}
sensor: {enabled: true, full_well_electrons: 10000, read_noise_electrons: 2, bit_depth: 16}
)";

constexpr const char* kElevations = R"(version: 1
samples: 3
processing: raw
lights:
  elevation_deg: [15, 30, 45, 60, 75]
)";

std::string Write(const ScratchDir& dir, const std::string& name, const std::string& text) {
  std::ofstream(dir / name) << text;
  return (dir / name).string();
}

DesignOpticsResult RunSpace(const ScratchDir& dir, const std::string& space, const std::string& out,
                            int threads = 2, const std::string& scene = kPlate) {
  DesignOpticsOptions o;
  o.scene_path = Write(dir, "scene.yaml", scene);
  o.space_path = Write(dir, "space.yaml", space);
  o.output_dir = (dir / out).string();
  o.threads = threads;
  return RunDesignOptics(o);
}

double OrInfinity(double v) { return std::isnan(v) ? std::numeric_limits<double>::infinity() : v; }

TEST(DesignOptics, RakingLightWinsWithRawCaptures) {
  ScratchDir dir;
  const DesignOpticsResult r = RunSpace(dir, kElevations, "out");
  ASSERT_EQ(r.rows.size(), 6u);  // the baseline and five rigs
  EXPECT_EQ(r.rows[0].source, "baseline");
  for (size_t i = 1; i < r.rows.size(); ++i) {
    EXPECT_EQ(r.rows[i].score.defects.size(), 6u) << "rig " << i;
    if (i + 1 < r.rows.size()) {
      // Lower light, better score: 15° > 30° > 45° > 60° > 75°.
      EXPECT_GT(r.rows[i].score.mean_cnr, r.rows[i + 1].score.mean_cnr) << "rig " << i;
      // The smallest visible depth and the detection limit grow as the light rises.
      EXPECT_LE(OrInfinity(r.rows[i].score.min_visible_depth_um),
                OrInfinity(r.rows[i + 1].score.min_visible_depth_um));
      EXPECT_LT(r.rows[i].score.threshold_depth_um, r.rows[i + 1].score.threshold_depth_um);
    }
  }
  EXPECT_EQ(r.best, 1u);
  EXPECT_EQ(r.rows[1].rig, Rig{15.0});
  // The lowest light sees a dent the highest does not.
  EXPECT_FALSE(std::isnan(r.rows[1].score.min_visible_depth_um));
  EXPECT_GT(r.rows[1].score.visible_fraction, r.rows[5].score.visible_fraction);
  // The baseline is the scene's ring at 45°: the same as the 45° rig.
  EXPECT_DOUBLE_EQ(r.rows[0].score.mean_cnr, r.rows[3].score.mean_cnr);

  // designs.csv: a header and a row per rig, in order.
  const std::string csv = ReadFile(r.designs_csv);
  EXPECT_EQ(std::count(csv.begin(), csv.end(), '\n'), 7);
  EXPECT_EQ(csv.rfind("rig,source,lights.elevation_deg,mean_cnr,", 0), 0u) << csv;
  EXPECT_NE(csv.find("\n1,grid,15,"), std::string::npos) << csv;
  EXPECT_NE(csv.find("\n5,grid,75,"), std::string::npos) << csv;
  // defects.csv: a row per rig and defect.
  const std::string defects = ReadFile(r.defects_csv);
  EXPECT_EQ(std::count(defects.begin(), defects.end(), '\n'), 1 + 6 * 6);
  // The report: a chart per parameter and the captures as inline PNGs.
  const std::string html = ReadFile(r.report_html);
  EXPECT_NE(html.find("<svg"), std::string::npos);
  EXPECT_NE(html.find("data:image/png;base64,"), std::string::npos);
  EXPECT_EQ(html.find("http://"), html.find("http://www.w3.org/2000/svg"));  // nothing fetched
}

TEST(DesignOptics, BestYamlIsASceneWithTheBestRigThatRenders) {
  ScratchDir dir;
  const DesignOpticsResult r = RunSpace(dir, kElevations, "out");
  const render::SceneOptions best = render::LoadScene(r.best_yaml);
  ASSERT_EQ(best.lights.size(), 1u);
  EXPECT_EQ(best.lights[0].type, "ring");
  EXPECT_EQ(best.lights[0].count, 4);
  EXPECT_DOUBLE_EQ(best.lights[0].elevation_deg, 15.0);
  EXPECT_DOUBLE_EQ(best.lights[0].irradiance[0], 2.0);
  EXPECT_EQ(best.camera.width_px, 64);
  EXPECT_EQ(best.seed, 3u);
  const pipeline::SceneImages images = pipeline::RenderSceneImages(best, 2);
  EXPECT_EQ(images.linear.size(), 4u);
  EXPECT_EQ(images.light_directions_camera.size(), 4u);
  EXPECT_NEAR(images.light_directions_camera[0][2], std::sin(15.0 * M_PI / 180.0), 1e-5);
}

TEST(DesignOptics, SameSeedSameBytesOnOneAndTwoThreads) {
  ScratchDir dir;
  const std::string space = std::string(kElevations) + "seed: 11\n";
  const DesignOpticsResult one = RunSpace(dir, space, "one", 1);
  const DesignOpticsResult two = RunSpace(dir, space, "two", 2);
  EXPECT_EQ(ReadFile(one.designs_csv), ReadFile(two.designs_csv));
  EXPECT_EQ(ReadFile(one.defects_csv), ReadFile(two.defects_csv));
  EXPECT_EQ(ReadFile(one.best_yaml), ReadFile(two.best_yaml));
  // Another seed draws other defects.
  const DesignOpticsResult other =
      RunSpace(dir, std::string(kElevations) + "seed: 12\n", "other", 2);
  EXPECT_NE(ReadFile(one.defects_csv), ReadFile(other.defects_csv));
}

TEST(DesignOptics, NormalsAndTypesGrid) {
  ScratchDir dir;
  const DesignOpticsResult r = RunSpace(dir, R"(version: 1
samples: 2
processing: normals
lights:
  type: [ring, area]
  count: [4, 8]
  elevation_deg: [30, 60]
)",
                                        "out");
  ASSERT_EQ(r.rows.size(), 9u);
  // In every (type, count) pair, 30° beats 60°; every rig scored every defect.
  for (size_t i = 1; i < r.rows.size(); i += 2) {
    EXPECT_EQ(r.rows[i].rig[2], 30.0);
    EXPECT_GT(r.rows[i].score.mean_cnr, r.rows[i + 1].score.mean_cnr) << "rig " << i;
    EXPECT_EQ(r.rows[i].score.unscored, 0);
  }
  const render::SceneOptions best = render::LoadScene(r.best_yaml);
  const std::string type = r.rows[r.best].rig[0] == 0.0 ? "ring" : "rect";
  EXPECT_EQ(best.lights[0].type, type);
}

TEST(DesignOptics, OptimizeFindsALowLight) {
  ScratchDir dir;
  const DesignOpticsResult r = RunSpace(dir, R"(version: 1
samples: 2
search: optimize
max_evaluations: 8
lights:
  elevation_deg: {range: [15, 75], steps: 3}
)",
                                        "out");
  ASSERT_GE(r.rows.size(), 3u);
  EXPECT_LE(r.rows.size(), 9u);
  EXPECT_EQ(r.rows[1].rig, Rig{45.0});  // the start: the middle of the range
  EXPECT_LT(r.rows[r.best].rig[0], 30.0);
  EXPECT_GT(r.rows[r.best].score.mean_cnr, r.rows[0].score.mean_cnr);
}

TEST(DesignOptics, SensorAndPixelSizeParameters) {
  ScratchDir dir;
  const DesignOpticsResult r = RunSpace(dir, R"(version: 1
samples: 2
camera:
  pixel_size_um: [125, 250]
sensor:
  read_noise_electrons: [2, 200]
)",
                                        "out");
  ASSERT_EQ(r.rows.size(), 5u);
  // More read noise, lower CNR, at either pixel size.
  EXPECT_GT(r.rows[1].score.mean_cnr, r.rows[2].score.mean_cnr);
  EXPECT_GT(r.rows[3].score.mean_cnr, r.rows[4].score.mean_cnr);
  const render::SceneOptions best = render::LoadScene(r.best_yaml);
  const double pixel = r.rows[r.best].rig[0];
  EXPECT_EQ(best.camera.width_px, pixel == 125.0 ? 64 : 32);
  EXPECT_DOUBLE_EQ(best.sensor.read_noise_electrons, r.rows[r.best].rig[1]);
}

// The error of a space `text` against the plate scene (or `scene`).
std::string SpaceError(const std::string& text, const std::string& scene = kPlate) {
  ScratchDir dir("DesignOpticsSpaceError");
  const render::SceneOptions s = render::LoadScene(Write(dir, "scene.yaml", scene));
  const std::string path = Write(dir, "space.yaml", text);
  return ErrorOf([&] { LoadDesignSpace(path, s); });
}

TEST(DesignOptics, BadSpacesSayWhereAndHowToFix) {
  std::string e = SpaceError("version: 1\nlights:\n  elevation: [15, 30]\n");
  EXPECT_NE(e.find("space.yaml:3:"), std::string::npos) << e;
  EXPECT_NE(e.find("elevation_deg"), std::string::npos) << e;  // the nearest key
  e = SpaceError("version: 1\nlights:\n  elevation_deg: {range: [60, 15]}\n");
  EXPECT_NE(e.find("empty"), std::string::npos) << e;
  EXPECT_NE(e.find("space.yaml:3:"), std::string::npos) << e;
  EXPECT_NE(e.find("lo <= hi"), std::string::npos) << e;
  e = SpaceError("version: 1\nlights:\n  count: []\n");
  EXPECT_NE(e.find("is empty"), std::string::npos) << e;
  EXPECT_NE(e.find("space.yaml:3:"), std::string::npos) << e;
  e = SpaceError("version: 1\nlights:\n  type: [ring, laser]\n");
  EXPECT_NE(e.find("laser"), std::string::npos) << e;
  EXPECT_NE(e.find("dome"), std::string::npos) << e;
  e = SpaceError("version: 1\nlights:\n  elevation_deg: [0, 45]\n");
  EXPECT_NE(e.find("out of range"), std::string::npos) << e;
  // Parameters the scene (or the rest of the space) cannot take.
  std::string pinhole = kPlate;
  pinhole.replace(pinhole.find("type: orthographic, field_of_view_mm: 8"), 39,
                  "type: pinhole, focal_length_mm: 50, sensor_width_mm: 10");
  e = SpaceError("version: 1\ncamera:\n  pixel_size_um: [50, 100]\n", pinhole);
  EXPECT_NE(e.find("orthographic"), std::string::npos) << e;
  EXPECT_NE(e.find("space.yaml:3:"), std::string::npos) << e;
  std::string no_sensor = kPlate;
  no_sensor.replace(no_sensor.find("enabled: true"), 13, "enabled: false");
  e = SpaceError("version: 1\nsensor:\n  exposure: [1, 2]\n", no_sensor);
  EXPECT_NE(e.find("sensor is disabled"), std::string::npos) << e;
  EXPECT_NE(e.find("fix:"), std::string::npos) << e;
  e = SpaceError("version: 1\nlights:\n  type: dome\n  count: [4, 8]\n");
  EXPECT_NE(e.find("space.yaml:4:"), std::string::npos) << e;
  EXPECT_NE(e.find("drop lights.count"), std::string::npos) << e;
  e = SpaceError("version: 1\nprocessing: normals\nlights:\n  type: [ring, dome]\n");
  EXPECT_NE(e.find("photometric stereo"), std::string::npos) << e;
  EXPECT_NE(e.find("space.yaml:4:"), std::string::npos) << e;
  e = SpaceError("version: 1\nprocessing: height\nlights:\n  count: [2, 4]\n");
  EXPECT_NE(e.find("3 or more"), std::string::npos) << e;
  e = SpaceError("lights:\n  count: [4]\n");
  EXPECT_NE(e.find("version"), std::string::npos) << e;
}

TEST(DesignOptics, OutputFolderMustBeNewOrEmpty) {
  ScratchDir dir;
  fs::create_directories(dir / "out");
  std::ofstream(dir / "out" / "keep.txt") << "x";
  const std::string e = ErrorOf([&] { RunSpace(dir, kElevations, "out"); });
  EXPECT_NE(e.find("out"), std::string::npos) << e;
  EXPECT_TRUE(fs::exists(dir / "out" / "keep.txt"));
}

}  // namespace
}  // namespace flawforge::design
