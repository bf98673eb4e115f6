// Ward and Lafortune kinds: white furnace, reciprocity, non-negativity, χ² of
// the samplers, and their material keys.
#include <gtest/gtest.h>

#include <string>
#include <vector>

#include "flawforge/recipe/dict.h"
#include "flawforge/render/bsdf.h"
#include "flawforge/render/bsdf_testing.h"
#include "flawforge/render/chi2_test_util.h"
#include "flawforge/render/material_io.h"
#include "flawforge/util/error.h"
#include "flawforge/util/rng.h"

namespace flawforge::render {
namespace {

struct NamedBsdf {
  std::string name;
  Bsdf bsdf;
  bool broad = true;  // every lobe wide enough for uniform-sampling checks
};

WardBsdf Ward(const Rgb& kd, const Rgb& ks, float ax, float ay) {
  WardBsdf w;
  w.kd = kd;
  w.ks = ks;
  w.alpha_x = ax;
  w.alpha_y = ay;
  return w;
}

LafortuneLobe Lobe(float cx, float cy, float cz, float n, float rho) {
  LafortuneLobe l;
  l.cx = cx;
  l.cy = cy;
  l.cz = cz;
  l.n = n;
  l.rho = Rgb::Constant(rho);
  return l;
}

std::vector<NamedBsdf> TestBsdfs() {
  std::vector<NamedBsdf> out;
  // White specular alone: the hardest case for energy.
  for (float a : {0.05f, 0.2f, 0.5f, 1.0f}) {
    out.push_back({"ward ks=1 a=" + std::to_string(a),
                   Bsdf(Ward(Rgb::Zero(), Rgb::Constant(1.0f), a, a)), a >= 0.2f});
  }
  out.push_back(
      {"ward aniso 0.1/0.4", Bsdf(Ward(Rgb::Zero(), Rgb::Constant(1.0f), 0.1f, 0.4f)), false});
  out.push_back({"ward aniso 0.6/0.25 + kd",
                 Bsdf(Ward(Rgb(0.5f, 0.3f, 0.2f), Rgb(0.5f, 0.4f, 0.3f), 0.6f, 0.25f)), true});
  LafortuneBsdf phong;
  phong.kd = Rgb::Zero();
  phong.lobes[0] = Lobe(-1, -1, 1, 10, 1.0f);
  out.push_back({"lafortune phong n=10", Bsdf(phong), true});
  phong.lobes[0] = Lobe(-1, -1, 1, 1, 1.0f);
  out.push_back({"lafortune phong n=1", Bsdf(phong), true});
  LafortuneBsdf three;
  three.kd = Rgb::Constant(0.2f);
  three.num_lobes = 3;
  three.lobes[0] = Lobe(-1.0f, -0.7f, 0.9f, 40, 0.4f);  // anisotropic, off-specular
  three.lobes[1] = Lobe(1.0f, 1.0f, 0.5f, 5, 0.2f);     // retro-reflection
  three.lobes[2] = Lobe(-0.3f, -0.3f, 1.0f, 3, 0.2f);   // toward the normal
  out.push_back({"lafortune 3 lobes", Bsdf(three), false});
  LafortuneBsdf grazing;
  grazing.kd = Rgb::Zero();
  grazing.lobes[0] = Lobe(-1.0f, -1.0f, 0.6f, 4, 1.0f);  // grows toward grazing
  out.push_back({"lafortune grazing", Bsdf(grazing), true});
  return out;
}

TEST(AnalyticBsdfTest, WhiteFurnaceAtMostOneAndEstimatorsAgree) {
  uint64_t seed = 1;
  double max_ward = 0.0, max_lafortune = 0.0;
  for (const NamedBsdf& nb : TestBsdfs()) {
    for (float t : {0.0f, 30.0f, 60.0f, 80.0f, 88.0f}) {
      const Vec3f wo = Direction(t * kPi / 180.0f, 0.4f);
      const Estimate own = Integrate(64, seed++, [&](const Vec2f& u, float uc) -> Rgb {
        const BsdfSample s = nb.bsdf.Sample(wo, u, uc);
        return s.valid() ? Rgb(s.f * (s.wi.z() / s.pdf)) : Rgb(Rgb::Zero());
      });
      double& max_energy = nb.name.rfind("ward", 0) == 0 ? max_ward : max_lafortune;
      max_energy = std::max(max_energy, own.mean);
      EXPECT_LE(own.mean, 1.0 + 0.005 + 4.0 * own.sigma) << nb.name << " theta_o=" << t;
      EXPECT_GT(own.mean, 0.0) << nb.name << " theta_o=" << t;
      if (!nb.broad) continue;
      const Estimate uni = Integrate(128, seed++, [&](const Vec2f& u, float) -> Rgb {
        const Vec3f wi = SampleUniformHemisphere(u);
        return nb.bsdf.Eval(wo, wi) * (wi.z() / UniformHemispherePdf());
      });
      EXPECT_NEAR(own.mean, uni.mean, 4.0 * std::hypot(own.sigma, uni.sigma) + 0.01)
          << nb.name << " theta_o=" << t;
    }
  }
  std::printf("  max furnace energy: ward %.4f, lafortune %.4f\n", max_ward, max_lafortune);
  // A white normal-incidence Phong lobe (n = 10) reflects nearly all: the
  // bound is tight, not loose.
  EXPECT_GT(max_lafortune, 0.9);
  EXPECT_GT(max_ward, 0.8);
}

TEST(AnalyticBsdfTest, NonNegativeZeroBelowHorizonAndReciprocal) {
  Rng rng(7, 0, Stream::kUser);
  for (const NamedBsdf& nb : TestBsdfs()) {
    EXPECT_TRUE(nb.bsdf.IsReciprocal()) << nb.name;
    int failures = 0;
    for (int i = 0; i < 2000 && failures < 3; ++i) {
      const Vec3f wo = SampleUniformSphere(Vec2f(rng.UniformF(), rng.UniformF()));
      const Vec3f wi = SampleUniformSphere(Vec2f(rng.UniformF(), rng.UniformF()));
      const Rgb f = nb.bsdf.Eval(wo, wi);
      const float pdf = nb.bsdf.Pdf(wo, wi);
      const bool ok_sign = f.allFinite() && (f >= 0.0f).all() && std::isfinite(pdf) && pdf >= 0;
      failures += !ok_sign;
      EXPECT_TRUE(ok_sign) << nb.name << " f=" << f.transpose() << " pdf=" << pdf;
      if (wo.z() <= 0.0f || wi.z() <= 0.0f) {
        const bool zero = (f == 0.0f).all() && pdf == 0.0f;
        failures += !zero;
        EXPECT_TRUE(zero) << nb.name << " below the horizon";
        continue;
      }
      const Rgb g = nb.bsdf.Eval(wi, wo);
      const float scale = std::max(f.maxCoeff(), g.maxCoeff());
      const bool ok_rec = ((f - g).abs() <= 2e-5f * scale + 1e-6f).all();
      failures += !ok_rec;
      EXPECT_TRUE(ok_rec) << nb.name << " f(wo,wi)=" << f.transpose()
                          << " f(wi,wo)=" << g.transpose();
    }
  }
}

TEST(AnalyticBsdfTest, SampleMatchesPdfChi2) {
  const std::vector<NamedBsdf> cases = TestBsdfs();
  const float thetas[] = {1.1f, 0.05f};
  Chi2Options opt;
  opt.num_samples = 60000;
  opt.num_tests = static_cast<int>(cases.size() * 2);
  double min_p = 1.0;
  for (const NamedBsdf& nb : cases) {
    for (float theta : thetas) {
      const Vec3f wo = Direction(theta, 0.7f);
      opt.seed++;
      const Chi2Result r = Chi2GoodnessOfFit(
          [&](const Vec2f& u, float uc, Vec3f* w) {
            const BsdfSample s = nb.bsdf.Sample(wo, u, uc);
            *w = s.wi;
            if (s.valid()) {
              EXPECT_NEAR(s.pdf, nb.bsdf.Pdf(wo, s.wi), 1e-3f * s.pdf) << nb.name;
              EXPECT_TRUE(((s.f - nb.bsdf.Eval(wo, s.wi)).abs() <= 1e-5f * s.f.maxCoeff()).all());
            }
            return s.valid();
          },
          [&](const Vec3f& wi) { return nb.bsdf.Pdf(wo, wi); }, opt);
      EXPECT_TRUE(r.passed) << nb.name << " theta_o=" << theta << ": " << r.message;
      min_p = std::min(min_p, r.p_value);
    }
  }
  std::printf("  %zu chi2 tests, smallest p = %.3g\n", cases.size() * 2, min_p);
}

TEST(AnalyticBsdfTest, WardIsAnisotropicAlongTheTangent) {
  const Bsdf b(Ward(Rgb::Zero(), Rgb::Constant(0.5f), 0.4f, 0.1f));
  const Vec3f wo(0.0f, 0.0f, 1.0f);
  const Vec3f along_x = Direction(0.3f, 0.0f), along_y = Direction(0.3f, 0.5f * kPi);
  EXPECT_GT(b.Eval(wo, along_x)[0], 2.0f * b.Eval(wo, along_y)[0]);
  // The peak is at the mirror direction.
  EXPECT_GT(b.Eval(wo, wo)[0], b.Eval(wo, along_x)[0]);
}

recipe::Dict Yaml(const std::string& text) { return recipe::Dict::Parse(text, "mat.yaml"); }

TEST(AnalyticMaterialTest, ParseMakeAndWriteBack) {
  {
    const recipe::Dict d =
        Yaml("type: ward\nkd: [0.3, 0.2, 0.1]\nks: [0.2, 0.2, 0.3]\nalpha_x: 0.15\nalpha_y: 0.3\n");
    Material m = ParseMaterial(d);
    d.ReportUnused();
    EXPECT_EQ(m.type, MaterialType::kWard);
    const Bsdf b = MakeBsdf(m);
    const auto& w = std::get<WardBsdf>(b.variant());
    EXPECT_FLOAT_EQ(w.alpha_y, 0.3f);
    EXPECT_FLOAT_EQ(w.kd[2], 0.1f);
    EXPECT_EQ(m.Params().size(), 4u);
    // The material file writer gives the same material back.
    const recipe::Dict root = Yaml(MaterialFileYaml(m, {}, "test"));
    const Material back = ParseMaterial(root.Child("material"));
    EXPECT_EQ(back.type, MaterialType::kWard);
    EXPECT_EQ(back.ward_alpha_x, m.ward_alpha_x);
    EXPECT_TRUE((back.ward_ks == m.ward_ks).all());
  }
  {
    const recipe::Dict d = Yaml(
        "type: lafortune\nkd: [0.1, 0.1, 0.1]\nlobes:\n"
        "  - {cx: -1, cy: -0.9, cz: 0.8, n: 25, rho: [0.5, 0.4, 0.3]}\n"
        "  - {cx: 0.5, cy: 0.5, cz: 0.5, n: 3, rho: [0.1, 0.1, 0.1]}\n");
    Material m = ParseMaterial(d);
    d.ReportUnused();
    EXPECT_EQ(m.lafortune_num_lobes, 2);
    EXPECT_FLOAT_EQ(m.lafortune_lobes[0].cy, -0.9f);
    const Bsdf b = MakeBsdf(m);
    const auto& l = std::get<LafortuneBsdf>(b.variant());
    EXPECT_EQ(l.num_lobes, 2);
    EXPECT_FLOAT_EQ(l.lobes[1].n, 3.0f);
    EXPECT_EQ(m.Params().size(), 1u + 2u * 5u);
    const recipe::Dict root = Yaml(MaterialFileYaml(m, {}, ""));
    const Material back = ParseMaterial(root.Child("material"));
    EXPECT_EQ(root.GetInt("version", 0), 1);
    root.ReportUnused();
    EXPECT_EQ(back.lafortune_num_lobes, 2);
    EXPECT_EQ(back.lafortune_lobes[0].n, 25.0f);
    EXPECT_TRUE((back.lafortune_lobes[1].rho == m.lafortune_lobes[1].rho).all());
  }
}

TEST(AnalyticMaterialTest, BadValuesNameTheFieldAndLine) {
  const auto expect_error = [](const std::string& text, const std::string& field,
                               const std::string& where) {
    try {
      ParseMaterial(Yaml(text));
      ADD_FAILURE() << "no error for " << text;
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find(field), std::string::npos) << e.what();
      EXPECT_NE(e.where().find(where), std::string::npos) << e.where() << " for " << text;
    }
  };
  expect_error("type: ward\nkd: [0.1, 0.1, 0.1]\nalpha_x: 0\n", "alpha_x", "mat.yaml:3");
  expect_error("type: ward\nkd: [0.8, 0.1, 0.1]\nks: [0.5, 0.1, 0.1]\n", "ks", "mat.yaml:3");
  expect_error("type: lafortune\nlobes:\n  - {cx: -1}\n  - {cz: 1.5}\n", "cz", "mat.yaml:4");
  expect_error("type: lafortune\nlobes:\n  - {n: 0.5}\n", "n", "mat.yaml:3");
  expect_error("type: lafortune\nkd: [0.9, 0.9, 0.9]\nlobes:\n  - {rho: [0.2, 0, 0]}\n", "kd",
               "mat.yaml:2");
  EXPECT_THROW(ParseMaterial(Yaml("type: lafortune\nlobes: []\n")), Error);
  EXPECT_THROW(ParseMaterial(Yaml("type: lafortune\nlobes: [{}, {}, {}, {}]\n")), Error);
  // A lobe key nobody reads is reported.
  const recipe::Dict d = Yaml("type: lafortune\nlobes:\n  - {cx: -1, exponent: 3}\n");
  ParseMaterial(d);
  EXPECT_THROW(d.ReportUnused(), Error);
}

}  // namespace
}  // namespace flawforge::render
