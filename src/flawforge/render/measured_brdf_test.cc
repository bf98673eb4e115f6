#include "flawforge/render/measured_brdf.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <fstream>
#include <map>
#include <memory>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "flawforge/geometry/parts.h"
#include "flawforge/recipe/dict.h"
#include "flawforge/render/bsdf.h"
#include "flawforge/render/bsdf_testing.h"
#include "flawforge/render/chi2_test_util.h"
#include "flawforge/render/integrator.h"
#include "flawforge/render/material_io.h"
#include "flawforge/render/render_testing.h"
#include "flawforge/testing/test_util.h"
#include "flawforge/util/error.h"
#include "flawforge/util/file.h"
#include "flawforge/util/rng.h"
#include "flawforge/util/thread_pool.h"

namespace flawforge::render {
namespace {

using flawforge::testing::ScratchDir;

// A table sampled from an analytic BSDF at the cell positions; cells whose
// directions fall below the horizon stay invalid, as in MERL's files.
std::shared_ptr<MeasuredBrdf> Tabulate(const Bsdf& b, int nh, int nd, int np) {
  auto t = std::make_shared<MeasuredBrdf>(nh, nd, np);
  for (int ih = 0; ih < nh; ++ih) {
    for (int id = 0; id < nd; ++id) {
      for (int ip = 0; ip < np; ++ip) {
        Vec3f wo, wi;
        FromHalfDiff(t->CellCoords(ih, id, ip), &wo, &wi);
        if (wo.z() <= 0.0f || wi.z() <= 0.0f) continue;
        t->SetCell(ih, id, ip, b.Eval(wo, wi));
      }
    }
  }
  t->BuildSampler();
  return t;
}

Bsdf LambertOf(const Rgb& albedo) { return Bsdf(LambertBsdf{albedo}); }

Bsdf GgxConductor(float roughness) {
  ConductorBsdf c;
  c.ggx = GgxFromRoughness(roughness, 0.0f);
  c.f0 = Rgb(0.9f, 0.7f, 0.5f);
  return Bsdf(c);
}

// The MERL-size GGX tables, built once for the suite.
const MeasuredBrdf& GgxTable(float roughness) {
  static std::map<float, std::shared_ptr<MeasuredBrdf>> tables;
  auto& t = tables[roughness];
  if (!t) t = Tabulate(GgxConductor(roughness), 90, 90, 180);
  return *t;
}

// Random direction pairs above the horizon with cosθ ≥ min_cos.
std::vector<std::pair<Vec3f, Vec3f>> RandomPairs(int n, float min_cos, uint64_t seed) {
  Rng rng(seed, 0, Stream::kUser);
  std::vector<std::pair<Vec3f, Vec3f>> out;
  while (static_cast<int>(out.size()) < n) {
    const Vec3f wo = SampleUniformHemisphere(Vec2f(rng.UniformF(), rng.UniformF()));
    const Vec3f wi = SampleUniformHemisphere(Vec2f(rng.UniformF(), rng.UniformF()));
    if (wo.z() >= min_cos && wi.z() >= min_cos) out.emplace_back(wo, wi);
  }
  return out;
}

// Relative errors of the table's lookups against the model, pooled over
// channels, at `pairs`; returns the median and the mean.
void LookupErrors(const MeasuredBrdf& t, const Bsdf& model,
                  const std::vector<std::pair<Vec3f, Vec3f>>& pairs, double* median, double* mean) {
  std::vector<double> err;
  for (const auto& [wo, wi] : pairs) {
    const Rgb f = model.Eval(wo, wi), g = t.Lookup(wo, wi);
    // Relative to the value, floored at 2% of the lobe's peak scale.
    const double scale =
        std::max(f.maxCoeff(), 0.02f * t.Lookup(Vec3f::UnitZ(), Vec3f::UnitZ()).maxCoeff());
    err.push_back(static_cast<double>((f - g).abs().maxCoeff()) / scale);
  }
  std::sort(err.begin(), err.end());
  *median = err[err.size() / 2];
  double s = 0.0;
  for (double e : err) s += e;
  *mean = s / static_cast<double>(err.size());
}

// ---------------------------------------------------------- coordinates ----

TEST(MeasuredBrdfTest, HalfDiffRoundTripAndReciprocity) {
  Rng rng(3, 0, Stream::kUser);
  for (int i = 0; i < 2000; ++i) {
    HalfDiffCoords c;
    c.theta_h = rng.UniformF() * 0.5f * kPi;
    c.theta_d = rng.UniformF() * 0.5f * kPi;
    c.phi_d = rng.UniformF() * 2.0f * kPi;
    Vec3f wo, wi;
    FromHalfDiff(c, &wo, &wi);
    EXPECT_NEAR(wo.norm(), 1.0f, 1e-5f);
    EXPECT_NEAR(wi.norm(), 1.0f, 1e-5f);
    const HalfDiffCoords back = ToHalfDiff(wo, wi);
    EXPECT_NEAR(back.theta_h, c.theta_h, 2e-3f);
    EXPECT_NEAR(back.theta_d, c.theta_d, 2e-3f);
    if (c.theta_d > 0.01f) {
      const float dphi = std::remainder(back.phi_d - c.phi_d, 2.0f * kPi);
      EXPECT_NEAR(dphi, 0.0f, 2e-3f / std::sin(c.theta_d)) << c.theta_d;
    }
    // Swapping wi and wo turns φd by π and keeps θh, θd.
    const HalfDiffCoords swapped = ToHalfDiff(wi, wo);
    EXPECT_NEAR(swapped.theta_h, back.theta_h, 1e-4f);
    EXPECT_NEAR(swapped.theta_d, back.theta_d, 1e-4f);
    if (c.theta_d > 0.01f) {
      EXPECT_NEAR(std::remainder(swapped.phi_d - back.phi_d - kPi, 2.0f * kPi), 0.0f,
                  2e-3f / std::sin(c.theta_d));
    }
  }
  // A global rotation about the normal leaves the coordinates unchanged (isotropy).
  const Vec3f wo = Direction(0.7f, 0.3f), wi = Direction(0.4f, 2.5f);
  const Eigen::AngleAxisf rot(1.1f, Vec3f::UnitZ());
  const HalfDiffCoords a = ToHalfDiff(wo, wi), b = ToHalfDiff(rot * wo, rot * wi);
  EXPECT_NEAR(a.theta_h, b.theta_h, 1e-5f);
  EXPECT_NEAR(a.theta_d, b.theta_d, 1e-5f);
  EXPECT_NEAR(std::remainder(a.phi_d - b.phi_d, 2.0f * kPi), 0.0f, 1e-4f);
}

TEST(MeasuredBrdfTest, IndexMappingMatchesMerlAndRoundTrips) {
  const MeasuredBrdf t(90, 90, 180);
  for (int ih = 0; ih < 90; ih += 7) {
    for (int id = 0; id < 90; id += 11) {
      for (int ip = 0; ip < 180; ip += 13) {
        const HalfDiffCoords c = t.CellCoords(ih, id, ip);
        // MERL's BRDFRead.cpp: θh index = floor(sqrt(θh/90° · 90) · sqrt(90)).
        const double th_deg = c.theta_h / (0.5 * kPiD) * 90.0;
        EXPECT_NEAR(std::sqrt(th_deg * 90.0), ih, 1e-3);
        EXPECT_NEAR(c.theta_d / (0.5 * kPiD) * 90.0, id, 1e-3);
        EXPECT_NEAR(c.phi_d / kPiD * 180.0, ip, 1e-3);
        const Vec3f x = t.ContinuousIndex(c);
        EXPECT_NEAR(x.x(), ih, 1e-3f);
        EXPECT_NEAR(x.y(), id, 1e-3f);
        EXPECT_NEAR(x.z(), ip, 1e-3f);
      }
    }
  }
  // φd and φd + π share a cell (reciprocity halves the range).
  HalfDiffCoords c{0.3f, 0.6f, 0.4f};
  const Vec3f a = t.ContinuousIndex(c);
  c.phi_d += kPi;
  EXPECT_NEAR((t.ContinuousIndex(c) - a).norm(), 0.0f, 1e-3f);
  // A continuous index maps back to itself.
  const Vec3f x(12.3f, 45.6f, 78.9f);
  EXPECT_NEAR((t.ContinuousIndex(t.CoordsAt(x)) - x).norm(), 0.0f, 1e-3f);
}

// ---------------------------------------------------------------- MERL I/O ----

TEST(MeasuredBrdfTest, MerlLambertRoundTripIsExact) {
  ScratchDir dir;
  const Rgb albedo(0.5f, 0.3f, 0.8f);
  const auto t = Tabulate(LambertOf(albedo), 90, 90, 180);
  const std::string path = (dir / "lambert.binary").string();
  t->WriteMerl(path);
  const std::string bytes = ReadFile(path);
  ASSERT_EQ(bytes.size(), 12u + 90u * 90u * 180u * 3u * 8u);
  int32_t dims[3];
  std::memcpy(dims, bytes.data(), sizeof(dims));
  EXPECT_EQ(dims[0], 90);
  EXPECT_EQ(dims[1], 90);
  EXPECT_EQ(dims[2], 180);
  // Cell (0, 0, 0) is normal incidence; the blue block starts at 2n doubles.
  const size_t n = 90u * 90u * 180u;
  double red, blue;
  std::memcpy(&red, bytes.data() + 12, 8);
  std::memcpy(&blue, bytes.data() + 12 + 2 * n * 8, 8);
  EXPECT_NEAR(red * MeasuredBrdf::kScaleR, albedo[0] * kInvPi, 1e-6);
  EXPECT_NEAR(blue * MeasuredBrdf::kScaleB, albedo[2] * kInvPi, 1e-6);

  const auto back = MeasuredBrdf::ReadMerl(path);
  EXPECT_EQ(back->n_theta_h(), 90);
  for (const auto& [wo, wi] : RandomPairs(500, 0.02f, 11)) {
    const Rgb f = back->Lookup(wo, wi);
    EXPECT_NEAR(f[0], albedo[0] * kInvPi, 1e-5f);
    EXPECT_NEAR(f[1], albedo[1] * kInvPi, 1e-5f);
    EXPECT_NEAR(f[2], albedo[2] * kInvPi, 1e-5f);
    EXPECT_TRUE((back->Lookup(Vec3f(wo.x(), wo.y(), -wo.z()), wi) == 0.0f).all());
  }
}

TEST(MeasuredBrdfTest, MerlGgxLookupsFollowTheModel) {
  ScratchDir dir;
  const Bsdf model = GgxConductor(0.5f);
  const std::string path = (dir / "ggx.binary").string();
  GgxTable(0.5f).WriteMerl(path);
  const auto t = MeasuredBrdf::ReadMerl(path);
  double median = 0, mean = 0;
  LookupErrors(*t, model, RandomPairs(4000, 0.15f, 12), &median, &mean);
  std::printf("  GGX r=0.5 90x90x180: median relative error %.4f, mean %.4f\n", median, mean);
  RecordProperty("ggx_median_rel_error", std::to_string(median));
  EXPECT_LT(median, 0.01);
  EXPECT_LT(mean, 0.03);
  // Reciprocal and zero below the horizon.
  for (const auto& [wo, wi] : RandomPairs(200, 0.0f, 13)) {
    const Rgb f = t->Lookup(wo, wi), g = t->Lookup(wi, wo);
    EXPECT_TRUE(((f - g).abs() <= 1e-5f * f.maxCoeff() + 1e-7f).all());
  }
  // A small table of other dims reads back cell for cell.
  const auto small = Tabulate(model, 8, 6, 10);
  const std::string small_path = (dir / "small.binary").string();
  small->WriteMerl(small_path);
  const auto small_back = MeasuredBrdf::ReadMerl(small_path);
  ASSERT_EQ(small_back->n_theta_d(), 6);
  ASSERT_EQ(small_back->n_phi_d(), 10);
  for (int ih = 0; ih < 8; ++ih) {
    for (int id = 0; id < 6; ++id) {
      for (int ip = 0; ip < 10; ++ip) {
        EXPECT_EQ(small->CellValid(ih, id, ip), small_back->CellValid(ih, id, ip));
        if (!small->CellValid(ih, id, ip)) continue;
        EXPECT_TRUE(((small->Cell(ih, id, ip) - small_back->Cell(ih, id, ip)).abs() <=
                     1e-6f * small->Cell(ih, id, ip).maxCoeff())
                        .all());
      }
    }
  }
}

void WriteBytes(const std::string& path, const std::string& bytes) {
  std::ofstream(path, std::ios::binary)
      .write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
}

// Expects a flawforge::Error whose location names `where` and whose text holds `what`.
template <typename Fn>
void ExpectError(Fn&& fn, const std::string& where, const std::string& what) {
  try {
    fn();
    ADD_FAILURE() << "no error; expected '" << what << "' at " << where;
  } catch (const Error& e) {
    EXPECT_NE(e.where().find(where), std::string::npos) << e.Format();
    EXPECT_NE(std::string(e.what()).find(what), std::string::npos) << e.Format();
  }
}

TEST(MeasuredBrdfTest, BadMerlFilesAreErrorsNamingThePath) {
  ScratchDir dir;
  const auto t = Tabulate(LambertOf(Rgb::Constant(0.5f)), 4, 4, 8);
  const std::string good = (dir / "good.binary").string();
  t->WriteMerl(good);
  const std::string bytes = ReadFile(good);

  const std::string missing = (dir / "missing.binary").string();
  ExpectError([&] { MeasuredBrdf::ReadMerl(missing); }, missing, "could not open");

  const std::string truncated = (dir / "truncated.binary").string();
  WriteBytes(truncated, bytes.substr(0, bytes.size() - 9));
  ExpectError([&] { MeasuredBrdf::ReadMerl(truncated); }, truncated, "truncated");

  const std::string header_only = (dir / "header.binary").string();
  WriteBytes(header_only, bytes.substr(0, 7));
  ExpectError([&] { MeasuredBrdf::ReadMerl(header_only); }, header_only, "too short");

  const std::string trailing = (dir / "trailing.binary").string();
  WriteBytes(trailing, bytes + "xxxxxxxx");
  ExpectError([&] { MeasuredBrdf::ReadMerl(trailing); }, trailing, "trailing");

  // Header dims that do not match the data size (the MERL 90 90 180 header
  // on a small table).
  std::string wrong = bytes;
  const int32_t merl_dims[3] = {90, 90, 180};
  std::memcpy(wrong.data(), merl_dims, sizeof(merl_dims));
  const std::string wrong_size = (dir / "wrong.binary").string();
  WriteBytes(wrong_size, wrong);
  ExpectError([&] { MeasuredBrdf::ReadMerl(wrong_size); }, wrong_size, "needs");

  const std::string garbage = (dir / "garbage.binary").string();
  WriteBytes(garbage, "this is not a BRDF, just some text that is long enough\n");
  ExpectError([&] { MeasuredBrdf::ReadMerl(garbage); }, garbage, "bad dimension");

  std::string nan = bytes;
  const double q = std::nan("");
  std::memcpy(nan.data() + 12 + 5 * 8, &q, 8);
  const std::string nan_path = (dir / "nan.binary").string();
  WriteBytes(nan_path, nan);
  ExpectError([&] { MeasuredBrdf::ReadMerl(nan_path); }, nan_path, "non-finite");

  const std::string invalid = (dir / "invalid.binary").string();
  MeasuredBrdf(4, 4, 8).WriteMerl(invalid);  // every cell invalid
  ExpectError([&] { MeasuredBrdf::ReadMerl(invalid); }, invalid, "no valid");

  const std::string other = (dir / "table.exr").string();
  ExpectError([&] { MeasuredBrdf::Load(other); }, other, "unknown");
  ExpectError([&] { ReadBrdfMeasurements(other); }, other, "unknown");
}

// ----------------------------------------------------------------- CSV ----

void WriteText(const std::string& path, const std::string& text) { WriteBytes(path, text); }

TEST(MeasuredBrdfTest, BadCsvIsAnErrorWithPathAndLine) {
  ScratchDir dir;
  const std::string p = (dir / "m.csv").string();
  const std::string header = "theta_i,phi_i,theta_o,phi_o,value\n";
  WriteText(p, header + "10,0,20,180,0.3\n10,0,abc,180,0.3\n");
  ExpectError([&] { ReadBrdfCsv(p); }, p + ":3", "not a number");
  WriteText(p, header + "10,0,20,180,0.3\n10,0,20,180\n");
  ExpectError([&] { ReadBrdfCsv(p); }, p + ":3", "columns");
  WriteText(p, "# comment\n10,0,20,180,0.3\n10,0,20,180,0.3,0.2,0.1\n");
  ExpectError([&] { ReadBrdfCsv(p); }, p + ":3", "columns");
  WriteText(p, header + "95,0,20,180,0.3\n");
  ExpectError([&] { ReadBrdfCsv(p); }, p + ":2", "theta_i");
  WriteText(p, header + "10,0,20,180,-0.3\n");
  ExpectError([&] { ReadBrdfCsv(p); }, p + ":2", "negative");
  WriteText(p, header + "10,0,20,180,nan\n");
  ExpectError([&] { ReadBrdfCsv(p); }, p + ":2", "non-finite");
  WriteText(p, "10,0,20,180,0.3\nfoo,bar\n");
  ExpectError([&] { ReadBrdfCsv(p); }, p + ":2", "not a number");
  // Too few samples for a table.
  WriteText(p, header + "10,0,20,180,0.3\n30,0,20,180,0.3\n");
  ExpectError([&] { MeasuredBrdf::FromCsv(p); }, p, "too few");
  ExpectError([&] { ReadBrdfCsv((dir / "none.csv").string()); }, "none.csv", "could not open");

  // A good file: header, comments, blank lines, grey and RGB values.
  WriteText(p,
            "# a goniometer\ntheta_i, phi_i, theta_o, phi_o, r, g, b\n\n"
            "0, 0, 30, 90, 0.1, 0.2, 0.3\n 45 ,180, 60, 0, 1e-2, 0, 2\n");
  const std::vector<BrdfMeasurement> m = ReadBrdfCsv(p);
  ASSERT_EQ(m.size(), 2u);
  EXPECT_NEAR(m[0].wi.z(), 1.0f, 1e-6f);
  EXPECT_NEAR(m[0].wo.y(), 0.5f, 1e-6f);  // sin 30° along φ = 90°
  EXPECT_NEAR(m[1].wi.x(), -std::sqrt(0.5f), 1e-6f);
  EXPECT_FLOAT_EQ(m[0].value[2], 0.3f);
  EXPECT_FLOAT_EQ(m[1].value[0], 0.01f);
  const std::vector<BrdfMeasurement> via = ReadBrdfMeasurements(p);
  ASSERT_EQ(via.size(), 2u);
  EXPECT_FLOAT_EQ(via[1].value[2], 2.0f);
}

TEST(MeasuredBrdfTest, CsvResamplesToTheModel) {
  ScratchDir dir;
  // A rough conductor plus a Lambertian base: a broad lobe, as a
  // goniometer with ~20k samples resolves.
  const Bsdf ggx = GgxConductor(0.7f);
  const Bsdf diffuse = LambertOf(Rgb(0.2f, 0.25f, 0.3f));
  struct Sum {
    const Bsdf *a, *b;
    Rgb Eval(const Vec3f& wo, const Vec3f& wi) const { return a->Eval(wo, wi) + b->Eval(wo, wi); }
  } model{&ggx, &diffuse};
  std::vector<BrdfMeasurement> samples;
  for (const auto& [wo, wi] : RandomPairs(20000, 0.0f, 21)) {
    samples.push_back({wi, wo, model.Eval(wo, wi)});
  }
  const std::string p = (dir / "gonio.csv").string();
  WriteBrdfCsv(p, samples);
  const auto t = MeasuredBrdf::FromCsv(p);
  EXPECT_EQ(t->n_theta_h(), CsvResampleOptions{}.n_theta_h);
  std::vector<double> err;
  for (const auto& [wo, wi] : RandomPairs(3000, 0.15f, 22)) {
    const Rgb f = model.Eval(wo, wi), g = t->Lookup(wo, wi);
    err.push_back(static_cast<double>(((f - g).abs() / f).maxCoeff()));
    // Reciprocity-symmetric resampling.
    EXPECT_TRUE(((g - t->Lookup(wi, wo)).abs() <= 1e-4f * g.maxCoeff()).all());
  }
  std::sort(err.begin(), err.end());
  const double median = err[err.size() / 2], p90 = err[err.size() * 9 / 10];
  std::printf("  CSV (20k samples) -> 45x45x90: median relative error %.4f, 90th pct %.4f\n",
              median, p90);
  RecordProperty("csv_median_rel_error", std::to_string(median));
  EXPECT_LT(median, 0.03);
  EXPECT_LT(p90, 0.08);

  // Samples only near normal incidence: cells far from them stay invalid
  // (0), cells near them are filled.
  std::vector<BrdfMeasurement> near_normal;
  for (const BrdfMeasurement& s : samples) {
    if (s.wi.z() > 0.95f && s.wo.z() > 0.95f) near_normal.push_back(s);
  }
  ASSERT_GE(near_normal.size(), 30u);
  const auto partial = MeasuredBrdf::Resample(near_normal, {}, "near-normal");
  EXPECT_GT(partial->Lookup(Vec3f::UnitZ(), Vec3f::UnitZ()).maxCoeff(), 0.0f);
  EXPECT_TRUE((partial->Lookup(Direction(1.3f, 0.0f), Direction(1.3f, kPi)) == 0.0f).all());
}

TEST(MeasuredBrdfTest, ReadBrdfMeasurementsSpreadsMerlCells) {
  ScratchDir dir;
  const Rgb albedo(0.4f, 0.5f, 0.6f);
  const std::string path = (dir / "lambert.binary").string();
  Tabulate(LambertOf(albedo), 30, 30, 60)->WriteMerl(path);
  const std::vector<BrdfMeasurement> all = ReadBrdfMeasurements(path);
  const std::vector<BrdfMeasurement> some = ReadBrdfMeasurements(path, 1000);
  EXPECT_GT(all.size(), 20000u);
  ASSERT_EQ(some.size(), 1000u);
  std::vector<int> theta_h_bins(30, 0), theta_d_bins(30, 0);
  const MeasuredBrdf grid(30, 30, 60);
  for (const BrdfMeasurement& m : some) {
    EXPECT_GT(m.wi.z(), 0.0f);
    EXPECT_GT(m.wo.z(), 0.0f);
    EXPECT_NEAR(m.value[1], albedo[1] * kInvPi, 1e-6f);
    const Vec3f x = grid.ContinuousIndex(ToHalfDiff(m.wo, m.wi));
    ++theta_h_bins[std::clamp(static_cast<int>(std::lround(x.x())), 0, 29)];
    ++theta_d_bins[std::clamp(static_cast<int>(std::lround(x.y())), 0, 29)];
  }
  // Every θh and θd row of the table is represented.
  EXPECT_EQ(std::count(theta_h_bins.begin(), theta_h_bins.end(), 0), 0);
  EXPECT_EQ(std::count(theta_d_bins.begin(), theta_d_bins.end(), 0), 0);
}

// ------------------------------------------------------------ sampling ----

TEST(MeasuredBrdfTest, SamplerPassesChi2) {
  const auto lambert = Tabulate(LambertOf(Rgb(0.7f, 0.6f, 0.5f)), 16, 16, 32);
  struct Case {
    std::string name;
    const MeasuredBrdf* table;
  };
  const std::vector<Case> cases = {
      {"lambert", lambert.get()}, {"ggx r=0.5", &GgxTable(0.5f)}, {"ggx r=0.3", &GgxTable(0.3f)}};
  const float thetas[] = {0.05f, 0.6f, 1.2f};
  // Histogram cells aligned with the sampler's (2 × 2 of its θi × φ cells,
  // wo's azimuth on a cell edge), so that the χ² pdf integral is exact for the
  // piecewise-constant density; unaligned 9° cells underestimate a peaked
  // node's integral by ~1% and reject at 200k samples.
  const float phi_o = 11.0f * 2.0f * kPi / MeasuredBrdf::kSamplePhi;
  Chi2Options opt;
  opt.theta_bins = 2 * MeasuredBrdf::kSampleThetaI / 2;
  opt.phi_bins = MeasuredBrdf::kSamplePhi / 2;
  opt.subdivisions = 8;
  opt.num_samples = 200000;
  opt.num_tests = static_cast<int>(cases.size() * 3);
  double min_p = 1.0;
  for (const Case& c : cases) {
    const Bsdf b(MeasuredBsdf{c.table, Rgb::Constant(1.0f)});
    for (float theta : thetas) {
      const Vec3f wo = Direction(theta, phi_o);
      opt.seed++;
      const Chi2Result r = Chi2GoodnessOfFit(
          [&](const Vec2f& u, float uc, Vec3f* w) {
            const BsdfSample s = b.Sample(wo, u, uc);
            *w = s.wi;
            if (s.valid()) {
              EXPECT_EQ(s.pdf, b.Pdf(wo, s.wi));
              EXPECT_TRUE(((s.f - b.Eval(wo, s.wi)).abs() == 0.0f).all());
            }
            return s.valid();
          },
          [&](const Vec3f& wi) { return b.Pdf(wo, wi); }, opt);
      EXPECT_TRUE(r.passed) << c.name << " theta_o=" << theta << ": " << r.message;
      EXPECT_NEAR(r.pdf_integral, 1.0, 1e-3) << c.name;
      std::printf("  chi2 %-10s theta_o=%.2f: p = %.3g\n", c.name.c_str(), theta, r.p_value);
      min_p = std::min(min_p, r.p_value);
    }
  }
  std::printf("  smallest p = %.3g, reject below %.3g\n", min_p, opt.significance / opt.num_tests);
  RecordProperty("chi2_min_p", std::to_string(min_p));
}

// Mean and standard error of ∫ f cosθi dωi (green) by the BSDF's own sampling.
void Energy(const Bsdf& b, const Vec3f& wo, uint64_t seed, double* mean, double* sigma) {
  Rng rng(seed, 0, Stream::kUser);
  const int side = 64, n = side * side;
  double sum = 0.0, sum2 = 0.0;
  for (int i = 0; i < n; ++i) {
    const Vec2f u = StratifiedSample2D(i, side, side, Vec2f(rng.UniformF(), rng.UniformF()));
    const BsdfSample s = b.Sample(wo, u, rng.UniformF());
    const double v = s.valid() ? static_cast<double>(s.f[1] * s.wi.z() / s.pdf) : 0.0;
    sum += v;
    sum2 += v * v;
  }
  *mean = sum / n;
  *sigma = std::sqrt(std::max(0.0, sum2 / n - *mean * *mean) / n);
}

TEST(MeasuredBrdfTest, WhiteFurnaceAtMostOneAndMatchesTheModel) {
  const auto white = Tabulate(LambertOf(Rgb::Constant(1.0f)), 16, 16, 32);
  const Bsdf white_bsdf(MeasuredBsdf{white.get(), Rgb::Constant(1.0f)});
  const Bsdf ggx_bsdf(MeasuredBsdf{&GgxTable(0.5f), Rgb::Constant(1.0f)});
  // The analytic model's energy by its own sampler, the reference.
  const Bsdf model = GgxConductor(0.5f);
  uint64_t seed = 40;
  for (float theta_deg : {0.0f, 30.0f, 60.0f, 80.0f}) {
    const Vec3f wo = Direction(theta_deg * kPi / 180.0f, 0.3f);
    double e = 0, s = 0;
    Energy(white_bsdf, wo, seed++, &e, &s);
    EXPECT_LE(e, 1.0 + 4.0 * s + 1e-3) << theta_deg;
    EXPECT_NEAR(e, 1.0, 4.0 * s + 0.01) << theta_deg;
    double g = 0, gs = 0, ref = 0, ref_s = 0;
    Energy(ggx_bsdf, wo, seed++, &g, &gs);
    Energy(model, wo, seed++, &ref, &ref_s);
    EXPECT_LE(g, 1.0 + 4.0 * gs) << theta_deg;
    // The table loses a little near the horizon, where cells are invalid.
    EXPECT_NEAR(g, ref, 4.0 * std::hypot(gs, ref_s) + 0.02 * ref) << theta_deg;
    std::printf("  furnace theta_o=%2.0f: white %.4f ± %.4f, ggx table %.4f ± %.4f, model %.4f\n",
                theta_deg, e, s, g, gs, ref);
  }
}

// ------------------------------------------------------------- renderer ----

geometry::TriangleMesh Plate(double size) {
  geometry::PlateOptions o;
  o.width_mm = size;
  o.height_mm = size;
  o.edge_length_mm = size / 4;
  return geometry::MakePlate(o);
}

Camera Telecentric(int size_px, double fov_mm) {
  CameraOptions o;
  o.type = "orthographic";
  o.width_px = size_px;
  o.height_px = size_px;
  o.field_of_view_mm = fov_mm;
  o.position_mm = {0, 0, 50};
  return Camera(o);
}

double MeanGreen(const cv::Mat& img, const cv::Mat& mask) { return cv::mean(img, mask)[1]; }

TEST(MeasuredBrdfTest, MeasuredLambertRendersAsLambert) {
  const float albedo = 0.7f;
  Material lambert;
  lambert.type = MaterialType::kLambert;
  lambert.base_color = Rgb::Constant(albedo);
  Material measured;
  measured.type = MaterialType::kMeasured;
  measured.measured = Tabulate(LambertOf(Rgb::Constant(albedo)), 16, 16, 32);
  measured.Check();
  ThreadPool pool(2);
  IntegratorOptions o;
  o.spp = 16;

  // A sphere under a directional light (light sampling, Eval only).
  {
    Device device{DeviceOptions{.threads = 1}};
    Scene scene{device};
    scene.AddMesh(testing::Sphere(5.0f, 256, 128));
    scene.Commit();
    Light sun;
    sun.kind = LightKind::kDirectional;
    sun.direction = Vec3f(0.4f, 0.3f, 1.0f).normalized();
    sun.power = Rgb::Constant(2.0f);
    const Camera cam = Telecentric(64, 12);
    const cv::Mat a = RenderDirect(scene, cam, {sun}, lambert, o, pool).images[0];
    const cv::Mat b = RenderDirect(scene, cam, {sun}, measured, o, pool).images[0];
    cv::Mat lit;
    cv::extractChannel(a, lit, 1);
    lit = lit > 0.05f;
    const double ma = MeanGreen(a, lit), mb = MeanGreen(b, lit);
    ASSERT_GT(ma, 0.1);
    EXPECT_NEAR(mb, ma, 0.01 * ma);
    cv::Mat diff;
    cv::absdiff(a, b, diff);
    double max_diff = 0;
    cv::minMaxLoc(diff.reshape(1), nullptr, &max_diff);
    EXPECT_LT(max_diff, 0.01 * 2.0 * albedo * kInvPi);
    std::printf("  sphere: lambert %.5f, measured %.5f, max pixel difference %.2g\n", ma, mb,
                max_diff);
  }
  // A plate under a uniform dome (MIS: light and BSDF sampling): L·albedo.
  {
    Device device{DeviceOptions{.threads = 1}};
    Scene scene{device};
    scene.AddMesh(Plate(20));
    scene.Commit();
    Light dome;
    dome.kind = LightKind::kDome;
    dome.power = Rgb::Constant(1.0f);
    dome.dome_sampling = DomeSampling::kUniformSphere;
    const Camera cam = Telecentric(16, 4);
    const cv::Mat all = cv::Mat::ones(16, 16, CV_8U);
    const double ma = MeanGreen(RenderDirect(scene, cam, {dome}, lambert, o, pool).images[0], all);
    const double mb = MeanGreen(RenderDirect(scene, cam, {dome}, measured, o, pool).images[0], all);
    EXPECT_NEAR(ma, albedo, 0.01 * albedo);
    EXPECT_NEAR(mb, ma, 0.01 * ma);
    std::printf("  dome plate: lambert %.5f, measured %.5f (expected %.3f)\n", ma, mb, albedo);
  }
}

// ------------------------------------------------------------- material ----

TEST(MeasuredBrdfTest, MaterialParsesLoadsOnceAndWritesBack) {
  ScratchDir dir;
  std::filesystem::create_directories(dir / "brdfs");
  const Rgb albedo(0.6f, 0.5f, 0.4f);
  Tabulate(LambertOf(albedo), 8, 8, 16)->WriteMerl((dir / "brdfs/paint.binary").string());
  const std::string recipe = (dir / "scene.yaml").string();
  const recipe::Dict d =
      recipe::Dict::Parse("type: measured\ntable: brdfs/paint.binary\ntint: [0.5, 1, 1]\n", recipe);
  const Material m = ParseMaterial(d);
  d.ReportUnused();
  ASSERT_EQ(m.type, MaterialType::kMeasured);
  ASSERT_NE(m.measured, nullptr);
  const Material copy = m;  // copies share the table
  EXPECT_EQ(copy.measured.get(), m.measured.get());
  const Bsdf b = MakeBsdf(m);
  ASSERT_NE(std::get_if<MeasuredBsdf>(&b.variant()), nullptr);
  const Vec3f wo = Direction(0.3f, 0.0f), wi = Direction(0.5f, 2.0f);
  EXPECT_NEAR(b.Eval(wo, wi)[0], 0.5f * albedo[0] * kInvPi, 1e-5f);
  EXPECT_NEAR(b.Eval(wo, wi)[1], albedo[1] * kInvPi, 1e-5f);
  EXPECT_TRUE(b.IsReciprocal());
  // A base-colour map multiplies the tint.
  ShadingOverrides ov;
  ov.has_base_color = true;
  ov.base_color = Rgb(1.0f, 0.5f, 1.0f);
  EXPECT_NEAR(MakeBsdf(m, &ov).Eval(wo, wi)[1], 0.5f * albedo[1] * kInvPi, 1e-5f);
  // Params: the tint, pointing into the material.
  Material fit = m;
  const std::vector<MaterialParam> params = fit.Params();
  ASSERT_EQ(params.size(), 1u);
  EXPECT_EQ(params[0].name, "tint");
  EXPECT_EQ(params[0].value, fit.measured_tint.data());
  EXPECT_EQ(params[0].size, 3);

  // A material file in another folder names the table relative to itself.
  const std::string out = (dir / "fitted/material.yaml").string();
  WriteMaterialFile(out, m, {}, "test");
  const std::string text = ReadFile(out);
  EXPECT_NE(text.find("../brdfs/paint.binary"), std::string::npos) << text;
  const MaterialFile back = LoadMaterialFile(out);
  ASSERT_EQ(back.material.type, MaterialType::kMeasured);
  EXPECT_FLOAT_EQ(back.material.measured_tint[0], 0.5f);
  EXPECT_NEAR(MakeBsdf(back.material).Eval(wo, wi)[2], albedo[2] * kInvPi, 1e-5f);
  EXPECT_NE(text.find("table: "), std::string::npos) << text;
  EXPECT_EQ(text.find("file: "), std::string::npos) << text;
  const recipe::Dict section =
      recipe::Dict::Parse("type: measured\ntable: brdfs/paint.binary\n", recipe);
  EXPECT_EQ(ParseMaterialSection(section).material.type, MaterialType::kMeasured);
  // The table key was once `file:`, which now only ever includes a material
  // file: a measured material with it says to use `table:`, from a recipe's
  // section and from a material file alike.
  const recipe::Dict old_key =
      recipe::Dict::Parse("type: measured\nfile: brdfs/paint.binary\n", recipe);
  ExpectError([&] { ParseMaterial(old_key); }, "scene.yaml:2", "'table:', not 'file:'");
  ExpectError([&] { ParseMaterialSection(old_key); }, "scene.yaml:2", "'table:', not 'file:'");
  const std::string old_file = (dir / "old.yaml").string();
  WriteFileAtomic(old_file, "version: 1\nmaterial: {type: measured, file: brdfs/paint.binary}\n");
  ExpectError([&] { LoadMaterialFile(old_file); }, "old.yaml:2", "'table:', not 'file:'");

  // Errors: a missing table names the recipe line and the path; a bad tint.
  const recipe::Dict missing = recipe::Dict::Parse("type: measured\ntable: nope.binary\n", recipe);
  ExpectError([&] { ParseMaterial(missing); }, "scene.yaml:2", "could not open");
  ExpectError([&] { ParseMaterial(missing); }, "nope.binary", "could not open");
  const recipe::Dict no_file = recipe::Dict::Parse("type: measured\n", recipe);
  ExpectError([&] { ParseMaterial(no_file); }, "scene.yaml", "required");
  const recipe::Dict bad_tint =
      recipe::Dict::Parse("type: measured\ntable: brdfs/paint.binary\ntint: [3, 1, 1]\n", recipe);
  ExpectError([&] { ParseMaterial(bad_tint); }, "scene.yaml:3", "tint");
}

// A measured material built in code without its table is an error wherever
// it would be used, not a null dereference at the first Eval.
TEST(MeasuredBrdfTest, MaterialWithoutTableIsAnError) {
  Material m;
  m.type = MaterialType::kMeasured;
  ExpectError([&] { m.Check(); }, "table", "no BRDF table");
  ExpectError([&] { MakeBsdf(m); }, "table", "no BRDF table");
  ShadingOverrides ov;
  ov.has_base_color = true;
  ExpectError([&] { MakeBsdf(m, &ov); }, "table", "no BRDF table");
  m.measured_file = "brdfs/paint.binary";  // named, but never loaded
  ExpectError([&] { MakeBsdf(m); }, "brdfs/paint.binary", "no BRDF table");
  try {
    m.Check();
  } catch (const Error& e) {
    EXPECT_EQ(e.field(), "table");
  }
  // The renderer makes its Bsdf before any worker runs, so it throws too.
  Device device{DeviceOptions{.threads = 1}};
  Scene scene{device};
  scene.AddMesh(Plate(20));
  scene.Commit();
  Light sun;
  sun.kind = LightKind::kDirectional;
  sun.direction = Vec3f(0.0f, 0.0f, 1.0f);
  ThreadPool pool(2);
  ExpectError([&] { RenderDirect(scene, Telecentric(8, 4), {sun}, m, IntegratorOptions{}, pool); },
              "brdfs/paint.binary", "no BRDF table");
  // With a table it renders.
  m.measured = Tabulate(LambertOf(Rgb::Constant(0.5f)), 4, 4, 8);
  EXPECT_NO_THROW(m.Check());
  EXPECT_NO_THROW(MakeBsdf(m));
}

}  // namespace
}  // namespace flawforge::render
