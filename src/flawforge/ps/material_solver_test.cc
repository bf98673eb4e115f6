#include "flawforge/ps/material_solver.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <cstring>
#include <memory>
#include <numbers>
#include <vector>

#include "flawforge/geometry/defects3d.h"
#include "flawforge/geometry/parts.h"
#include "flawforge/ps/normal_io.h"
#include "flawforge/ps/ps_testing.h"
#include "flawforge/recipe/dict.h"
#include "flawforge/render/aov.h"
#include "flawforge/render/camera.h"
#include "flawforge/render/embree.h"
#include "flawforge/render/integrator.h"
#include "flawforge/render/light.h"
#include "flawforge/render/scene.h"
#include "flawforge/testing/test_util.h"
#include "flawforge/util/error.h"
#include "flawforge/util/file.h"
#include "flawforge/util/thread_pool.h"

namespace flawforge::ps {
namespace {

render::Material Metal(float roughness = 0.35f) {
  render::Material m;
  m.type = render::MaterialType::kPrincipled;
  m.base_color = render::Rgb(0.91f, 0.92f, 0.92f);
  m.metallic = 1.0f;
  m.roughness = roughness;
  return m;
}

// A metal plate with a 50 µm spherical-cap dent and a 50 µm V scratch, both
// placed by hand, rendered noise-free by flawforge's own renderer (8
// directional lights at 45°, telecentric camera looking down, direct light
// only), with the geometry pass's exact normals and defect masks.
struct PlateScene {
  Capture capture;
  cv::Mat truth;  // AOV normals, camera frame
  cv::Mat dent;   // defect masks (CV_8U 255)
  cv::Mat scratch;
  cv::Mat intact;  // seen, outside every defect
};

PlateScene RenderDefectPlate(const render::Material& material, double scratch_depth_um = 50.0,
                             int bounces = 0, int spp = 4) {
  constexpr int kSizePx = 192;
  geometry::PlateOptions plate;
  plate.width_mm = 8.0;
  plate.height_mm = 8.0;
  plate.edge_length_mm = 0.25;
  geometry::TriangleMesh mesh = geometry::MakePlate(plate);
  mesh.EnsureDefectArrays();

  const auto draw = [](const std::string& yaml, const Eigen::Vector3d& at) {
    const recipe::Dict dict = recipe::Dict::Parse(yaml, "defect.yaml");
    const geometry::Defect3dEntry entry = geometry::ParseDefect3dEntry(dict);
    dict.ReportUnused();
    geometry::DefectSite site;
    site.frame = geometry::FrameAt(at, Eigen::Vector3d::UnitZ());
    Rng rng(3, 0, 0u);
    return entry.model->Draw(site, rng);
  };
  std::vector<std::unique_ptr<geometry::DefectShape3d>> shapes;
  shapes.push_back(draw("{type: dent, depth_um: 50, radius_mm: 1.0, profile: spherical_cap}",
                        Eigen::Vector3d(-1.3, -1.2, 0.0)));
  shapes.push_back(
      draw("{type: scratch, section: V, depth_um: " + std::to_string(scratch_depth_um) +
               ", depth_end_ratio: 1, width_mm: 0.5, length_mm: 3.2, bow: 0, orientation_deg: 60}",
           Eigen::Vector3d(1.3, 1.1, 0.0)));
  geometry::RefineOptions refine;
  refine.max_edge_um = 20.0;
  refine.margin_mm = 0.1;
  geometry::ApplyShapes(mesh, shapes, {"dent", "scratch"}, refine);

  render::Device device(render::DeviceOptions{.threads = 2});
  render::Scene scene(device);
  scene.AddMesh(std::move(mesh), "part");
  scene.Commit();
  render::CameraOptions co;
  co.type = "orthographic";
  co.width_px = co.height_px = kSizePx;
  co.field_of_view_mm = 6.4;
  co.position_mm = {0.0, 0.0, 100.0};
  const render::Camera camera(co);
  render::LightOptions ring;
  ring.type = "ring";
  ring.count = 8;
  ring.elevation_deg = 45.0;
  const std::vector<render::Light> lights =
      render::MakeLights({ring}, camera, Eigen::Vector3d::Zero());

  ThreadPool pool(2);
  const render::AovImages aov = render::RenderAov(scene, camera, pool);
  render::IntegratorOptions io;
  io.spp = spp;
  io.bounces = bounces;
  io.seed = 1;
  const render::RenderedImages rendered =
      render::RenderDirect(scene, camera, lights, material, io, pool);

  PlateScene s;
  const Eigen::Matrix3f camera_from_world = camera.camera_from_world().rotation().cast<float>();
  for (size_t k = 0; k < lights.size(); ++k) {
    s.capture.images.push_back(rendered.images[k]);
    const Eigen::Vector3f d = (camera_from_world * lights[k].direction).normalized();
    s.capture.light_directions.emplace_back(d.x(), d.y(), d.z());
    const Eigen::Array3f& p = lights[k].power;
    s.capture.light_intensities.emplace_back(p[0], p[1], p[2]);
  }
  s.capture.mask = aov.mask.clone();
  s.truth = aov.normal_camera.clone();
  s.dent = aov.defect_id == 0;
  s.scratch = aov.defect_id == 1;
  s.intact = aov.mask & (aov.defect_id < 0);
  return s;
}

const PlateScene& DefectPlate() {
  static const PlateScene* scene = new PlateScene(RenderDefectPlate(Metal()));
  return *scene;
}

struct Errors {
  double dent = 0, scratch = 0, intact = 0;
};

Errors Measure(const PlateScene& s, const SolverResult& res) {
  Errors e;
  e.dent = AngularError(res.normal, s.truth, s.dent).mean_deg;
  e.scratch = AngularError(res.normal, s.truth, s.scratch).mean_deg;
  e.intact = AngularError(res.normal, s.truth, s.intact).mean_deg;
  return e;
}

SolverOptions MaterialOptions(const render::Material& material, int threads = 2) {
  SolverOptions o;
  o.solver = "material";
  o.material = std::make_shared<const render::Material>(material);
  o.threads = threads;
  return o;
}

// The material solver's result on DefectPlate() (2 threads), computed once.
const SolverResult& DefectPlateSolved() {
  static const SolverResult* res =
      new SolverResult(Solve(DefectPlate().capture, MaterialOptions(Metal())));
  return *res;
}

TEST(MaterialSolver, MetalPlateDefectsWithinTwoDegrees) {
  const PlateScene& s = DefectPlate();
  ASSERT_GT(cv::countNonZero(s.dent), 1000);
  ASSERT_GT(cv::countNonZero(s.scratch), 500);
  ASSERT_GT(cv::countNonZero(s.intact), 10000);

  SolverOptions lambertian, robust;
  lambertian.threads = robust.threads = 2;
  robust.solver = "robust";
  const Errors ls = Measure(s, Solve(s.capture, lambertian));
  const Errors rb = Measure(s, Solve(s.capture, robust));
  const SolverResult& res = DefectPlateSolved();
  const Errors mt = Measure(s, res);
  std::printf(
      "metal plate (principled metallic 1, roughness 0.35), mean angular error (deg):\n"
      "  %-10s dent %7.3f  scratch %7.3f  intact %7.4f\n"
      "  %-10s dent %7.3f  scratch %7.3f  intact %7.4f\n"
      "  %-10s dent %7.3f  scratch %7.3f  intact %7.4f\n",
      "lambertian", ls.dent, ls.scratch, ls.intact, "robust", rb.dent, rb.scratch, rb.intact,
      "material", mt.dent, mt.scratch, mt.intact);
  EXPECT_LE(mt.dent, 2.0);
  EXPECT_LE(mt.scratch, 2.0);
  EXPECT_LE(mt.intact, 0.2);
  EXPECT_LT(mt.dent, 0.25 * ls.dent);
  EXPECT_LT(mt.scratch, 0.25 * ls.scratch);
  // Every seen pixel is solved, and the fitted scale is the material's (1).
  EXPECT_EQ(cv::countNonZero(res.valid), cv::countNonZero(s.capture.mask));
  const cv::Scalar scale = cv::mean(res.albedo, s.intact);
  for (int c = 0; c < 3; ++c) EXPECT_NEAR(scale[c], 1.0, 0.01) << c;
  EXPECT_LT(cv::mean(res.residual, s.intact)[0], 0.01);
  EXPECT_GT(cv::mean(res.confidence, s.intact)[0], 0.99);
}

// The intact pressure side of examples/blade_scene.yaml's blade (machined
// metal, telecentric) under an 8-light ring at 60 degrees, noise-free. Its
// lookups meet two peaks of near-equal score (1.2340 and 1.2336), the
// better-scoring one refining 35 degrees off: before every near-tie was
// refined, the lookup alone gave a median error of 21 degrees, and warm
// starts carried the wrong basin along rows right of a dent.
TEST(MaterialSolver, NearTiedPeaksOnAMetalBladeTakeTheBetterFit) {
  const recipe::Dict scene_yaml = recipe::Dict::Parse(R"(
part: {type: blade, naca: "2412", chord_mm: 16, span_mm: 24, twist_root_deg: 0,
       twist_tip_deg: 8, fillet_radius_mm: 2, platform_margin_mm: 4}
material: {type: principled, base_color: [0.78, 0.77, 0.75], metallic: 1.0, roughness: 0.35}
camera: {type: orthographic, field_of_view_mm: 18, position_mm: [4, -100, 12],
         look_at_mm: [4, 0, 12], up: [0, 0, 1]}
lights:
  - {type: ring, count: 8, elevation_deg: 60, irradiance: 1.0}
render: {width: 128, height: 128, spp: 1, bounces: 0}
)",
                                                      "blade.yaml");
  const render::SceneOptions so = render::ParseSceneSection(scene_yaml, 1, false);
  const render::BuiltScene built = render::BuildScene(so, 0);
  ThreadPool pool(2);
  const render::AovImages aov = render::RenderAov(*built.scene, *built.camera, pool);
  const render::RenderedImages rendered =
      render::RenderDirect(*built.scene, *built.camera, built.lights, so.material,
                           render::MakeIntegratorOptions(so), pool);
  Capture capture;
  capture.mask = aov.mask;
  const Eigen::Matrix3f to_camera = built.camera->camera_from_world().rotation().cast<float>();
  for (size_t k = 0; k < rendered.images.size(); ++k) {
    capture.images.push_back(rendered.images[k]);
    const Eigen::Vector3f d = (to_camera * built.lights[k].direction).normalized();
    capture.light_directions.emplace_back(d.x(), d.y(), d.z());
    const Eigen::Array3f& power = built.lights[k].power;
    capture.light_intensities.emplace_back(power[0], power[1], power[2]);
  }
  // Compared where the surface faces the camera within 40 degrees: the
  // leading edge turns away to grazing, where the lights' lobes miss the lens.
  std::vector<cv::Mat> n;
  cv::split(aov.normal_camera, n);
  const cv::Mat facing = (n[2] > std::cos(40.0 * std::numbers::pi / 180.0)) & aov.mask;
  const int seen = cv::countNonZero(facing);
  ASSERT_GT(seen, 8000);
  for (const bool warm : {false, true}) {
    SolverOptions o = MaterialOptions(so.material);
    o.material_warm_start = warm;
    const SolverResult res = Solve(capture, o);
    const cv::Mat err = AngularErrorMap(res.normal, aov.normal_camera, facing);
    const cv::Mat off = (err > 2.0f) & facing;
    const AngularErrorStats e = AngularError(res.normal, aov.normal_camera, facing);
    std::printf("blade, warm start %d: median %.3f deg, %d of %d pixels off by > 2 deg\n", warm,
                e.median_deg, cv::countNonZero(off), seen);
    EXPECT_LT(e.median_deg, 0.2) << "warm start " << warm;
    // What stays off: a column along the leading edge's turn, and with the
    // lookup alone a patch at the top (about 2 % together).
    EXPECT_LT(cv::countNonZero(off), seen * 3 / 100) << "warm start " << warm;
  }
}

TEST(MaterialSolver, ExposureOnlyChangesTheScale) {
  const PlateScene& s = DefectPlate();
  Capture darker = s.capture;
  for (cv::Mat& img : darker.images) {
    const cv::Mat scaled = img * 0.4;  // a new buffer: `darker` shares the images' pixels
    img = scaled;
  }
  const SolverResult& a = DefectPlateSolved();
  const SolverResult b = Solve(darker, MaterialOptions(Metal()));
  EXPECT_LT(AngularError(a.normal, b.normal, s.capture.mask).mean_deg, 0.01);
  EXPECT_NEAR(cv::mean(b.albedo, s.intact)[1] / cv::mean(a.albedo, s.intact)[1], 0.4, 1e-3);
}

// A capture as a rig elsewhere writes it: 16-bit codes on one common scale,
// the intact metal dim and the same under the whole symmetric ring, the
// defects' highlights tens of times brighter, and light intensities in units
// of the rig's own (here 50,000 each). Every masked pixel has signal, so every
// one gets a normal, whatever the intensities' unit: the signal floor is in
// image units (it was in normalised ones, so only highlights above 1e-6 x
// 50,000 of the brightest were solved).
TEST(MaterialSolver, DimIntactSurfaceIsSolvedWhateverTheLightUnits) {
  // A 100 µm V scratch 0.5 mm wide: its flanks (21.8°) nearly face the half
  // vector of the 45° ring (22.5°), the flat metal does not.
  static const PlateScene* glossy = new PlateScene(RenderDefectPlate(Metal(0.2f), 100.0));
  const PlateScene& s = *glossy;
  Capture codes, floats;
  testing::QuantiseCapture(s.capture, &codes, &floats);
  // The premise: intact codes equal under every light, highlights >= 30x brighter.
  const cv::Point intact_px(20, 20);
  ASSERT_NE(s.intact.at<uint8_t>(intact_px), 0);
  const cv::Vec3w first = codes.images[0].at<cv::Vec3w>(intact_px);
  double brightest = 0.0;
  for (const cv::Mat& img : codes.images) {
    EXPECT_EQ(img.at<cv::Vec3w>(intact_px), first);
    double lo = 0.0, hi = 0.0;
    cv::minMaxLoc(img.reshape(1), &lo, &hi, nullptr, nullptr);
    brightest = std::max(brightest, hi);
  }
  ASSERT_GT(brightest, 30.0 * first[1]);

  Capture other_units = codes;
  for (cv::Vec3d& e : other_units.light_intensities) e *= 50000.0;
  for (const char* solver : {"material", "lambertian", "robust"}) {
    SolverOptions o = MaterialOptions(Metal(0.2f));
    o.solver = solver;
    if (o.solver != "material") o.material.reset();
    const SolverResult a = Solve(codes, o);
    const SolverResult b = Solve(other_units, o);
    const SolveReport report = ReportSolve(other_units, b, o);
    EXPECT_EQ(report.pixels, cv::countNonZero(s.capture.mask)) << solver;
    EXPECT_EQ(report.solved, report.pixels) << solver;
    EXPECT_EQ(report.dark + report.no_fit, 0) << solver;
    EXPECT_EQ(report.clipped, 0) << solver;
    EXPECT_LT(AngularError(a.normal, b.normal, s.capture.mask).mean_deg, 1e-3) << solver;
  }
}

// Unsolved pixels are reported with their reason: no signal where every
// image is black, no fit where the observations are there but nothing can
// explain them; clipped codes are counted.
TEST(MaterialSolver, UnsolvedPixelsHaveAReason) {
  const PlateScene& s = DefectPlate();
  Capture codes, floats;
  testing::QuantiseCapture(s.capture, &codes, &floats);
  const cv::Rect black(10, 10, 12, 8), clipped(40, 10, 5, 5);
  for (cv::Mat& img : codes.images) {
    cv::Mat copy = img.clone();
    copy(black).setTo(0);
    img = copy;
  }
  codes.images[2](clipped).setTo(65535);
  SolverOptions o = MaterialOptions(Metal());
  const SolverResult res = Solve(codes, o);
  const SolveReport report = ReportSolve(codes, res, o);
  const cv::Mat in_mask = s.capture.mask(black) != 0;
  EXPECT_EQ(report.dark, cv::countNonZero(in_mask));
  EXPECT_EQ(cv::countNonZero(report.reason(black) == kUnsolvedDark), cv::countNonZero(in_mask));
  EXPECT_EQ(report.solved + report.dark + report.no_fit, report.pixels);
  EXPECT_EQ(report.clipped, cv::countNonZero(s.capture.mask(clipped)));
  EXPECT_EQ(cv::countNonZero(res.valid(black)), 0);

  // A pixel with signal that a solver left without a normal counts as "no fit".
  SolverResult unsolved = res;
  unsolved.valid = res.valid.clone();
  const cv::Rect block(60, 60, 6, 6);
  unsolved.valid(block).setTo(0);
  const SolveReport no_fit = ReportSolve(codes, unsolved, o);
  const int in_block = cv::countNonZero(s.capture.mask(block));
  ASSERT_GT(in_block, 0);
  EXPECT_EQ(cv::countNonZero(no_fit.reason(block) == kUnsolvedNoFit), in_block);
  EXPECT_EQ(no_fit.no_fit, report.no_fit + in_block);
}

// Self-calibration: without the material, the solver fits one to the
// capture itself. On the plate rendered with the Principled metal it finds
// that metal's roughness; the normals come out as with the material given.
TEST(MaterialSolver, SelfCalibratedMaterialRecoversThePlate) {
  const PlateScene& s = DefectPlate();
  SolverOptions o;
  o.threads = 2;
  const MaterialCalibration cal = CalibrateMaterial(s.capture, o);
  std::printf(
      "self-calibrated: base %.3f metallic %.3f roughness %.3f specular %.3f, misfit %.4f, "
      "%d pixels, %d rounds, %d evaluations\n",
      cal.material.base_color[1], cal.material.metallic, cal.material.roughness,
      cal.material.specular_ior_level, cal.misfit, cal.pixels, cal.rounds, cal.evaluations);
  EXPECT_NEAR(cal.material.roughness, 0.35, 0.05);
  EXPECT_GT(cal.material.metallic, 0.8);
  EXPECT_FALSE(cal.log.empty());
  const Errors e = Measure(s, Solve(s.capture, MaterialOptions(cal.material)));
  std::printf("  errors (deg): dent %.3f scratch %.3f intact %.4f\n", e.dent, e.scratch, e.intact);
  EXPECT_LE(e.dent, 2.0);
  EXPECT_LE(e.scratch, 2.0);
  EXPECT_LE(e.intact, 0.2);
}

// A capture made with another reflectance model than the one the solver fits
// (Ward's Gaussian lobe, not GGX): the self-calibrated Principled material
// still recovers the defects four times better than least squares, so the
// solver does not only know its own renderer's BSDF.
TEST(MaterialSolver, SelfCalibrationOnAnotherReflectanceModel) {
  render::Material ward;
  ward.type = render::MaterialType::kWard;
  ward.base_color = render::Rgb::Constant(0.05f);
  ward.ward_ks = render::Rgb::Constant(0.6f);
  ward.ward_alpha_x = ward.ward_alpha_y = 0.15f;
  const PlateScene s = RenderDefectPlate(ward);
  SolverOptions o;
  o.threads = 2;
  const MaterialCalibration cal = CalibrateMaterial(s.capture, o);
  const Errors mt = Measure(s, Solve(s.capture, MaterialOptions(cal.material)));
  SolverOptions lambertian;
  lambertian.threads = 2;
  const Errors ls = Measure(s, Solve(s.capture, lambertian));
  std::printf(
      "Ward plate, Principled self-calibrated (roughness %.3f, metallic %.3f): dent %.3f "
      "scratch %.3f intact %.4f deg; least squares dent %.3f scratch %.3f\n",
      cal.material.roughness, cal.material.metallic, mt.dent, mt.scratch, mt.intact, ls.dent,
      ls.scratch);
  // Measured: dent 3.5°, scratch 8.8° (least squares 20.2°, 41.2°): GGX's
  // tails do not follow a Gaussian lobe, so the normals pay for the misfit.
  EXPECT_LE(mt.dent, 5.0);
  EXPECT_LE(mt.scratch, 12.0);
  EXPECT_LE(mt.intact, 0.5);
  EXPECT_LT(mt.dent, 0.25 * ls.dent);
  EXPECT_LT(mt.scratch, 0.25 * ls.scratch);
}

// A V groove with 45° flanks (250 µm deep, 0.5 mm wide) on the metal plate,
// rendered with 2 indirect bounces: each flank lights the other, so some of
// a flank pixel's observations are brighter than any normal explains.
TEST(MaterialSolver, GrooveWithInterreflections) {
  const PlateScene direct = RenderDefectPlate(Metal(), 250.0, 0, 16);
  const PlateScene bounced = RenderDefectPlate(Metal(), 250.0, 2, 16);
  const SolverOptions o = MaterialOptions(Metal());
  const Errors d = Measure(direct, Solve(direct.capture, o));
  const Errors b = Measure(bounced, Solve(bounced.capture, o));
  std::printf("groove: direct light %.3f deg, with 2 bounces %.3f deg (intact %.4f, %.4f)\n",
              d.scratch, b.scratch, d.intact, b.intact);
  EXPECT_LE(d.scratch, 5.0);
  EXPECT_LE(b.intact, 0.2);
}

TEST(MaterialSolver, ThreadCountDoesNotChangeTheResult) {
  const PlateScene& s = DefectPlate();
  const SolverResult& a = DefectPlateSolved();  // 2 threads
  const SolverResult b = Solve(s.capture, MaterialOptions(Metal(), 1));
  EXPECT_EQ(cv::norm(a.normal, b.normal, cv::NORM_INF), 0.0);
  EXPECT_EQ(cv::norm(a.albedo, b.albedo, cv::NORM_INF), 0.0);
  EXPECT_EQ(cv::norm(a.residual, b.residual, cv::NORM_INF), 0.0);
}

TEST(MaterialSolver, CastShadowsAreDroppedNotFitted) {
  const PlateScene& s = DefectPlate();
  // A cast shadow over a block of the intact surface in two neighbouring
  // lights' images; only the block is solved (the mask).
  Capture shadowed = s.capture;
  const cv::Rect block(8, 8, 40, 40);
  for (int k : {0, 1}) {
    shadowed.images[k] = shadowed.images[k].clone();
    shadowed.images[k](block).setTo(cv::Scalar::all(0));
  }
  cv::Mat region = cv::Mat::zeros(s.intact.size(), CV_8U);
  region(block).setTo(255);
  region &= s.intact;
  ASSERT_GT(cv::countNonZero(region), 1000);
  shadowed.mask = region;
  SolverOptions with = MaterialOptions(Metal());
  SolverOptions without = with;
  without.material_shadow_ratio = 0.0;
  const double e_with = AngularError(Solve(shadowed, with).normal, s.truth, region).mean_deg;
  const double e_without = AngularError(Solve(shadowed, without).normal, s.truth, region).mean_deg;
  std::printf("two lights shadowed: mean error %.4f deg with the shadow test, %.3f without\n",
              e_with, e_without);
  EXPECT_LT(e_with, 0.05);
  EXPECT_GT(e_without, 1.0);
}

// A sphere rendered directly from the BSDF model (no ray tracing): every
// normal of the visible hemisphere up to 60° from the view, under 8 lights at
// 30° / 60°, per pixel view directions of a pinhole when `pinhole`.
Capture BsdfSphere(const render::Material& material, bool pinhole, cv::Mat* truth) {
  cv::Mat mask;
  *truth = testing::SphereNormals(96, 44.0, &mask);
  Capture cap;
  cap.light_directions = testing::RingLights(8, 30.0, 60.0);
  cap.light_intensities.assign(8, cv::Vec3d(1.0, 0.9, 0.8));
  if (pinhole) {
    cap.view_directions.create(truth->size(), CV_32FC3);
    for (int r = 0; r < truth->rows; ++r) {
      for (int c = 0; c < truth->cols; ++c) {
        // A wide-angle view: up to ~13° off axis at the corners.
        cv::Vec3f v(-(c - 47.5f) / 300.0f, (r - 47.5f) / 300.0f, 1.0f);
        cap.view_directions.at<cv::Vec3f>(r, c) = v / cv::norm(v);
      }
    }
  }
  const render::Bsdf bsdf = render::MakeBsdf(material);
  for (size_t i = 0; i < cap.light_directions.size(); ++i) {
    cv::Mat img = cv::Mat::zeros(truth->size(), CV_32FC3);
    const cv::Vec3d& ld = cap.light_directions[i];
    const cv::Vec3d& e = cap.light_intensities[i];
    for (int r = 0; r < truth->rows; ++r) {
      for (int c = 0; c < truth->cols; ++c) {
        if (mask.at<uint8_t>(r, c) == 0) continue;
        const cv::Vec3f n = truth->at<cv::Vec3f>(r, c);
        const cv::Vec3f v =
            pinhole ? cap.view_directions.at<cv::Vec3f>(r, c) : cv::Vec3f(0.0f, 0.0f, 1.0f);
        // A frame other than the solver's: isotropic BSDFs do not care.
        const render::Frame f = render::Frame::FromZ(render::Vec3f(n[0], n[1], n[2]));
        const render::Vec3f wo = f.ToLocal(render::Vec3f(v[0], v[1], v[2]));
        const render::Vec3f wi = f.ToLocal(render::Vec3f(
            static_cast<float>(ld[0]), static_cast<float>(ld[1]), static_cast<float>(ld[2])));
        if (wo.z() <= 0.0f || wi.z() <= 0.0f) continue;
        const render::Rgb value = bsdf.Eval(wo, wi) * wi.z();
        img.at<cv::Vec3f>(r, c) =
            cv::Vec3f(static_cast<float>(value[2] * e[2]), static_cast<float>(value[1] * e[1]),
                      static_cast<float>(value[0] * e[0]));
      }
    }
    cap.images.push_back(img);
  }
  // Normals within 60° of the view: beyond, most lights are below the horizon.
  for (int r = 0; r < truth->rows; ++r) {
    for (int c = 0; c < truth->cols; ++c) {
      if (truth->at<cv::Vec3f>(r, c)[2] < 0.5f) mask.at<uint8_t>(r, c) = 0;
    }
  }
  cap.mask = mask;
  return cap;
}

class SphereTest : public ::testing::TestWithParam<bool> {};  // pinhole

TEST_P(SphereTest, RecoversEveryNormalOfTheModel) {
  const bool pinhole = GetParam();
  for (const render::Material& material : {Metal(0.35f), Metal(0.6f)}) {
    cv::Mat truth;
    const Capture cap = BsdfSphere(material, pinhole, &truth);
    const SolverResult res = Solve(cap, MaterialOptions(material));
    const AngularErrorStats err = AngularError(res.normal, truth, cap.mask);
    std::printf("BSDF sphere, roughness %.2f, %s: mean %.4f deg over %lld px\n", material.roughness,
                pinhole ? "pinhole" : "telecentric", err.mean_deg,
                static_cast<long long>(err.pixels));
    EXPECT_LT(err.mean_deg, 0.05) << material.roughness;
    EXPECT_LT(err.median_deg, 0.01) << material.roughness;
  }
}

INSTANTIATE_TEST_SUITE_P(Views, SphereTest, ::testing::Values(false, true));

// 16-bit codes with a scale (a 16-bit sensor, 16-bit PNGs) solve as the same
// values in float do.
TEST(MaterialSolver, SixteenBitCodesEqualTheFloatPath) {
  cv::Mat truth;
  const Capture cap = BsdfSphere(Metal(), false, &truth);
  Capture codes, floats;
  testing::QuantiseCapture(cap, &codes, &floats);
  ASSERT_EQ(codes.images[0].type(), CV_16UC3);
  const SolverResult a = Solve(codes, MaterialOptions(Metal()));
  const SolverResult b = Solve(floats, MaterialOptions(Metal()));
  ASSERT_GT(cv::countNonZero(a.valid), 3000);
  EXPECT_EQ(cv::norm(a.valid, b.valid, cv::NORM_INF), 0.0);
  EXPECT_LT(AngularError(a.normal, b.normal, a.valid).mean_deg, 1e-3);
  EXPECT_LT(cv::norm(a.normal, b.normal, cv::NORM_L1) / cv::countNonZero(a.valid), 1e-5);
  EXPECT_LT(cv::norm(a.albedo, b.albedo, cv::NORM_L1) / cv::countNonZero(a.valid), 1e-4);
  // Quantised to 16 bits, the sphere is still recovered.
  EXPECT_LT(AngularError(a.normal, truth, cap.mask).mean_deg, 0.1);
}

TEST(MaterialSolver, LambertMaterialMatchesLeastSquares) {
  cv::Mat mask;
  const cv::Mat truth = testing::SphereNormals(64, 30.0, &mask);
  const auto lights = testing::RingLights(12, 40.0, 65.0);
  const Capture cap =
      testing::RenderCapture(truth, mask, lights, std::vector<cv::Vec3d>(12, {1, 1, 1}), {0.6f});
  render::Material lambert;
  lambert.type = render::MaterialType::kLambert;
  lambert.base_color = render::Rgb::Constant(0.6f);
  const SolverResult res = Solve(cap, MaterialOptions(lambert));
  // Attached shadows are in the model, so the whole sphere is exact, rim included.
  const AngularErrorStats err = AngularError(res.normal, truth, mask);
  EXPECT_LT(err.mean_deg, 0.05);
  // ps_testing renders albedo · cos; the Lambert BSDF predicts albedo / π · cos.
  EXPECT_NEAR(cv::mean(res.albedo, mask)[0], 3.14159265, 0.01);
}

TEST(MaterialSolver, RejectsMissingMaterialAndBadViews) {
  cv::Mat truth;
  Capture cap = BsdfSphere(Metal(), false, &truth);
  SolverOptions o;
  o.solver = "material";
  try {
    Solve(cap, o);
    FAIL() << "no material accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("needs the part's material"), std::string::npos);
  }
  // The capture's own material is the default.
  cap.material = std::make_shared<const render::Material>(Metal());
  EXPECT_EQ(cv::countNonZero(Solve(cap, o).valid), cv::countNonZero(cap.mask));
  cap.view_directions = cv::Mat::zeros(8, 8, CV_32FC3);
  EXPECT_THROW(Solve(cap, o), Error);
  o.material_shadow_ratio = 1.5;
  EXPECT_THROW(o.Check(), Error);
}

// `--material FILE`: material files as render/material_io.h reads them (the
// fitting commands' output, includes), recipes with `material:`; the rest are
// errors that say what to write.
TEST(MaterialFile, MaterialFilesRecipesAndErrors) {
  flawforge::testing::ScratchDir dir;
  auto path = [&](const char* name) { return (dir / name).string(); };
  const render::Material metal = Metal();
  // As fit-material writes it: render::WriteMaterialFile, read back exactly.
  render::WriteMaterialFile(path("fitted.yaml"), metal, {}, "fitted");
  const render::Material ma = LoadPsMaterial(path("fitted.yaml"));
  EXPECT_EQ(ma.type, render::MaterialType::kPrincipled);
  EXPECT_FLOAT_EQ(ma.metallic, metal.metallic);
  EXPECT_FLOAT_EQ(ma.roughness, metal.roughness);
  // A scene recipe: the other keys are ignored; an include is followed.
  WriteFileAtomic(dir / "b.yaml",
                  "version: 1\npart: {type: plate}\nmaterial: {type: conductor, metal: gold}\n");
  EXPECT_EQ(LoadPsMaterial(path("b.yaml")).type, render::MaterialType::kConductor);
  WriteFileAtomic(dir / "inc.yaml", "part: {type: plate}\nmaterial: {file: fitted.yaml}\n");
  EXPECT_FLOAT_EQ(LoadPsMaterial(path("inc.yaml")).roughness, metal.roughness);
  // A misspelt key, with its location; a material file of an unknown version.
  WriteFileAtomic(dir / "c.yaml", "material: {type: principled, roughnes: 0.3}\n");
  try {
    LoadPsMaterial(path("c.yaml"));
    FAIL() << "a misspelt key accepted";
  } catch (const Error& e) {
    EXPECT_NE(e.Format().find("c.yaml:1"), std::string::npos) << e.Format();
  }
  WriteFileAtomic(dir / "v2.yaml", "version: 2\nmaterial: {type: principled}\n");
  EXPECT_THROW(LoadPsMaterial(path("v2.yaml")), Error);
  // A bare mapping is not a material file: the error says what to write.
  WriteFileAtomic(dir / "bare.yaml", "{type: principled, metallic: 1, roughness: 0.35}\n");
  try {
    LoadPsMaterial(path("bare.yaml"));
    FAIL() << "a bare mapping accepted";
  } catch (const Error& e) {
    EXPECT_NE(e.Format().find("under 'material:'"), std::string::npos) << e.Format();
  }
  // Texture maps are not modelled, inline or in an included material file.
  WriteFileAtomic(dir / "n.png", "");
  WriteFileAtomic(dir / "d.yaml", "material: {type: principled, textures: {normal: n.png}}\n");
  EXPECT_THROW(LoadPsMaterial(path("d.yaml")), Error);
  EXPECT_THROW(LoadPsMaterial(path("missing.yaml")), Error);
}

}  // namespace
}  // namespace flawforge::ps
