#include "flawforge/render/bsdf.h"

#include <gtest/gtest.h>

#include <map>
#include <string>
#include <vector>

#include "flawforge/recipe/dict.h"
#include "flawforge/render/bsdf_lanes.h"
#include "flawforge/render/bsdf_testing.h"
#include "flawforge/render/chi2_test_util.h"
#include "flawforge/util/error.h"
#include "flawforge/util/rng.h"

namespace flawforge::render {
namespace {

struct NamedBsdf {
  std::string kind;  // lambert, conductor, principled
  std::string name;
  Bsdf bsdf;
  float roughness = 1.0f;  // of the narrowest lobe, for choosing checks
  bool chi2 = false;       // whether to run the χ² test on it
};

Material Principled(float roughness, float metallic, float anisotropic, float coat) {
  Material m;
  m.type = MaterialType::kPrincipled;
  m.base_color = Rgb::Constant(1.0f);  // white: the hardest case for energy
  m.roughness = roughness;
  m.metallic = metallic;
  m.anisotropic = anisotropic;
  m.anisotropic_rotation = 0.15f;
  m.coat_weight = coat;
  // A coat as rough as the base keeps the uniform-sampling comparison
  // meaningful; the default thin coat (0.03) is checked separately below.
  m.coat_roughness = roughness;
  return m;
}

// The parameter grid of the brief: roughness 0.05..1, metallic 0/0.5/1,
// anisotropic 0/0.8, coat 0/1, for every kind.
std::vector<NamedBsdf> TestBsdfs() {
  std::vector<NamedBsdf> out;
  out.push_back({"lambert", "lambert white", Bsdf(LambertBsdf{Rgb::Constant(1.0f)}), 1, true});
  out.push_back({"lambert", "lambert colour", Bsdf(LambertBsdf{Rgb(0.5f, 0.2f, 0.8f)}), 1, false});
  const float roughnesses[] = {0.05f, 0.3f, 0.6f, 1.0f};
  for (float r : roughnesses) {
    for (float aniso : {0.0f, 0.8f}) {
      for (bool ior : {false, true}) {
        Material m;
        m.type = MaterialType::kConductor;
        m.roughness = r;
        m.anisotropic = aniso;
        m.anisotropic_rotation = 0.3f;
        m.conductor_use_ior = ior;
        m.conductor_f0 = Rgb::Constant(1.0f);
        const std::string name = "conductor r=" + std::to_string(r) +
                                 " aniso=" + std::to_string(aniso) + (ior ? " eta,k" : " f0=1");
        out.push_back({"conductor", name, MakeBsdf(m), r, r >= 0.3f && !ior});
      }
    }
  }
  for (float r : roughnesses) {
    for (float metallic : {0.0f, 0.5f, 1.0f}) {
      for (float aniso : {0.0f, 0.8f}) {
        for (float coat : {0.0f, 1.0f}) {
          const std::string name =
              "principled r=" + std::to_string(r) + " metallic=" + std::to_string(metallic) +
              " aniso=" + std::to_string(aniso) + " coat=" + std::to_string(coat);
          out.push_back({"principled", name, MakeBsdf(Principled(r, metallic, aniso, coat)), r,
                         r == 0.3f || r == 1.0f});
        }
      }
    }
  }
  // Blender's default thin coat on a rough base, and a strong specular.
  Material thin_coat = Principled(0.5f, 0.0f, 0.0f, 1.0f);
  thin_coat.coat_roughness = 0.03f;
  out.push_back({"principled", "principled thin coat", MakeBsdf(thin_coat), 0.03f, false});
  Material strong = Principled(0.4f, 0.0f, 0.0f, 0.0f);
  strong.ior = 3.0f;
  strong.specular_ior_level = 1.0f;
  strong.specular_tint = Rgb(1.0f, 0.7f, 0.4f);
  out.push_back({"principled", "principled ior=3 level=1 tinted", MakeBsdf(strong), 0.4f, true});
  return out;
}

// Reflected energy ∫ f cosθi dωi for wo, by the BSDF's own sampling.
Estimate EnergyBySampling(const Bsdf& b, const Vec3f& wo, uint64_t seed) {
  return Integrate(64, seed, [&](const Vec2f& u, float uc) -> Rgb {
    const BsdfSample s = b.Sample(wo, u, uc);
    if (!s.valid()) return Rgb::Zero();
    return s.f * (s.wi.z() / s.pdf);
  });
}

// The same by uniform hemisphere sampling (independent of Sample and Pdf).
Estimate EnergyByUniform(const Bsdf& b, const Vec3f& wo, uint64_t seed) {
  return Integrate(128, seed, [&](const Vec2f& u, float) -> Rgb {
    const Vec3f wi = SampleUniformHemisphere(u);
    return b.Eval(wo, wi) * (wi.z() / UniformHemispherePdf());
  });
}

TEST(BsdfTest, WhiteFurnaceEnergyAtMostOneAndEstimatorsAgree) {
  const float thetas_deg[] = {0, 20, 40, 60, 75, 85};
  std::map<std::string, double> max_energy;
  uint64_t seed = 100;
  for (const NamedBsdf& nb : TestBsdfs()) {
    for (float t : thetas_deg) {
      const Vec3f wo = Direction(t * kPi / 180.0f, 0.7f);
      const Estimate own = EnergyBySampling(nb.bsdf, wo, seed++);
      max_energy[nb.kind] = std::max(max_energy[nb.kind], own.mean);
      EXPECT_LE(own.mean, 1.0 + 0.005 + 4.0 * own.sigma) << nb.name << " theta_o=" << t;
      // Uniform sampling cannot resolve a narrow lobe in a few thousand
      // samples: compare only where every lobe has roughness ≥ 0.3.
      if (nb.roughness < 0.3f) continue;
      const Estimate uni = EnergyByUniform(nb.bsdf, wo, seed++);
      const double tol = 4.0 * std::hypot(own.sigma, uni.sigma) + 0.01;
      EXPECT_NEAR(own.mean, uni.mean, tol) << nb.name << " theta_o=" << t;
    }
  }
  for (const auto& [kind, e] : max_energy) {
    std::printf("  max furnace energy %-10s %.4f\n", kind.c_str(), e);
    RecordProperty("max_energy_" + kind, std::to_string(e));
  }
}

TEST(BsdfTest, NonNegativeZeroBelowHorizonAndReciprocal) {
  Rng rng(5, 0, Stream::kUser);
  for (const NamedBsdf& nb : TestBsdfs()) {
    int failures = 0;
    for (int i = 0; i < 2000 && failures < 3; ++i) {
      const Vec3f wo = SampleUniformSphere(Vec2f(rng.UniformF(), rng.UniformF()));
      const Vec3f wi = SampleUniformSphere(Vec2f(rng.UniformF(), rng.UniformF()));
      const Rgb f = nb.bsdf.Eval(wo, wi);
      const float pdf = nb.bsdf.Pdf(wo, wi);
      const bool ok_sign = f.allFinite() && (f >= 0.0f).all() && std::isfinite(pdf) && pdf >= 0;
      if (!ok_sign) ++failures;
      EXPECT_TRUE(ok_sign) << nb.name << " f=" << f.transpose() << " pdf=" << pdf;
      if (wo.z() <= 0.0f || wi.z() <= 0.0f) {
        if ((f != 0.0f).any() || pdf != 0.0f) ++failures;
        EXPECT_TRUE((f == 0.0f).all() && pdf == 0.0f) << nb.name << " below the horizon";
        continue;
      }
      if (!nb.bsdf.IsReciprocal()) continue;
      const Rgb g = nb.bsdf.Eval(wi, wo);
      const float scale = std::max(f.maxCoeff(), g.maxCoeff());
      const bool ok_rec = ((f - g).abs() <= 2e-5f * scale + 1e-6f).all();
      if (!ok_rec) ++failures;
      EXPECT_TRUE(ok_rec) << nb.name << " f(wo,wi)=" << f.transpose()
                          << " f(wi,wo)=" << g.transpose();
    }
  }
}

// The integrator evaluates a light at a block of hits with EvalPairs (and
// EvalMany evaluates many lights at one hit); both must give Eval's values
// exactly (images stay bit-identical), zeros below the horizon.
TEST(BsdfTest, EvalManyAndEvalPairsEqualEval) {
  Rng rng(6, 0, Stream::kUser);
  std::vector<NamedBsdf> cases = TestBsdfs();
  // Tinted metals: their F82-tint Fresnel is not 1, unlike the white grid's
  // (EvalMany evaluates them 8 lights per SIMD call).
  Material metal = Principled(0.35f, 1.0f, 0.0f, 0.0f);
  metal.base_color = Rgb(0.91f, 0.5f, 0.2f);
  metal.specular_tint = Rgb(0.8f, 0.9f, 0.6f);
  cases.push_back({"principled", "tinted bare metal", MakeBsdf(metal), 0.35f, false});
  metal.anisotropic = 0.7f;
  cases.push_back({"principled", "tinted anisotropic metal", MakeBsdf(metal), 0.35f, false});
  Material conductor;
  conductor.type = MaterialType::kConductor;
  conductor.roughness = 0.2f;
  conductor.conductor_f0 = Rgb(0.95f, 0.6f, 0.3f);
  conductor.specular_tint = Rgb(0.7f, 0.8f, 0.9f);
  cases.push_back({"conductor", "tinted f0/f82 conductor", MakeBsdf(conductor), 0.2f, false});
  for (const NamedBsdf& nb : cases) {
    for (int i = 0; i < 50; ++i) {
      const Vec3f wo = SampleUniformSphere(Vec2f(rng.UniformF(), rng.UniformF()));
      Vec3f wi[9];
      for (Vec3f& w : wi) w = SampleUniformSphere(Vec2f(rng.UniformF(), rng.UniformF()));
      Rgb f[9];
      nb.bsdf.EvalMany(wo, wi, 9, f);
      for (int k = 0; k < 9; ++k) {
        const Rgb g = nb.bsdf.Eval(wo, wi[k]);
        EXPECT_TRUE((f[k] == g).all())
            << nb.name << " many=" << f[k].transpose() << " one=" << g.transpose();
      }
      // EvalPairs: a wo per wi (one light at neighbouring hits), 17 pairs so
      // that two SIMD groups and a padded tail run.
      Vec3f wos[17], wis[17];
      for (int k = 0; k < 17; ++k) {
        wos[k] = SampleUniformSphere(Vec2f(rng.UniformF(), rng.UniformF()));
        wis[k] = SampleUniformSphere(Vec2f(rng.UniformF(), rng.UniformF()));
      }
      Rgb fp[17];
      nb.bsdf.EvalPairs(wos, wis, 17, fp);
      for (int k = 0; k < 17; ++k) {
        const Rgb g = nb.bsdf.Eval(wos[k], wis[k]);
        EXPECT_TRUE((fp[k] == g).all())
            << nb.name << " pairs=" << fp[k].transpose() << " one=" << g.transpose();
      }
    }
  }
}

#if defined(__x86_64__)
// Expects lane i of rgb (8 lanes, a channel each) to be Eval(wo[i], wi[i])
// within `rel` relative, and exactly 0 where Eval is; returns the largest
// relative deviation and counts the nonzero values compared.
float ExpectLanesNearEval(const Bsdf& bsdf, const Vec3f* wo, const Vec3f* wi, const lanes::F8* rgb,
                          float rel, const std::string& what, int* compared) {
  float worst = 0.0f;
  for (int i = 0; i < 8; ++i) {
    const Rgb want = bsdf.Eval(wo[i], wi[i]);
    for (int ch = 0; ch < 3; ++ch) {
      if (want[ch] == 0.0f) {
        EXPECT_EQ(rgb[ch][i], 0.0f) << what;
      } else {
        EXPECT_NEAR(rgb[ch][i], want[ch], rel * want[ch]) << what;
        worst = std::max(worst, std::abs(rgb[ch][i] - want[ch]) / want[ch]);
        ++*compared;
      }
    }
  }
  return worst;
}

// The integrator's directional-light blocks use the 3-division form of the
// F82 lobe: within a few ulps of Eval, for isotropic and anisotropic,
// rough and near-mirror metals, and 0 wherever Eval is 0.
TEST(BsdfTest, FastF82LanesStayWithinUlpsOfEval) {
  Rng rng(8, 0, Stream::kUser);
  for (const float roughness : {0.05f, 0.35f, 0.9f}) {
    for (const float anisotropic : {0.0f, 0.6f}) {
      Material metal = Principled(roughness, 1.0f, 0.0f, 0.0f);
      metal.base_color = Rgb(0.91f, 0.5f, 0.2f);
      metal.specular_tint = Rgb(0.8f, 0.9f, 0.6f);
      metal.anisotropic = anisotropic;
      const Bsdf bsdf = MakeBsdf(metal);
      GgxDistribution ggx;
      Rgb f0, f82;
      ASSERT_TRUE(bsdf.F82Lobe(&ggx, &f0, &f82));
      const lanes::GgxF82Lobe lobe(Vec3f::UnitZ(), ggx, f0, f82);
      for (int pass = 0; pass < 200; ++pass) {
        Vec3f wo[8], wi[8];
        lanes::F8 ox, oy, oz, lo, x, y, z;
        for (int i = 0; i < 8; ++i) {
          wo[i] = SampleUniformHemisphere(Vec2f(rng.UniformF(), rng.UniformF()));
          wi[i] = SampleUniformSphere(Vec2f(rng.UniformF(), rng.UniformF()));
          ox[i] = wo[i].x(), oy[i] = wo[i].y(), oz[i] = wo[i].z();
          x[i] = wi[i].x(), y[i] = wi[i].y(), z[i] = wi[i].z();
          lo[i] = ggx.Lambda(wo[i]);
        }
        lanes::F8 rgb[3];
        lanes::GgxF82LanesFast(lobe, ox, oy, oz, lo, x, y, z, rgb);
        int compared = 0;
        ExpectLanesNearEval(bsdf, wo, wi, rgb, 2e-6f,
                            "roughness " + std::to_string(roughness) + " anisotropic " +
                                std::to_string(anisotropic),
                            &compared);
      }
    }
  }
}

// The integrator's isotropic, orthographic form of the lobe (α ≥ 0.1 only):
// one view and light direction in the world, seen in the frames of many
// shading normals (each lane one), so that wo·wi is the same at every lane.
TEST(BsdfTest, IsoF82LanesStayCloseToEval) {
  Rng rng(13, 0, 0);
  int compared = 0;
  float worst = 0.0f;
  for (const float roughness : {0.32f, 0.35f, 0.6f, 0.9f}) {
    Material metal = Principled(roughness, 1.0f, 0.0f, 0.0f);
    metal.base_color = Rgb(0.91f, 0.5f, 0.2f);
    metal.specular_tint = Rgb(0.8f, 0.9f, 0.6f);
    const Bsdf bsdf = MakeBsdf(metal);
    GgxDistribution ggx;
    Rgb f0, f82;
    ASSERT_TRUE(bsdf.F82Lobe(&ggx, &f0, &f82));
    ASSERT_EQ(ggx.alpha_x, ggx.alpha_y);
    const lanes::GgxF82Lobe lobe(Vec3f::UnitZ(), ggx, f0, f82);
    for (int pass = 0; pass < 400; ++pass) {
      const Vec3f view = SampleUniformHemisphere(Vec2f(rng.UniformF(), rng.UniformF()));
      const Vec3f light = SampleUniformSphere(Vec2f(rng.UniformF(), rng.UniformF()));
      const float c = view.dot(light);
      if (c < -0.9f) continue;  // wo ≈ −wi: |h| → 0, relative rounding grows
      const lanes::IsoF82View v = lanes::MakeIsoF82View(lobe, c);
      Vec3f wo[8], wi[8];
      lanes::F8 oz, lo, z;
      for (int i = 0; i < 8; ++i) {
        Vec3f n = SampleUniformSphere(Vec2f(rng.UniformF(), rng.UniformF()));
        if (n.dot(view) < 0.0f) n = -n;
        const Frame frame = Frame::FromZ(n);
        wo[i] = frame.ToLocal(view);
        wi[i] = frame.ToLocal(light);
        oz[i] = wo[i].z();
        z[i] = wi[i].z();
        lo[i] = ggx.Lambda(wo[i]);
      }
      lanes::F8 rgb[3];
      lanes::GgxF82LanesIso(lobe, v, oz, lo, z, rgb);
      worst =
          std::max(worst, ExpectLanesNearEval(bsdf, wo, wi, rgb, 1e-4f,
                                              "roughness " + std::to_string(roughness), &compared));
    }
  }
  EXPECT_GT(compared, 3000);
  std::printf("largest relative deviation: %.3g over %d values\n", worst, compared);  // 4.6e-5
}
#endif

TEST(BsdfTest, SampleMatchesPdfChi2) {
  std::vector<NamedBsdf> cases;
  for (NamedBsdf& nb : TestBsdfs()) {
    if (nb.chi2) cases.push_back(std::move(nb));
  }
  const float thetas[] = {0.9f, 0.05f};  // oblique and near-normal views
  Chi2Options opt;
  opt.num_samples = 60000;
  opt.num_tests = static_cast<int>(cases.size() * 2);
  double min_p = 1.0;
  std::string min_name;
  for (const NamedBsdf& nb : cases) {
    for (float theta : thetas) {
      const Vec3f wo = Direction(theta, 0.7f);
      opt.seed++;
      const Chi2Result r = Chi2GoodnessOfFit(
          [&](const Vec2f& u, float uc, Vec3f* w) {
            const BsdfSample s = nb.bsdf.Sample(wo, u, uc);
            *w = s.wi;
            if (s.valid()) {
              // A sample's reported pdf must be the one Pdf() gives.
              EXPECT_NEAR(s.pdf, nb.bsdf.Pdf(wo, s.wi), 1e-3f * s.pdf) << nb.name;
            }
            return s.valid();
          },
          [&](const Vec3f& wi) { return nb.bsdf.Pdf(wo, wi); }, opt);
      EXPECT_TRUE(r.passed) << nb.name << " theta_o=" << theta << ": " << r.message;
      if (r.p_value < min_p) {
        min_p = r.p_value;
        min_name = nb.name;
      }
    }
  }
  std::printf("  %zu chi2 tests, smallest p = %.3g (%s), reject below %.3g\n", cases.size() * 2,
              min_p, min_name.c_str(), opt.significance / opt.num_tests);
  RecordProperty("chi2_min_p", std::to_string(min_p));
}

TEST(BsdfTest, LambertIsAlbedoOverPi) {
  const LambertBsdf l{Rgb(0.2f, 0.5f, 0.9f)};
  const Rgb f = Bsdf(l).Eval(Direction(0.3f, 1.0f), Direction(1.1f, 4.0f));
  EXPECT_TRUE(((f - l.albedo / kPi).abs() < 1e-7f).all()) << f.transpose();
}

TEST(BsdfTest, SmoothConductorAtNormalIncidenceReflectsF0) {
  const Vec3f wo(0, 0, 1);
  // F82-tint with f82 = 1 (Schlick): reflects f0.
  ConductorBsdf c;
  c.ggx = GgxFromRoughness(0.01f, 0.0f);
  c.f0 = Rgb(0.9f, 0.6f, 0.3f);
  Rgb e = Rgb::Zero();
  for (int i = 0; i < 256; ++i) {
    const BsdfSample s = c.Sample(wo, StratifiedSample2D(i, 16, 16, Vec2f(0.5f, 0.5f)), 0.5f);
    ASSERT_TRUE(s.valid());
    e += s.f * s.wi.z() / s.pdf / 256.0f;
  }
  EXPECT_TRUE(((e - c.f0).abs() < 1e-3f).all()) << e.transpose();
  // Complex IOR: ((η-1)² + k²) / ((η+1)² + k²) at normal incidence.
  c.fresnel = ConductorBsdf::FresnelModel::kComplexIor;
  c.eta = Rgb(0.143f, 0.374f, 1.442f);
  c.k = Rgb(3.983f, 2.385f, 1.603f);
  const Rgb expected =
      ((c.eta - 1).square() + c.k.square()) / ((c.eta + 1).square() + c.k.square());
  e = Rgb::Zero();
  for (int i = 0; i < 256; ++i) {
    const BsdfSample s = c.Sample(wo, StratifiedSample2D(i, 16, 16, Vec2f(0.5f, 0.5f)), 0.5f);
    e += s.f * s.wi.z() / s.pdf / 256.0f;
  }
  EXPECT_TRUE(((e - expected).abs() < 1e-3f).all())
      << e.transpose() << " vs " << expected.transpose();
}

TEST(BsdfTest, FresnelClosedForms) {
  EXPECT_NEAR(FresnelDielectric(1.0f, 1.5f), 0.04f, 1e-6f);
  EXPECT_NEAR(FresnelDielectric(0.0f, 1.5f), 1.0f, 1e-6f);
  EXPECT_NEAR(FresnelDielectric(0.3f, 1.0f), 0.0f, 1e-7f);
  EXPECT_NEAR(F0FromIor(IorFromF0(0.3f)), 0.3f, 1e-5f);
  // A dielectric is a conductor with k = 0.
  for (float c : {0.1f, 0.5f, 0.9f}) {
    EXPECT_NEAR(FresnelConductor(c, Rgb::Constant(1.5f), Rgb::Zero())[0],
                FresnelDielectric(c, 1.5f), 1e-5f);
  }
  const Rgb f0(0.9f, 0.5f, 0.1f), tint(0.8f, 0.4f, 1.0f);
  for (float mu : {0.05f, 0.3f, 0.7f, 1.0f}) {
    const Rgb schlick = f0 + (1.0f - f0) * std::pow(1.0f - mu, 5.0f);
    EXPECT_TRUE(((FresnelF82Tint(mu, f0, Rgb::Constant(1.0f)) - schlick).abs() < 1e-6f).all());
  }
  const Rgb at82 = FresnelF82Tint(1.0f / 7.0f, f0, tint);
  const Rgb schlick82 = f0 + (1.0f - f0) * std::pow(6.0f / 7.0f, 5.0f);
  EXPECT_TRUE(((at82 - tint * schlick82).abs() < 1e-5f).all()) << at82.transpose();
}

TEST(BsdfTest, DielectricAlbedoTableMatchesDirectIntegration) {
  Rng rng(9, 0, Stream::kUser);
  for (const auto& [mu, r, eta] : {std::tuple{0.83f, 0.37f, 1.5f}, std::tuple{0.21f, 0.72f, 1.33f},
                                   std::tuple{0.5f, 0.1f, 2.4f}, std::tuple{0.07f, 0.9f, 1.5f}}) {
    const GgxDistribution ggx(r * r, r * r);
    const Vec3f wo(std::sqrt(1 - mu * mu), 0, mu);
    double sum = 0.0;
    const int n = 200000;
    for (int i = 0; i < n; ++i) {
      const Vec3f wm = ggx.SampleVisibleNormal(wo, Vec2f(rng.UniformF(), rng.UniformF()));
      const Vec3f wi = Reflect(wo, wm);
      if (wi.z() > 0) sum += FresnelDielectric(wo.dot(wm), eta) * ggx.G(wo, wi) / ggx.G1(wo);
    }
    EXPECT_NEAR(DielectricAlbedo(mu, r * r, eta), sum / n, 0.004)
        << "mu=" << mu << " r=" << r << " eta=" << eta;
  }
}

TEST(BsdfTest, PrincipledMetallicEqualsConductorWithBaseColorF0) {
  Material m = Principled(0.4f, 1.0f, 0.6f, 0.0f);
  m.base_color = Rgb(0.9f, 0.7f, 0.3f);
  const Bsdf p = MakeBsdf(m);
  Material c;
  c.type = MaterialType::kConductor;
  c.roughness = m.roughness;
  c.anisotropic = m.anisotropic;
  c.anisotropic_rotation = m.anisotropic_rotation;
  c.conductor_f0 = m.base_color;
  const Bsdf conductor = MakeBsdf(c);
  Rng rng(11, 0, Stream::kUser);
  for (int i = 0; i < 500; ++i) {
    const Vec3f wo = SampleUniformHemisphere(Vec2f(rng.UniformF(), rng.UniformF()));
    const Vec3f wi = SampleUniformHemisphere(Vec2f(rng.UniformF(), rng.UniformF()));
    const Rgb a = p.Eval(wo, wi), b = conductor.Eval(wo, wi);
    EXPECT_TRUE(((a - b).abs() <= 1e-5f * b.maxCoeff() + 1e-7f).all())
        << a.transpose() << " vs " << b.transpose();
    EXPECT_NEAR(p.Pdf(wo, wi), conductor.Pdf(wo, wi), 1e-5f * conductor.Pdf(wo, wi) + 1e-7f);
  }
}

TEST(BsdfTest, PrincipledWithoutSpecularIsLambert) {
  Material m;
  m.type = MaterialType::kPrincipled;
  m.base_color = Rgb(0.6f, 0.3f, 0.1f);
  m.roughness = 1.0f;
  m.metallic = 0.0f;
  m.specular_ior_level = 0.0f;
  const Bsdf p = MakeBsdf(m);
  Rng rng(12, 0, Stream::kUser);
  for (int i = 0; i < 200; ++i) {
    const Vec3f wo = SampleUniformHemisphere(Vec2f(rng.UniformF(), rng.UniformF()));
    const Vec3f wi = SampleUniformHemisphere(Vec2f(rng.UniformF(), rng.UniformF()));
    EXPECT_TRUE(((p.Eval(wo, wi) - m.base_color / kPi).abs() < 1e-6f).all());
  }
  // With Blender's default specular (F0 = 0.04), a rough dielectric stays
  // close to Lambert: the specular takes ≈ F0 of the energy near normal view.
  m.specular_ior_level = 0.5f;
  const Estimate e = EnergyBySampling(MakeBsdf(m), Vec3f(0, 0, 1), 3);
  EXPECT_NEAR(e.mean, 0.6 * (1 - 0.04) + 0.04, 0.02);
}

TEST(BsdfTest, SpecularIorLevelScalesF0AsBlender) {
  Material m;
  m.base_color = Rgb::Zero();
  m.roughness = 0.02f;
  for (const auto& [level, f0] :
       {std::pair{0.5f, 0.04f}, std::pair{1.0f, 0.08f}, std::pair{0.25f, 0.02f}}) {
    m.specular_ior_level = level;
    const Estimate e = EnergyBySampling(MakeBsdf(m), Vec3f(0, 0, 1), 4);
    EXPECT_NEAR(e.mean, f0, 2e-3) << "level " << level;
  }
}

TEST(BsdfTest, CoatAttenuatesTheBase) {
  Material m = Principled(0.5f, 0.0f, 0.0f, 0.0f);
  m.base_color = Rgb::Constant(0.5f);
  const Vec3f wo = Direction(1.2f, 0.0f), wi = Direction(0.4f, 2.0f);
  const float without = MakeBsdf(m).Eval(wo, wi)[0];
  m.coat_weight = 1.0f;
  m.coat_roughness = 0.03f;
  const float with = MakeBsdf(m).Eval(wo, wi)[0];  // off the coat's mirror direction
  EXPECT_LT(with, without);
  EXPECT_GT(with, 0.5f * without);
  m.coat_tint = Rgb(1.0f, 0.5f, 0.2f);
  const Rgb tinted = MakeBsdf(m).Eval(wo, wi);
  EXPECT_GT(tinted[0], tinted[1]);
  EXPECT_GT(tinted[1], tinted[2]);
}

recipe::Dict Yaml(const std::string& text) { return recipe::Dict::Parse(text, "mat.yaml"); }

TEST(MaterialTest, ParsesEveryTypeWithDefaults) {
  {
    const recipe::Dict d = Yaml("type: lambert\nalbedo: [0.1, 0.2, 0.3]\n");
    const Material m = ParseMaterial(d);
    d.ReportUnused();
    EXPECT_EQ(m.type, MaterialType::kLambert);
    EXPECT_FLOAT_EQ(m.base_color[2], 0.3f);
  }
  {
    const recipe::Dict d = Yaml("type: conductor\nmetal: gold\nroughness: 0.2\n");
    const Material m = ParseMaterial(d);
    d.ReportUnused();
    EXPECT_TRUE(m.conductor_use_ior);
    EXPECT_NEAR(m.conductor_k[0], 3.983f, 1e-4f);
    EXPECT_FLOAT_EQ(m.roughness, 0.2f);
  }
  {
    const recipe::Dict d = Yaml(
        "type: principled\nbase_color: [0.8, 0.5, 0.2]\nmetallic: 1\nroughness: 0.35\n"
        "anisotropic: 0.5\nanisotropic_rotation: 0.25\ncoat_weight: 0.3\ncoat_roughness: 0.1\n"
        "coat_ior: 1.6\nspecular_ior_level: 0.6\nspecular_tint: [1, 0.9, 0.8]\nior: 1.45\n");
    const Material m = ParseMaterial(d);
    d.ReportUnused();
    EXPECT_FLOAT_EQ(m.metallic, 1.0f);
    EXPECT_FLOAT_EQ(m.coat_ior, 1.6f);
    EXPECT_FLOAT_EQ(m.specular_tint[2], 0.8f);
  }
  const Material def = ParseMaterial(Yaml("{}"));
  EXPECT_EQ(def.type, MaterialType::kPrincipled);
  EXPECT_FLOAT_EQ(def.roughness, 0.5f);
  EXPECT_FLOAT_EQ(def.ior, 1.5f);
}

TEST(MaterialTest, BadValuesNameTheFieldAndLine) {
  try {
    ParseMaterial(Yaml("type: principled\nmetallic: 0\nroughness: 1.5\n"));
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("roughness"), std::string::npos) << e.what();
    EXPECT_NE(e.where().find("mat.yaml:3"), std::string::npos) << e.where();
  }
  EXPECT_THROW(ParseMaterial(Yaml("type: lambert\nalbedo: [0.1, 0.2]\n")), Error);
  EXPECT_THROW(ParseMaterial(Yaml("type: plastic\n")), Error);
  EXPECT_THROW(ParseMaterial(Yaml("type: conductor\nmetal: gold\nf0: [1, 1, 1]\n")), Error);
  // A key of another type is never read, so ReportUnused names it.
  const recipe::Dict d = Yaml("type: lambert\nmetallic: 1\n");
  ParseMaterial(d);
  EXPECT_THROW(d.ReportUnused(), Error);
}

TEST(MaterialTest, ParamsPointIntoTheMaterial) {
  Material m;
  std::vector<MaterialParam> params = m.Params();
  bool found = false;
  for (MaterialParam& p : params) {
    EXPECT_LE(p.min, p.max);
    if (p.name == "roughness") {
      *p.value = 0.9f;
      found = true;
    }
    if (p.name == "base_color") {
      EXPECT_EQ(p.size, 3);
      p.value[1] = 0.25f;
    }
  }
  EXPECT_TRUE(found);
  EXPECT_FLOAT_EQ(m.roughness, 0.9f);
  EXPECT_FLOAT_EQ(m.base_color[1], 0.25f);
  const Bsdf b = MakeBsdf(m);
  const auto& pb = std::get<PrincipledBsdf>(b.variant());
  EXPECT_FLOAT_EQ(pb.ggx.alpha_x, 0.81f);
  Material lambert;
  lambert.type = MaterialType::kLambert;
  ASSERT_EQ(lambert.Params().size(), 1u);
  EXPECT_EQ(lambert.Params()[0].name, "albedo");
}

TEST(MaterialTest, TextureOverridesReplaceConstants) {
  Material m;
  m.metallic = 0.0f;
  ShadingOverrides o;
  o.has_metallic = true;
  o.metallic = 1.0f;
  o.has_roughness = true;
  o.roughness = 0.2f;
  const Bsdf b = MakeBsdf(m, &o);
  const auto& pb = std::get<PrincipledBsdf>(b.variant());
  EXPECT_FLOAT_EQ(pb.metallic, 1.0f);
  EXPECT_NEAR(pb.ggx.alpha_x, 0.04f, 1e-7f);
}

}  // namespace
}  // namespace flawforge::render
