// `flawforge pod` end to end on a tiny model trained in seconds (the
// mechanics: files, pod.json's fields, a section per defect type; the
// statistics are tested on simulated data in metrics/pod_test.cc), and bad
// inputs: a missing model folder, a bad --sweep, a recipe without depths.
#include <gtest/gtest.h>

#include <fstream>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "flawforge/testing/cli_runner.h"
#include "flawforge/testing/test_util.h"
#include "flawforge/util/file.h"

namespace flawforge {
namespace {

using testing::RunCli;
using testing::ScratchDir;

// A toy OK/NG ImageFolder of flat grey 32 x 32 images, NG with a dark disc.
void WriteToyFolder(const fs::path& root) {
  for (const char* cls : {"OK", "NG"}) fs::create_directories(root / cls);
  for (int i = 0; i < 12; ++i) {
    cv::Mat ok(32, 32, CV_8UC3, cv::Scalar::all(140 + i));
    cv::imwrite((root / "OK" / (std::to_string(i) + ".png")).string(), ok);
    cv::Mat ng = ok.clone();
    cv::circle(ng, cv::Point(10 + i, 12 + i / 2), 6, cv::Scalar::all(40), cv::FILLED);
    cv::imwrite((root / "NG" / (std::to_string(i) + ".png")).string(), ng);
  }
}

// One pit per sample on a small built-in surface.
constexpr char kRecipe[] =
    "version: 1\nseed: 3\ncount: 6\n"
    "input: {builtin: {finish: cast, width: 64, height: 64}, pixel_size_um: 50}\n"
    "generator: surface\nsurface:\n  defects:\n"
    "    - {type: pit, count: 1, depth_um: {uniform: [5, 100]}, radius_mm: 0.4}\n";

class PodCommand : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new ScratchDir("PodCommand");
    WriteToyFolder(*dir_ / "toy");
    const auto r = RunCli({"train", (*dir_ / "toy").string(), "-o", (*dir_ / "model").string(),
                           "--width", "0.25", "--input-size", "32", "--epochs", "1", "--batch", "8",
                           "--threads", "1", "--patience", "0"},
                          dir_->path());
    ASSERT_EQ(r.exit_code, 0) << r.err;
    std::ofstream(*dir_ / "pit.yaml") << kRecipe;
  }
  static void TearDownTestSuite() {
    delete dir_;
    dir_ = nullptr;
  }
  static fs::path Dir() { return dir_->path(); }
  static ScratchDir* dir_;
};
ScratchDir* PodCommand::dir_ = nullptr;

TEST_F(PodCommand, SweepWritesPodJsonAndReport) {
  const fs::path out = Dir() / "sweep";
  const auto r =
      RunCli({"pod", (Dir() / "model").string(), "--recipe", (Dir() / "pit.yaml").string(), "-o",
              out.string(), "--sweep", "depth_um=5:100:4", "--per-value", "2", "--threads", "1",
              "--bootstrap", "50"},
             Dir());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find("8 sample(s) scored"), std::string::npos) << r.out;
  const auto j = nlohmann::json::parse(ReadFile(out / "pod.json"));
  EXPECT_EQ(j["samples"], 8);
  EXPECT_EQ(j["size"], "depth");
  EXPECT_EQ(j["link"], "logit");
  ASSERT_TRUE(j["types"].contains("pit")) << j.dump(1);
  const auto& pit = j["types"]["pit"];
  ASSERT_EQ(pit["hit_miss"].size(), 8u);
  // Eight points are too few to fit: flagged, with null figures, not NaN.
  EXPECT_EQ(pit["status"], "too_few_points");
  EXPECT_TRUE(pit["a90_95"].is_null());
  EXPECT_FALSE(pit["message"].get<std::string>().empty());
  // A point's size is its pit's measured deepest point: at most the swept
  // depth (two samples per value, in order), a little less where the pit's
  // centre falls between pixel centres.
  const std::vector<double> values = {5.0, 36.666666666666664, 68.33333333333333, 100.0};
  ASSERT_EQ(j["sweep"]["values"].size(), 4u);
  for (size_t k = 0; k < 4; ++k)
    EXPECT_NEAR(j["sweep"]["values"][k].get<double>(), values[k], 1e-9);
  for (const auto& p : pit["hit_miss"]) {
    const double size = p["size"].get<double>();
    const double nominal = values[static_cast<size_t>(p["sample"].get<int>() / 2)];
    EXPECT_LE(size, nominal * 1.001) << p.dump();
    EXPECT_GE(size, nominal * 0.8) << p.dump();
    EXPECT_EQ(p["hit"].get<bool>(), p["score"].get<double>() >= j["threshold"].get<double>());
  }
  const std::string html = ReadFile(out / "report.html");
  EXPECT_NE(html.find("<svg id=\"pod-pit\""), std::string::npos);
  EXPECT_NE(html.find("too_few_points"), std::string::npos);
  EXPECT_EQ(html.find("http"), html.find("http://www.w3.org/2000/svg"));  // self-contained
  // Deterministic for a seed.
  const auto again =
      RunCli({"pod", (Dir() / "model").string(), "--recipe", (Dir() / "pit.yaml").string(), "-o",
              (Dir() / "sweep2").string(), "--sweep", "depth_um=5:100:4", "--per-value", "2",
              "--threads", "1", "--bootstrap", "50"},
             Dir());
  ASSERT_EQ(again.exit_code, 0) << again.err;
  EXPECT_EQ(ReadFile(out / "pod.json"), ReadFile(Dir() / "sweep2" / "pod.json"));
  // The samples are made on the pool: the same files on any number of
  // threads (the scores repeat for one thread count, as the model's do).
  const auto threaded =
      RunCli({"pod", (Dir() / "model").string(), "--recipe", (Dir() / "pit.yaml").string(), "-o",
              (Dir() / "sweep3").string(), "--sweep", "depth_um=5:100:4", "--per-value", "2",
              "--threads", "2", "--bootstrap", "50"},
             Dir());
  ASSERT_EQ(threaded.exit_code, 0) << threaded.err;
  for (int i = 0; i < 8; ++i) {
    const std::string name = "00000" + std::to_string(i) + ".png";
    EXPECT_EQ(ReadFile(out / "samples" / name), ReadFile(Dir() / "sweep3" / "samples" / name))
        << name;
  }
}

TEST_F(PodCommand, RecipeDistributionsAndAreaSize) {
  const fs::path out = Dir() / "area";
  const auto r =
      RunCli({"pod", (Dir() / "model").string(), "--recipe", (Dir() / "pit.yaml").string(), "-o",
              out.string(), "--size", "area", "--count", "4", "--threads", "1", "--link", "probit"},
             Dir());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto j = nlohmann::json::parse(ReadFile(out / "pod.json"));
  EXPECT_EQ(j["samples"], 4);
  EXPECT_EQ(j["size_unit"], "mm²");
  EXPECT_EQ(j["link"], "probit");
  EXPECT_TRUE(j["sweep"].is_null());
  for (const auto& p : j["types"]["pit"]["hit_miss"]) EXPECT_GT(p["size"].get<double>(), 0.0);
}

TEST_F(PodCommand, MissingModelIsAnError) {
  const auto r = RunCli({"pod", (Dir() / "nowhere").string(), "--recipe",
                         (Dir() / "pit.yaml").string(), "-o", (Dir() / "x").string()},
                        Dir());
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("nowhere"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("holds no trained model"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("flawforge train"), std::string::npos) << r.err;
}

TEST_F(PodCommand, BadSweepIsAnError) {
  for (const std::string sweep : {"depth_um=5:100", "width_mm=1:2:3", "depth_um=0:10:3",
                                  "depth_um=5:x:3", "depth_um=5:100:2.5"}) {
    const auto r =
        RunCli({"pod", (Dir() / "model").string(), "--recipe", (Dir() / "pit.yaml").string(), "-o",
                (Dir() / "x").string(), "--sweep", sweep},
               Dir());
    EXPECT_EQ(r.exit_code, 2) << sweep;
    EXPECT_NE(r.err.find("--sweep"), std::string::npos) << sweep << ": " << r.err;
    EXPECT_NE(r.err.find("START:STOP:COUNT"), std::string::npos) << sweep << ": " << r.err;
  }
}

TEST_F(PodCommand, RecipeWithoutDepthIsAnError) {
  std::ofstream(Dir() / "nodepth.yaml")
      << "version: 1\ncount: 4\n"
         "input: {builtin: {finish: cast, width: 64, height: 64}, pixel_size_um: 50}\n"
         "generator: surface\nsurface:\n  defects:\n    - {type: pit, count: 1}\n";
  const auto r =
      RunCli({"pod", (Dir() / "model").string(), "--recipe", (Dir() / "nodepth.yaml").string(),
              "-o", (Dir() / "x").string(), "--sweep", "depth_um=5:100:4"},
             Dir());
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("no defect of the recipe has a depth"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("nodepth.yaml"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("leave --sweep out"), std::string::npos) << r.err;
}

}  // namespace
}  // namespace flawforge
