// BRDF fitting: parameter recovery from samples of known models, conversion
// between models, the fit-brdf command end to end, and its bad inputs.
#include "flawforge/fit/brdf_fit.h"

#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "flawforge/render/material_io.h"
#include "flawforge/testing/cli_runner.h"
#include "flawforge/testing/test_util.h"
#include "flawforge/util/error.h"
#include "flawforge/util/file.h"
#include "flawforge/util/rng.h"

namespace flawforge::fit {
namespace {

using render::BrdfMeasurement;
using render::Material;
using render::MaterialType;
using render::Rgb;
using render::Vec2f;
using render::Vec3f;

// `n` measurements of `m` at random (wo, wi): wo uniform over the hemisphere
// (θo < 87°), wi alternately cosine-distributed and drawn by the BSDF's sampler.
std::vector<BrdfMeasurement> Measure(const Material& m, int n, uint64_t seed) {
  const render::Bsdf bsdf = render::MakeBsdf(m);
  Rng rng(seed, 0, Stream::kUser);
  std::vector<BrdfMeasurement> out;
  while (static_cast<int>(out.size()) < n) {
    const float z = 0.05f + 0.95f * rng.UniformF();
    const Vec3f wo =
        render::SphericalDirection(std::sqrt(1 - z * z), z, 6.2831853f * rng.UniformF());
    const Vec2f u(rng.UniformF(), rng.UniformF());
    Vec3f wi = render::SampleCosineHemisphere(u);
    if (out.size() % 2 == 1) {
      const render::BsdfSample s = bsdf.Sample(wo, u, rng.UniformF());
      if (!s.valid()) continue;
      wi = s.wi;
    }
    if (wi.z() < 0.02f) continue;
    out.push_back({wi, wo, bsdf.Eval(wo, wi)});
  }
  return out;
}

Material Conductor(const Rgb& f0, float roughness) {
  Material m;
  m.type = MaterialType::kConductor;
  m.conductor_f0 = f0;
  m.roughness = roughness;
  return m;
}

void ExpectRgbNear(const Rgb& a, const Rgb& b, float tol, const std::string& what) {
  for (int c = 0; c < 3; ++c) EXPECT_NEAR(a[c], b[c], tol) << what << " channel " << c;
}

TEST(BrdfFitTest, GgxRecoversAKnownConductor) {
  for (const auto& [f0, roughness, metric] :
       {std::tuple{Rgb(0.95f, 0.64f, 0.54f), 0.3f, BrdfMetric::kLog},
        std::tuple{Rgb(0.56f, 0.57f, 0.58f), 0.12f, BrdfMetric::kLog},
        std::tuple{Rgb(0.9f, 0.8f, 0.4f), 0.55f, BrdfMetric::kCosine}}) {
    const Material truth = Conductor(f0, roughness);
    BrdfFitOptions o;
    o.model = BrdfModel::kGgx;
    o.metric = metric;
    const BrdfFitResult r = FitBrdf(Measure(truth, 1500, 3), o);
    ASSERT_EQ(r.material.type, MaterialType::kConductor);
    std::printf(
        "  ggx r=%.2f %s: roughness %.4f f0 %.4f %.4f %.4f, error %.3g, rel %.4f, %d evals, %.2f "
        "s\n",
        roughness, BrdfMetricName(metric), r.material.roughness, r.material.conductor_f0[0],
        r.material.conductor_f0[1], r.material.conductor_f0[2], r.error,
        r.rms_relative_error.maxCoeff(), r.evaluations, r.seconds);
    EXPECT_NEAR(r.material.roughness, roughness, 0.02);
    ExpectRgbNear(r.material.conductor_f0, f0, 0.02f, "f0");
    EXPECT_LT(r.rms_relative_error.maxCoeff(), 0.05);
    EXPECT_EQ(r.num_samples, 1500);
    EXPECT_GT(r.evaluations, 100);
    EXPECT_NO_THROW(r.material.Check());
  }
}

TEST(BrdfFitTest, WardRecoversItsWidths) {
  Material truth;
  truth.type = MaterialType::kWard;
  truth.base_color = Rgb(0.3f, 0.2f, 0.1f);
  truth.ward_ks = Rgb(0.15f, 0.2f, 0.25f);
  truth.ward_alpha_x = 0.12f;
  truth.ward_alpha_y = 0.3f;
  BrdfFitOptions o;
  o.model = BrdfModel::kWard;
  const BrdfFitResult r = FitBrdf(Measure(truth, 1500, 4), o);
  ASSERT_EQ(r.material.type, MaterialType::kWard);
  std::printf("  ward: alpha %.4f %.4f, ks %.4f, kd %.4f, error %.3g, %d evals, %.2f s\n",
              r.material.ward_alpha_x, r.material.ward_alpha_y, r.material.ward_ks[2],
              r.material.base_color[0], r.error, r.evaluations, r.seconds);
  EXPECT_NEAR(r.material.ward_alpha_x, 0.12f, 0.02f);
  EXPECT_NEAR(r.material.ward_alpha_y, 0.3f, 0.02f);
  ExpectRgbNear(r.material.ward_ks, truth.ward_ks, 0.02f, "ks");
  ExpectRgbNear(r.material.base_color, truth.base_color, 0.02f, "kd");
}

TEST(BrdfFitTest, PrincipledRecoversAPrincipledSample) {
  Material truth;
  truth.type = MaterialType::kPrincipled;
  truth.base_color = Rgb(0.7f, 0.4f, 0.2f);
  truth.metallic = 0.0f;
  truth.roughness = 0.35f;
  truth.specular_ior_level = 0.5f;
  BrdfFitOptions o;
  o.model = BrdfModel::kPrincipled;
  const BrdfFitResult r = FitBrdf(SampleMaterialBrdf(truth, 2000), o);
  std::printf(
      "  principled: base %.4f %.4f %.4f metallic %.4f roughness %.4f level %.4f, "
      "error %.3g, %d evals, %.2f s\n",
      r.material.base_color[0], r.material.base_color[1], r.material.base_color[2],
      r.material.metallic, r.material.roughness, r.material.specular_ior_level, r.error,
      r.evaluations, r.seconds);
  ExpectRgbNear(r.material.base_color, truth.base_color, 0.03f, "base_color");
  EXPECT_NEAR(r.material.metallic, 0.0f, 0.05f);
  EXPECT_NEAR(r.material.roughness, 0.35f, 0.05f);
  EXPECT_NEAR(r.material.specular_ior_level, 0.5f, 0.05f);
}

TEST(BrdfFitTest, LafortuneToGgxGivesAnErrorAndASensibleRoughness) {
  Material phong;
  phong.type = MaterialType::kLafortune;
  phong.base_color = Rgb::Zero();
  phong.lafortune_lobes[0].cx = phong.lafortune_lobes[0].cy = -1.0f;
  phong.lafortune_lobes[0].cz = 1.0f;
  phong.lafortune_lobes[0].n = 40.0f;
  phong.lafortune_lobes[0].rho = Rgb(0.9f, 0.7f, 0.5f);
  BrdfFitOptions o;
  o.model = BrdfModel::kGgx;
  const std::vector<BrdfMeasurement> samples = SampleMaterialBrdf(phong, 2000);
  const BrdfFitResult r = FitBrdf(samples, o);
  // A Phong lobe about the mirror direction, cosⁿ(2θh) ≈ cos⁴ⁿ(θh), is close
  // to a microfacet lobe of α ≈ √(2 / (4n + 2)) (Walter et al. 2007) near
  // normal view; toward grazing a microfacet lobe grows as 1/cosθo and a Phong
  // lobe does not, so the fit settles on a wider, dimmer lobe.
  const float phong_alpha = std::sqrt(2.0f / (4.0f * 40.0f + 2.0f));
  const float alpha = r.material.roughness * r.material.roughness;
  std::printf(
      "  lafortune n=40 -> ggx: roughness %.4f (alpha %.4f vs phong-equivalent %.4f), "
      "f0 %.3f %.3f %.3f, error %.3g, rel %.3f %.3f %.3f, %d evals, %.2f s\n",
      r.material.roughness, alpha, phong_alpha, r.material.conductor_f0[0],
      r.material.conductor_f0[1], r.material.conductor_f0[2], r.error, r.rms_relative_error[0],
      r.rms_relative_error[1], r.rms_relative_error[2], r.evaluations, r.seconds);
  EXPECT_GT(alpha, phong_alpha);
  EXPECT_LT(alpha, 3.0f * phong_alpha);
  // Red reflects most in the source, so it must in the fit too.
  EXPECT_GT(r.material.conductor_f0[0], r.material.conductor_f0[1]);
  EXPECT_GT(r.material.conductor_f0[1], r.material.conductor_f0[2]);
  // The shapes differ, so the error is real; no roughness on a grid (with
  // the source's reflectances as f0) beats the fit.
  EXPECT_GT(r.error, 0.0);
  EXPECT_TRUE(std::isfinite(r.rms_relative_error.sum()));
  for (int i = 1; i <= 20; ++i) {
    const Material m = Conductor(Rgb(0.9f, 0.7f, 0.5f), 0.05f * static_cast<float>(i));
    EXPECT_LE(r.error, BrdfFitError(render::MakeBsdf(m), samples, BrdfMetric::kLog) + 1e-12)
        << "roughness " << m.roughness;
  }
}

TEST(BrdfFitTest, FitIsDeterministic) {
  const std::vector<BrdfMeasurement> data = Measure(Conductor(Rgb(0.8f, 0.7f, 0.6f), 0.4f), 300, 9);
  BrdfFitOptions o;
  o.model = BrdfModel::kLafortune;
  o.num_starts = 3;
  o.polish_evaluations = 300;
  const BrdfFitResult a = FitBrdf(data, o), b = FitBrdf(data, o);
  EXPECT_EQ(a.error, b.error);
  EXPECT_EQ(a.evaluations, b.evaluations);
  EXPECT_EQ(a.material.lafortune_lobes[0].n, b.material.lafortune_lobes[0].n);
  EXPECT_NO_THROW(a.material.Check());
}

TEST(BrdfFitTest, BadInputsAreErrors) {
  EXPECT_THROW(ParseBrdfModel("phong"), Error);
  EXPECT_THROW(ParseBrdfMetric("l1"), Error);
  EXPECT_EQ(ParseBrdfModel("ward"), BrdfModel::kWard);
  BrdfFitOptions o;
  EXPECT_THROW(FitBrdf({}, o), Error);
  // Below the horizon, or not finite: nothing to fit.
  std::vector<BrdfMeasurement> bad(3);
  bad[0].wi = Vec3f(0, 0, -1);
  bad[1].value = Rgb(std::nanf(""), 0, 0);
  bad[2].value = Rgb(-1, 0, 0);
  EXPECT_THROW(FitBrdf(bad, o), Error);
  o.lafortune_lobes = 4;
  EXPECT_THROW(FitBrdf(Measure(Conductor(Rgb::Constant(0.5f), 0.5f), 10, 1), o), Error);
  FitBrdfCommandOptions c;
  c.input = "no/such/file.csv";
  c.output = "out.yaml";
  EXPECT_THROW(RunFitBrdf(c), Error);
  EXPECT_EQ(SelectMeasurements(Measure(Conductor(Rgb::Constant(0.5f), 0.5f), 100, 1), 10).size(),
            10u);
}

// The command end to end: a CSV fixture of GGX samples → material file and
// report; then a conversion of that material file to Ward; then bad input.
TEST(FitBrdfCommandTest, CsvToMaterialFileAndConversion) {
  testing::ScratchDir dir;
  const Material truth = Conductor(Rgb(0.9f, 0.6f, 0.3f), 0.25f);
  std::string csv = "theta_i,phi_i,theta_o,phi_o,r,g,b\n";
  for (const BrdfMeasurement& m : Measure(truth, 800, 11)) {
    const auto deg = [](const Vec3f& w, char* out) {
      std::snprintf(out, 64, "%.7g,%.7g", std::acos(std::min(w.z(), 1.0f)) * 57.29578f,
                    render::SphericalPhi(w) * 57.29578f);
    };
    char wi[64], wo[64], line[256];
    deg(m.wi, wi);
    deg(m.wo, wo);
    std::snprintf(line, sizeof(line), "%s,%s,%.9g,%.9g,%.9g\n", wi, wo, m.value[0], m.value[1],
                  m.value[2]);
    csv += line;
  }
  const std::string csv_path = (dir / "ggx.csv").string();
  WriteFileAtomic(csv_path, csv);

  FitBrdfCommandOptions c;
  c.input = csv_path;
  c.output = (dir / "fitted.yaml").string();
  c.report = (dir / "fit.json").string();
  c.fit.model = BrdfModel::kGgx;
  const BrdfFitResult r = RunFitBrdf(c);
  const render::MaterialFile back = render::LoadMaterialFile(c.output);
  EXPECT_EQ(back.material.type, MaterialType::kConductor);
  EXPECT_NEAR(back.material.roughness, 0.25f, 0.02f);
  ExpectRgbNear(back.material.conductor_f0, truth.conductor_f0, 0.02f, "f0 read back");
  EXPECT_EQ(back.material.roughness, r.material.roughness);  // written exactly
  const std::string yaml = ReadFile(c.output);
  EXPECT_NE(yaml.find("# written by flawforge fit-brdf from ggx.csv"), std::string::npos) << yaml;
  EXPECT_NE(yaml.find("error"), std::string::npos);
  const nlohmann::json report = nlohmann::json::parse(ReadFile(c.report));
  EXPECT_EQ(report["model"], "ggx");
  EXPECT_EQ(report["metric"], "log");
  EXPECT_DOUBLE_EQ(report["error"].get<double>(), r.error);
  EXPECT_EQ(report["rms_relative_error"].size(), 3u);
  EXPECT_EQ(report["num_samples"], 800);
  EXPECT_GT(report["evaluations"].get<int>(), 0);
  EXPECT_NEAR(report["parameters"]["roughness"].get<double>(), r.material.roughness, 1e-6);

  // Conversion: the fitted material file → Ward.
  FitBrdfCommandOptions w;
  w.input = c.output;
  w.output = (dir / "ward.yaml").string();
  w.fit.model = BrdfModel::kWard;
  w.fit.max_samples = 1500;
  const BrdfFitResult rw = RunFitBrdf(w);
  const render::MaterialFile ward = render::LoadMaterialFile(w.output);
  EXPECT_EQ(ward.material.type, MaterialType::kWard);
  EXPECT_GT(ward.material.ward_ks[0], ward.material.ward_ks[2]);
  EXPECT_LT(rw.rms_relative_error.maxCoeff(), 0.8);

  // A CSV whose rows are all unusable (value rows below the horizon are
  // rejected by the reader; grazing rows at exactly 90° by the fitter).
  const std::string grazing = (dir / "grazing.csv").string();
  WriteFileAtomic(grazing, "theta_i,phi_i,theta_o,phi_o,value\n90,0,90,180,0.5\n");
  c.input = grazing;
  EXPECT_THROW(RunFitBrdf(c), Error);
}

TEST(FitBrdfCommandTest, CliReportsTheErrorAndRejectsBadFlags) {
  testing::ScratchDir dir;
  Material ward;
  ward.type = MaterialType::kWard;
  ward.base_color = Rgb::Constant(0.2f);
  ward.ward_ks = Rgb::Constant(0.3f);
  ward.ward_alpha_x = ward.ward_alpha_y = 0.2f;
  const std::string in = (dir / "ward.yaml").string();
  render::WriteMaterialFile(in, ward, {}, "");
  const std::string out = (dir / "principled.yaml").string();
  const auto ok = testing::RunCli(
      {"fit-brdf", in, "-o", out, "--model", "principled", "--max-samples", "600", "--starts", "4"},
      dir.path());
  ASSERT_EQ(ok.exit_code, 0) << ok.err;
  EXPECT_NE(ok.out.find("fitted principled to"), std::string::npos) << ok.out;
  EXPECT_NE(ok.out.find("log error"), std::string::npos) << ok.out;
  EXPECT_EQ(render::LoadMaterialFile(out).material.type, MaterialType::kPrincipled);
  const auto bad_model =
      testing::RunCli({"fit-brdf", in, "-o", out, "--model", "phong"}, dir.path());
  EXPECT_EQ(bad_model.exit_code, 2);
  EXPECT_NE(bad_model.err.find("unknown BRDF model"), std::string::npos) << bad_model.err;
}

}  // namespace
}  // namespace flawforge::fit
