#include "flawforge/render/sampling.h"

#include <gtest/gtest.h>

#include "flawforge/render/chi2_test_util.h"
#include "flawforge/util/rng.h"

namespace flawforge::render {
namespace {

// χ² tests in this file (Bonferroni); keep in step with the tests below.
constexpr int kNumChi2Tests = 12;

Chi2Options Options(uint64_t seed) {
  Chi2Options o;
  o.num_tests = kNumChi2Tests;
  o.seed = seed;
  o.num_samples = 100000;
  return o;
}

void ExpectPasses(const Chi2Result& r) {
  EXPECT_TRUE(r.passed) << r.message;
  ::testing::Test::RecordProperty("chi2", r.message);
  std::printf("  %s\n", r.message.c_str());
}

TEST(SamplingTest, CosineHemisphereChi2) {
  ExpectPasses(Chi2GoodnessOfFit(
      [](const Vec2f& u, float, Vec3f* w) {
        *w = SampleCosineHemisphere(u);
        return true;
      },
      [](const Vec3f& w) { return CosineHemispherePdf(w.z()); }, Options(1)));
}

TEST(SamplingTest, UniformSphereAndHemisphereChi2) {
  ExpectPasses(Chi2GoodnessOfFit(
      [](const Vec2f& u, float, Vec3f* w) {
        *w = SampleUniformSphere(u);
        return true;
      },
      [](const Vec3f&) { return UniformSpherePdf(); }, Options(2)));
  ExpectPasses(Chi2GoodnessOfFit(
      [](const Vec2f& u, float, Vec3f* w) {
        *w = SampleUniformHemisphere(u);
        return true;
      },
      [](const Vec3f& w) { return w.z() >= 0.0f ? UniformHemispherePdf() : 0.0f; }, Options(3)));
}

TEST(SamplingTest, UniformConeChi2) {
  // The cone's edge on a θ-bin edge (bins are π/10 wide): the midpoint rule
  // of the helper cannot integrate a jump inside a cell accurately.
  const float cos_max = std::cos(2.0f * kPi / 10.0f);
  ExpectPasses(Chi2GoodnessOfFit(
      [&](const Vec2f& u, float, Vec3f* w) {
        *w = SampleUniformCone(u, cos_max);
        return true;
      },
      [&](const Vec3f& w) { return w.z() >= cos_max ? UniformConePdf(cos_max) : 0.0f; },
      Options(4)));
}

// The visible-normal distribution D_wo(wm) for several views and roughnesses,
// isotropic, anisotropic and rotated.
TEST(SamplingTest, GgxVisibleNormalsChi2) {
  struct Case {
    float ax, ay, rotation, theta_o;
  };
  const Case cases[] = {{0.5f, 0.5f, 0.0f, 0.3f},  {0.2f, 0.2f, 0.0f, 1.2f},
                        {0.8f, 0.2f, 0.0f, 0.8f},  {0.6f, 0.15f, 0.3f, 1.0f},
                        {1.0f, 1.0f, 0.0f, 1.45f}, {0.3f, 0.9f, 0.1f, 0.0f}};
  uint64_t seed = 10;
  for (const Case& c : cases) {
    GgxDistribution ggx(c.ax, c.ay);
    ggx.SetRotation(c.rotation);
    const Vec3f wo(std::sin(c.theta_o), 0.0f, std::cos(c.theta_o));
    ExpectPasses(Chi2GoodnessOfFit(
        [&](const Vec2f& u, float, Vec3f* w) {
          *w = ggx.SampleVisibleNormal(wo, u);
          return true;
        },
        [&](const Vec3f& wm) { return ggx.VisibleNormalPdf(wo, wm); }, Options(seed++)));
  }
}

// The reflected-direction pdf (D_wo / 4|wo·wm|) including the part that
// falls below the horizon (counted as failed samples).
TEST(SamplingTest, GgxReflectionChi2) {
  GgxDistribution ggx(0.7f, 0.35f);
  ggx.SetRotation(0.2f);
  const Vec3f wo(std::sin(1.1f), 0.0f, std::cos(1.1f));
  ExpectPasses(Chi2GoodnessOfFit(
      [&](const Vec2f& u, float, Vec3f* w) {
        *w = Reflect(wo, ggx.SampleVisibleNormal(wo, u));
        return w->z() > 0.0f;
      },
      [&](const Vec3f& wi) { return wi.z() > 0.0f ? ggx.ReflectionPdf(wo, wi) : 0.0f; },
      Options(20)));
}

// Guards the helper itself: a sampler whose claimed pdf is slightly wrong
// (cosine samples, pdf of cos^1.1) must be rejected.
TEST(SamplingTest, Chi2RejectsAWrongPdf) {
  Chi2Options o = Options(30);
  const Chi2Result r = Chi2GoodnessOfFit(
      [](const Vec2f& u, float, Vec3f* w) {
        *w = SampleCosineHemisphere(u);
        return true;
      },
      // ∫ cos^1.1 dω = 2π / 2.1: normalised, but the wrong shape.
      [](const Vec3f& w) { return w.z() > 0 ? std::pow(w.z(), 1.1f) * 2.1f / (2.0f * kPi) : 0.0f; },
      o);
  EXPECT_FALSE(r.passed) << r.message;
  EXPECT_LT(r.p_value, 1e-6);
}

TEST(SamplingTest, Chi2PValueMatchesKnownQuantiles) {
  // χ²(10) has its 95% quantile at 18.307 and median 9.342.
  EXPECT_NEAR(Chi2PValue(18.307, 10), 0.05, 1e-4);
  EXPECT_NEAR(Chi2PValue(9.342, 10), 0.5, 1e-3);
  EXPECT_NEAR(Chi2PValue(2.0, 2), std::exp(-1.0), 1e-9);
}

TEST(SamplingTest, GgxDistributionIsNormalisedAndG1MatchesVisibleArea) {
  // ∫ D(wm) cosθm dωm = 1 and ∫ D_wo(wm) dωm = 1 (by midpoint rule).
  for (const auto& [ax, ay] : {std::pair{0.3f, 0.3f}, std::pair{0.8f, 0.25f}}) {
    GgxDistribution ggx(ax, ay);
    const Vec3f wo(std::sin(0.9f), 0.0f, std::cos(0.9f));
    const int n = 800;
    double proj = 0.0, vis = 0.0;
    for (int i = 0; i < n; ++i) {
      const double theta = (i + 0.5) / n * (kPi / 2);
      for (int j = 0; j < n; ++j) {
        const double phi = (j + 0.5) / n * 2 * kPi;
        const Vec3f wm =
            SphericalDirection(static_cast<float>(std::sin(theta)),
                               static_cast<float>(std::cos(theta)), static_cast<float>(phi));
        const double dw = std::sin(theta) * (kPi / 2 / n) * (2 * kPi / n);
        proj += ggx.D(wm) * wm.z() * dw;
        vis += ggx.VisibleNormalPdf(wo, wm) * dw;
      }
    }
    EXPECT_NEAR(proj, 1.0, 5e-3);
    EXPECT_NEAR(vis, 1.0, 5e-3);
  }
}

TEST(SamplingTest, StratifiedSamplesHaveOnePerCell) {
  Rng rng(7, 0, Stream::kUser);
  const std::vector<Vec2f> s = StratifiedSamples2D(4, 3, &rng);
  ASSERT_EQ(s.size(), 12u);
  for (int i = 0; i < 12; ++i) {
    EXPECT_EQ(static_cast<int>(s[static_cast<size_t>(i)].x() * 4), i % 4);
    EXPECT_EQ(static_cast<int>(s[static_cast<size_t>(i)].y() * 3), i / 4);
  }
  const std::vector<Vec2f> c = StratifiedSamples2D(2, 2, nullptr);
  EXPECT_FLOAT_EQ(c[3].x(), 0.75f);
  EXPECT_FLOAT_EQ(c[3].y(), 0.75f);
}

TEST(SamplingTest, SampleDiscreteFollowsWeights) {
  const float w[4] = {1.0f, 0.0f, 3.0f, 0.0f};
  float remapped = -1.0f;
  EXPECT_EQ(SampleDiscrete(w, 4, 0.1f, &remapped), 0);
  EXPECT_NEAR(remapped, 0.4f, 1e-6f);
  EXPECT_EQ(SampleDiscrete(w, 4, 0.25f, &remapped), 2);
  EXPECT_NEAR(remapped, 0.0f, 1e-6f);
  EXPECT_EQ(SampleDiscrete(w, 4, kOneMinusEpsilon, nullptr), 2);
}

TEST(SamplingTest, FrameIsOrthonormalAndRoundTrips) {
  Rng rng(3, 0, Stream::kUser);
  for (int i = 0; i < 1000; ++i) {
    const Vec3f n = SampleUniformSphere(Vec2f(rng.UniformF(), rng.UniformF()));
    const Frame f = Frame::FromZ(n);
    EXPECT_NEAR(f.x.dot(f.y), 0.0f, 1e-5f);
    EXPECT_NEAR(f.x.dot(f.z), 0.0f, 1e-5f);
    EXPECT_NEAR(f.y.dot(f.z), 0.0f, 1e-5f);
    EXPECT_NEAR(f.x.cross(f.y).dot(f.z), 1.0f, 1e-5f);  // right-handed
    const Vec3f v(0.3f, -0.5f, 0.8f);
    EXPECT_NEAR((f.FromLocal(f.ToLocal(v)) - v).norm(), 0.0f, 1e-5f);
    EXPECT_NEAR(f.ToLocal(n).z(), 1.0f, 1e-5f);
  }
  const Frame g = Frame::FromXZ(Vec3f(1, 0, 1), Vec3f(0, 0, 1));
  EXPECT_NEAR((g.x - Vec3f(1, 0, 0)).norm(), 0.0f, 1e-6f);
  EXPECT_NEAR((g.y - Vec3f(0, 1, 0)).norm(), 0.0f, 1e-6f);
}

}  // namespace
}  // namespace flawforge::render
