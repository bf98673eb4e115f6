// End-to-end test of `flawforge ps` on a generated DiLiGenT-layout capture.
#include <gtest/gtest.h>
#include <matio.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include "flawforge/image/io.h"
#include "flawforge/ps/material_solver.h"
#include "flawforge/ps/ps_testing.h"
#include "flawforge/testing/cli_runner.h"
#include "flawforge/testing/test_util.h"
#include "flawforge/util/file.h"

namespace flawforge {
namespace {

using testing::ScratchDir;

using testing::RunCli;

// A Lambertian sphere under 8 lights, 16-bit grey PNGs, a mask of the region
// every light reaches, and Normal_gt.mat (compressed MAT v5).
void WriteSphereCapture(const fs::path& dir) {
  cv::Mat mask;
  const cv::Mat truth = ps::testing::SphereNormals(64, 30.0, &mask);
  const auto lights = ps::testing::RingLights(8, 55.0, 70.0);
  std::vector<cv::Vec3d> intensities(8, cv::Vec3d(1, 1, 1));
  intensities[3] = cv::Vec3d(0.8, 0.8, 0.8);
  const ps::Capture cap = ps::testing::RenderCapture(truth, mask, lights, intensities, {0.9f});
  std::ofstream dirs(dir / "light_directions.txt"), ints(dir / "light_intensities.txt"),
      names(dir / "filenames.txt");
  for (int i = 0; i < 8; ++i) {
    dirs << lights[i][0] << " " << lights[i][1] << " " << lights[i][2] << "\n";
    ints << intensities[i][0] << " " << intensities[i][1] << " " << intensities[i][2] << "\n";
    const std::string name = "00" + std::to_string(i) + ".png";
    names << name << "\n";
    ASSERT_TRUE(cv::imwrite((dir / name).string(),
                            image::ToFixed(cap.images[i], 16, image::ColorSpace::kLinear)));
  }
  for (int r = 0; r < 64; ++r) {
    for (int c = 0; c < 64; ++c) {
      const cv::Vec3d n(truth.at<cv::Vec3f>(r, c));
      for (const auto& l : lights) {
        if (n.dot(l) <= 0.02) mask.at<uint8_t>(r, c) = 0;
      }
    }
  }
  ASSERT_TRUE(cv::imwrite((dir / "mask.png").string(), mask));
  std::vector<double> data(64 * 64 * 3);
  for (int r = 0; r < 64; ++r) {
    for (int c = 0; c < 64; ++c) {
      for (int k = 0; k < 3; ++k) data[r + c * 64 + k * 64 * 64] = truth.at<cv::Vec3f>(r, c)[k];
    }
  }
  mat_t* mat = Mat_CreateVer((dir / "Normal_gt.mat").string().c_str(), nullptr, MAT_FT_MAT5);
  ASSERT_NE(mat, nullptr);
  size_t dims[3] = {64, 64, 3};
  matvar_t* var = Mat_VarCreate("Normal_gt", MAT_C_DOUBLE, MAT_T_DOUBLE, 3, dims, data.data(), 0);
  ASSERT_EQ(Mat_VarWrite(mat, var, MAT_COMPRESSION_ZLIB), 0);
  Mat_VarFree(var);
  Mat_Close(mat);
}

TEST(PsCli, WritesMapsAndMetrics) {
  ScratchDir dir;
  const fs::path in = dir / "capture", out = dir / "out";
  fs::create_directories(in);
  WriteSphereCapture(in);
  // The sphere is Lambertian: the material solver given that material is exact too.
  const fs::path material = dir / "lambert.yaml";
  WriteFileAtomic(material, "version: 1\nmaterial: {type: lambert, albedo: [0.9, 0.9, 0.9]}\n");
  for (const std::string solver : {"lambertian", "robust", "material"}) {
    std::vector<std::string> args = {"ps",
                                     in.string(),
                                     "-o",
                                     out.string(),
                                     "--solver",
                                     solver,
                                     "--gt",
                                     (in / "Normal_gt.mat").string(),
                                     "--pixel-size-um",
                                     "10"};
    if (solver == "material") args.insert(args.end(), {"--material", material.string()});
    const auto r = RunCli(args, dir.path());
    ASSERT_EQ(r.exit_code, 0) << r.err;
    for (const char* f :
         {"normal.png", "normal.exr", "albedo.exr", "height.exr", "curvature_mean.exr",
          "curvature_gauss.exr", "irregularity.exr", "confidence.exr", "metrics.json"}) {
      EXPECT_TRUE(fs::is_regular_file(out / f)) << f;
    }
    const auto j = nlohmann::json::parse(ReadFile(out / "metrics.json"));
    std::printf("flawforge ps --solver %s: mean %.4f deg, median %.4f deg over %lld px\n",
                solver.c_str(), j["mean_angular_error_deg"].get<double>(),
                j["median_angular_error_deg"].get<double>(), j["pixels"].get<long long>());
    EXPECT_LT(j["mean_angular_error_deg"].get<double>(), 0.5) << solver;
    EXPECT_LT(j["median_angular_error_deg"].get<double>(), 0.5) << solver;
    EXPECT_GT(j["pixels"].get<int64_t>(), 1000);
    // Every masked pixel of the sphere has signal and gets a normal.
    EXPECT_EQ(j["solved_pixels"].get<int64_t>(), j["mask_pixels"].get<int64_t>()) << solver;
    EXPECT_EQ(j["unsolved"]["dark"].get<int64_t>() + j["unsolved"]["no_fit"].get<int64_t>(), 0);
    EXPECT_TRUE(fs::is_regular_file(out / "unsolved.png"));
    const cv::Mat png = cv::imread((out / "normal.png").string(), cv::IMREAD_UNCHANGED);
    EXPECT_EQ(png.type(), CV_16UC3);
    // Height in um: the visible cap of a 300 um sphere is tens of um high.
    const cv::Mat h = image::Read((out / "height.exr").string());
    double lo = 0, hi = 0;
    cv::minMaxLoc(h, &lo, &hi);
    EXPECT_GT(hi - lo, 50.0);
    EXPECT_LT(hi - lo, 300.0);
  }
}

// --regions: solved pixels and errors per label, named by a defects.json
// beside the labels; labels of the wrong size are an error naming the file.
TEST(PsCli, RegionsReportPerLabel) {
  ScratchDir dir;
  const fs::path in = dir / "capture", out = dir / "out";
  fs::create_directories(in);
  WriteSphereCapture(in);
  cv::Mat labels = cv::Mat::zeros(64, 64, CV_16UC1);
  labels(cv::Rect(0, 0, 64, 32)).setTo(1);
  ASSERT_TRUE(cv::imwrite((dir / "labels.png").string(), labels));
  WriteFileAtomic(dir / "defects.json", R"({"defects": [{"id": 0, "type": "dent"}]})");
  auto r = RunCli({"ps", in.string(), "-o", out.string(), "--gt", (in / "Normal_gt.mat").string(),
                   "--regions", (dir / "labels.png").string()},
                  dir.path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto j = nlohmann::json::parse(ReadFile(out / "metrics.json"));
  ASSERT_EQ(j["regions"].size(), 2u);
  int64_t total = 0;
  for (const auto& g : j["regions"]) {
    EXPECT_EQ(g["name"], g["label"] == 0 ? "intact" : "dent");
    EXPECT_GT(g["pixels"].get<int64_t>(), 100);
    EXPECT_EQ(g["solved_pixels"], g["pixels"]);
    EXPECT_LT(g["mean_angular_error_deg"].get<double>(), 0.5);
    total += g["pixels"].get<int64_t>();
  }
  EXPECT_EQ(total, j["mask_pixels"].get<int64_t>());
  EXPECT_NE(r.out.find("dent"), std::string::npos) << r.out;

  ASSERT_TRUE(cv::imwrite((dir / "small.png").string(), cv::Mat::zeros(32, 32, CV_8UC1)));
  r = RunCli({"ps", in.string(), "-o", out.string(), "--regions", (dir / "small.png").string()},
             dir.path());
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("small.png"), std::string::npos) << r.err;
}

// The material solver without a material fits one to the capture (the
// sphere is Lambertian: a Principled dielectric explains it), writes it
// beside the maps as a material file flawforge reads back, and solves with it.
TEST(PsCli, MaterialSolverWithoutMaterialSelfCalibrates) {
  ScratchDir dir;
  const fs::path in = dir / "capture", out = dir / "out";
  fs::create_directories(in);
  WriteSphereCapture(in);
  const auto r = RunCli({"ps", in.string(), "-o", out.string(), "--solver", "material", "--gt",
                         (in / "Normal_gt.mat").string()},
                        dir.path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto j = nlohmann::json::parse(ReadFile(out / "metrics.json"));
  ASSERT_TRUE(j.contains("material_calibration")) << j.dump();
  EXPECT_EQ(j["material_calibration"]["file"], "material.yaml");
  EXPECT_LT(j["material_calibration"]["metallic"].get<double>(), 0.5);
  EXPECT_LT(j["mean_angular_error_deg"].get<double>(), 1.0);
  const render::Material m = ps::LoadPsMaterial((out / "material.yaml").string());
  EXPECT_EQ(m.type, render::MaterialType::kPrincipled);
  EXPECT_NEAR(m.metallic, j["material_calibration"]["metallic"].get<double>(), 1e-6);
  EXPECT_NE(ReadFile(out / "material.yaml").find("self-calibration"), std::string::npos);
}

TEST(PsCli, UserErrorsExitTwo) {
  ScratchDir dir;
  const fs::path in = dir / "capture";
  fs::create_directories(in);
  WriteSphereCapture(in);
  // A material for another solver.
  const fs::path material = dir / "metal.yaml";
  WriteFileAtomic(material, "material: {type: principled, metallic: 1, roughness: 0.35}\n");
  auto r = RunCli({"ps", in.string(), "-o", (dir / "o").string(), "--material", material.string()},
                  dir.path());
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("only used by --solver material"), std::string::npos) << r.err;
  // A bad key in the material file is reported with its location.
  WriteFileAtomic(material, "material: {type: principled, metalic: 1}\n");
  r = RunCli({"ps", in.string(), "-o", (dir / "o").string(), "--solver", "material", "--material",
              material.string()},
             dir.path());
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("metal.yaml:1"), std::string::npos) << r.err;
  r = RunCli({"ps", (dir / "nothing").string(), "-o", (dir / "o").string()}, dir.path());
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("does not exist"), std::string::npos) << r.err;
  r = RunCli({"ps", in.string(), "-o", (dir / "o").string(), "--gt", (in / "001.png").string()},
             dir.path());
  EXPECT_EQ(r.exit_code, 2) << r.err;
}

}  // namespace
}  // namespace flawforge
