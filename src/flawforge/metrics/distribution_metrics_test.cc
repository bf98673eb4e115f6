#include <gtest/gtest.h>

#include <cmath>

#include "flawforge/metrics/distribution.h"
#include "flawforge/util/error.h"
#include "flawforge/util/rng.h"
#include "flawforge/util/thread_pool.h"

namespace flawforge::metrics {
namespace {

FeatureMatrix Gaussian(int n, int d, double shift, double scale, uint64_t seed) {
  Rng rng(seed, 0, Stream::kUser);
  FeatureMatrix m(n, d);
  for (int i = 0; i < n; ++i) {
    for (int j = 0; j < d; ++j) m(i, j) = shift + scale * rng.Normal();
  }
  return m;
}

TEST(Fid, OneDimensionByHand) {
  // a = {-1, 1}: mean 0, unbiased variance 2; b = {2, 4}: mean 3, variance 2.
  // FID = 3^2 + 2 + 2 - 2 sqrt(2 * 2) = 9.
  FeatureMatrix a(2, 1), b(2, 1);
  a << -1, 1;
  b << 2, 4;
  EXPECT_NEAR(Fid(a, b), 9.0, 1e-12);
  EXPECT_NEAR(Fid(a, a), 0.0, 1e-12);
}

TEST(Fid, CommutingCovariancesByHand) {
  // a = {(±1, 0), (0, ±1)}: mean 0, covariance (2/3) I. b = 2 a + (1, 2):
  // covariance (8/3) I. FID = |(1, 2)|^2 + 2 (sqrt(2/3) - sqrt(8/3))^2 = 5 + 4/3.
  FeatureMatrix a(4, 2);
  a << 1, 0, -1, 0, 0, 1, 0, -1;
  FeatureMatrix b = 2.0 * a;
  b.col(0).array() += 1.0;
  b.col(1).array() += 2.0;
  EXPECT_NEAR(Fid(a, b), 5.0 + 4.0 / 3.0, 1e-10);
}

TEST(Fid, NonCommutingTwoByTwoClosedForm) {
  // For 2 x 2 PSD M, tr sqrt(M) = sqrt(tr M + 2 sqrt(det M)); with
  // M = S_a^1/2 S_b S_a^1/2: tr M = tr(S_a S_b), det M = det S_a det S_b.
  FeatureMatrix a = Gaussian(50, 2, 0.0, 1.0, 1), b = Gaussian(60, 2, 0.5, 2.0, 2);
  b.col(1) += 0.7 * b.col(0);  // correlated: S_b does not commute with S_a
  auto cov = [](const FeatureMatrix& x) {
    const Eigen::MatrixXd c = x.rowwise() - x.colwise().mean();
    return Eigen::MatrixXd((c.transpose() * c) / static_cast<double>(x.rows() - 1));
  };
  const Eigen::MatrixXd sa = cov(a), sb = cov(b);
  const double tr_sqrt =
      std::sqrt((sa * sb).trace() + 2.0 * std::sqrt(sa.determinant() * sb.determinant()));
  const double expected = (a.colwise().mean() - b.colwise().mean()).squaredNorm() + sa.trace() +
                          sb.trace() - 2.0 * tr_sqrt;
  EXPECT_NEAR(Fid(a, b), expected, 1e-9);
  EXPECT_GT(expected, 1.0);
}

TEST(Fid, BadInput) {
  EXPECT_THROW(Fid(FeatureMatrix(3, 2), FeatureMatrix(3, 3)), Error);
  EXPECT_THROW(Fid(FeatureMatrix::Zero(1, 2), FeatureMatrix::Zero(3, 2)), Error);
  FeatureMatrix nan = FeatureMatrix::Zero(3, 2);
  nan(1, 1) = std::nan("");
  EXPECT_THROW(Fid(nan, nan), Error);
}

TEST(Kid, TinyCaseByHand) {
  // d = 1, k(x, y) = (x y + 1)^3; a = {0, 1}, b = {1, 2}, one subset of both rows:
  // xx: 2 k(0,1) / 2 = 1; yy: 2 k(1,2) / 2 = 27;
  // xy: (k(0,1) + k(0,2) + k(1,1) + k(1,2)) / 4 = (1 + 1 + 8 + 27) / 4 = 9.25.
  // MMD^2 = 1 + 27 - 2 * 9.25 = 9.5.
  FeatureMatrix a(2, 1), b(2, 1);
  a << 0, 1;
  b << 1, 2;
  KidOptions o;
  o.subsets = 3;
  const KidResult r = Kid(a, b, o);
  EXPECT_NEAR(r.mean, 9.5, 1e-12);
  EXPECT_NEAR(r.std, 0.0, 1e-12);
  EXPECT_EQ(r.subset_size, 2);
}

TEST(Kid, SameDistributionNearZeroShiftedNot) {
  const FeatureMatrix a = Gaussian(300, 8, 0.0, 1.0, 1), b = Gaussian(300, 8, 0.0, 1.0, 2);
  const FeatureMatrix c = Gaussian(300, 8, 1.0, 1.0, 3);
  KidOptions o;
  o.subsets = 20;
  o.subset_size = 100;
  ThreadPool pool(3);
  const KidResult same = Kid(a, b, o, &pool), shifted = Kid(a, c, o, &pool);
  EXPECT_LT(std::abs(same.mean), 0.05);
  EXPECT_GT(shifted.mean, 0.5);
  EXPECT_GT(shifted.std, 0.0);
  // Same subsets with or without threads.
  EXPECT_EQ(Kid(a, c, o).mean, shifted.mean);
  o.subsets = 0;
  EXPECT_THROW(Kid(a, b, o), Error);
}

TEST(InceptionScoreTest, ByHand) {
  // Two confident, different predictions: p(y) = (1/2, 1/2), KL = log 2 each: IS = 2.
  Eigen::MatrixXd p(2, 2);
  p << 1, 0, 0, 1;
  EXPECT_NEAR(ComputeInceptionScore(p, 1).mean, 2.0, 1e-12);
  // Identical predictions: KL 0, IS = 1.
  Eigen::MatrixXd q(4, 3);
  q.rowwise() = Eigen::RowVector3d(0.2, 0.3, 0.5);
  const InceptionScore is = ComputeInceptionScore(q, 2);
  EXPECT_NEAR(is.mean, 1.0, 1e-12);
  EXPECT_NEAR(is.std, 0.0, 1e-12);
  EXPECT_EQ(is.splits, 2);
  EXPECT_THROW(ComputeInceptionScore(q, 5), Error);
  q(0, 0) = 3.0;  // logits, not probabilities
  EXPECT_THROW(ComputeInceptionScore(q, 1), Error);
}

TEST(PrecisionRecallTest, ByHand) {
  // Real {0, 1, 2, 3}, k = 1: every radius 1. Fake {0.5, 10}: 0.5 is inside, 10 is
  // not: precision 1/2. Fake radii (k = 1): 9.5 each; every real point is within
  // 9.5 of 0.5: recall 1.
  FeatureMatrix real(4, 1), fake(2, 1);
  real << 0, 1, 2, 3;
  fake << 0.5, 10;
  const PrecisionRecall pr = ImprovedPrecisionRecall(real, fake, 1);
  EXPECT_DOUBLE_EQ(pr.precision, 0.5);
  EXPECT_DOUBLE_EQ(pr.recall, 1.0);
  EXPECT_THROW(ImprovedPrecisionRecall(real, fake, 3), Error);  // 2 fake rows < k + 1
}

TEST(PrecisionRecallTest, MissingModeLowersRecall) {
  // Fake covers only half of the real set's modes: precision high, recall low.
  FeatureMatrix real(400, 4), fake(200, 4);
  const FeatureMatrix g = Gaussian(600, 4, 0.0, 0.3, 7);
  for (int i = 0; i < 400; ++i) real.row(i) = g.row(i).array() + (i % 2 == 0 ? 0.0 : 5.0);
  for (int i = 0; i < 200; ++i) fake.row(i) = g.row(400 + i);
  ThreadPool pool(2);
  const PrecisionRecall pr = ImprovedPrecisionRecall(real, fake, 3, &pool);
  EXPECT_GT(pr.precision, 0.9);
  EXPECT_LT(pr.recall, 0.6);
  EXPECT_GT(pr.recall, 0.4);
}

}  // namespace
}  // namespace flawforge::metrics
