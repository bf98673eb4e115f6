#include "flawforge/metrics/distribution.h"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <string>
#include <vector>

#include "flawforge/util/error.h"
#include "flawforge/util/rng.h"
#include "flawforge/util/thread_pool.h"

namespace flawforge::metrics {
namespace {

void CheckFeatures(const FeatureMatrix& a, const FeatureMatrix& b, int min_rows, const char* what) {
  if (a.cols() != b.cols()) {
    throw Error(std::string(what) + ": the feature sets have different dimensions (" +
                    std::to_string(a.cols()) + " and " + std::to_string(b.cols()) + ")",
                {}, "extract both sets with the same feature extractor");
  }
  if (a.cols() == 0) throw Error(std::string(what) + ": the features are empty");
  if (a.rows() < min_rows || b.rows() < min_rows) {
    throw Error(std::string(what) + " needs at least " + std::to_string(min_rows) +
                    " images per set, got " + std::to_string(a.rows()) + " and " +
                    std::to_string(b.rows()),
                {}, "use more images");
  }
  if (!a.allFinite() || !b.allFinite()) {
    throw Error(std::string(what) + ": a feature is NaN or infinite", {},
                "check the feature extractor's output");
  }
}

// Calls body(i) for i in [0, n) on the pool, or inline without one.
void ForEach(ThreadPool* pool, int64_t n, const std::function<void(int64_t)>& body) {
  if (pool != nullptr && pool->num_threads() > 1) {
    ParallelFor(*pool, 0, n, body);
  } else {
    for (int64_t i = 0; i < n; ++i) body(i);
  }
}

Eigen::MatrixXd Covariance(const FeatureMatrix& x, const Eigen::RowVectorXd& mean) {
  const Eigen::MatrixXd centred = x.rowwise() - mean;
  return (centred.transpose() * centred) / static_cast<double>(x.rows() - 1);
}

// `k` distinct row indices of [0, n), by a partial Fisher-Yates shuffle.
std::vector<int64_t> Sample(int64_t n, int64_t k, Rng& rng) {
  std::vector<int64_t> idx(static_cast<size_t>(n));
  std::iota(idx.begin(), idx.end(), int64_t{0});
  for (int64_t i = 0; i < k; ++i) {
    const auto j = i + static_cast<int64_t>(rng.UniformInt(static_cast<uint64_t>(n - i)));
    std::swap(idx[static_cast<size_t>(i)], idx[static_cast<size_t>(j)]);
  }
  idx.resize(static_cast<size_t>(k));
  return idx;
}

Eigen::MatrixXd Rows(const FeatureMatrix& x, const std::vector<int64_t>& idx) {
  Eigen::MatrixXd out(static_cast<Eigen::Index>(idx.size()), x.cols());
  for (size_t i = 0; i < idx.size(); ++i) out.row(static_cast<Eigen::Index>(i)) = x.row(idx[i]);
  return out;
}

// Squared distances between the rows of `a` (block) and of `b`.
Eigen::MatrixXd SquaredDistances(const Eigen::MatrixXd& a, const FeatureMatrix& b,
                                 const Eigen::VectorXd& b_norms) {
  Eigen::MatrixXd d = -2.0 * (a * b.transpose());
  d.colwise() += a.rowwise().squaredNorm();
  d.rowwise() += b_norms.transpose();
  return d.cwiseMax(0.0);
}

constexpr Eigen::Index kBlock = 256;

// Squared distance of each row of `x` to its k-th nearest other row.
std::vector<double> KnnRadii2(const FeatureMatrix& x, int k, ThreadPool* pool) {
  const Eigen::Index n = x.rows();
  const Eigen::VectorXd norms = x.rowwise().squaredNorm();
  std::vector<double> radii(static_cast<size_t>(n));
  ForEach(pool, (n + kBlock - 1) / kBlock, [&](int64_t t) {
    const Eigen::Index r0 = t * kBlock, r1 = std::min(n, r0 + kBlock);
    const Eigen::MatrixXd d = SquaredDistances(x.middleRows(r0, r1 - r0), x, norms);
    std::vector<double> row(static_cast<size_t>(n - 1));
    for (Eigen::Index i = r0; i < r1; ++i) {
      size_t m = 0;
      for (Eigen::Index j = 0; j < n; ++j) {
        if (j != i) row[m++] = d(i - r0, j);
      }
      std::nth_element(row.begin(), row.begin() + (k - 1), row.end());
      radii[static_cast<size_t>(i)] = row[static_cast<size_t>(k - 1)];
    }
  });
  return radii;
}

// Share of `query` rows within the radius of at least one `ref` row.
double Coverage(const FeatureMatrix& ref, const std::vector<double>& radii2,
                const FeatureMatrix& query, ThreadPool* pool) {
  const Eigen::Index n = query.rows();
  const Eigen::VectorXd ref_norms = ref.rowwise().squaredNorm();
  std::vector<char> inside(static_cast<size_t>(n), 0);
  ForEach(pool, (n + kBlock - 1) / kBlock, [&](int64_t t) {
    const Eigen::Index r0 = t * kBlock, r1 = std::min(n, r0 + kBlock);
    const Eigen::MatrixXd d = SquaredDistances(query.middleRows(r0, r1 - r0), ref, ref_norms);
    for (Eigen::Index i = r0; i < r1; ++i) {
      for (Eigen::Index j = 0; j < ref.rows(); ++j) {
        if (d(i - r0, j) <= radii2[static_cast<size_t>(j)]) {
          inside[static_cast<size_t>(i)] = 1;
          break;
        }
      }
    }
  });
  return static_cast<double>(std::count(inside.begin(), inside.end(), 1)) / static_cast<double>(n);
}

}  // namespace

double Fid(const FeatureMatrix& a, const FeatureMatrix& b) {
  CheckFeatures(a, b, 2, "FID");
  const Eigen::RowVectorXd mu_a = a.colwise().mean(), mu_b = b.colwise().mean();
  const Eigen::MatrixXd s_a = Covariance(a, mu_a), s_b = Covariance(b, mu_b);
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig_a(s_a);
  const Eigen::VectorXd root_a = eig_a.eigenvalues().cwiseMax(0.0).cwiseSqrt();
  const Eigen::MatrixXd sqrt_a =
      eig_a.eigenvectors() * root_a.asDiagonal() * eig_a.eigenvectors().transpose();
  Eigen::MatrixXd m = sqrt_a * s_b * sqrt_a;
  m = 0.5 * (m + m.transpose()).eval();  // symmetric up to rounding
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig_m(m, Eigen::EigenvaluesOnly);
  const double trace_sqrt = eig_m.eigenvalues().cwiseMax(0.0).cwiseSqrt().sum();
  const double fid = (mu_a - mu_b).squaredNorm() + s_a.trace() + s_b.trace() - 2.0 * trace_sqrt;
  return std::max(fid, 0.0);
}

void KidOptions::Check() const {
  FF_CHECK_OPTION(subsets >= 1, "kid.subsets", "use at least one subset, e.g. 100");
  FF_CHECK_OPTION(subset_size >= 2, "kid.subset_size", "use at least 2 rows, e.g. 1000");
}

KidResult Kid(const FeatureMatrix& a, const FeatureMatrix& b, const KidOptions& options,
              ThreadPool* pool) {
  options.Check();
  CheckFeatures(a, b, 2, "KID");
  const int64_t m = std::min<int64_t>({options.subset_size, a.rows(), b.rows()});
  const double d = static_cast<double>(a.cols());
  std::vector<double> mmd(static_cast<size_t>(options.subsets));
  const bool whole = m == a.rows() && m == b.rows();
  ForEach(pool, options.subsets, [&](int64_t s) {
    Rng rng(options.seed, static_cast<uint64_t>(s), Stream::kUser);
    const Eigen::MatrixXd x = whole ? a : Rows(a, Sample(a.rows(), m, rng));
    const Eigen::MatrixXd y = whole ? b : Rows(b, Sample(b.rows(), m, rng));
    auto kernel = [&](const Eigen::MatrixXd& p, const Eigen::MatrixXd& q) {
      return ((p * q.transpose()).array() / d + 1.0).cube().matrix().eval();
    };
    const Eigen::MatrixXd kxx = kernel(x, x), kyy = kernel(y, y), kxy = kernel(x, y);
    const double md = static_cast<double>(m);
    mmd[static_cast<size_t>(s)] = (kxx.sum() - kxx.trace()) / (md * (md - 1.0)) +
                                  (kyy.sum() - kyy.trace()) / (md * (md - 1.0)) -
                                  2.0 * kxy.sum() / (md * md);
  });
  KidResult r;
  r.subsets = options.subsets;
  r.subset_size = static_cast<int>(m);
  for (double v : mmd) r.mean += v;
  r.mean /= static_cast<double>(mmd.size());
  for (double v : mmd) r.std += (v - r.mean) * (v - r.mean);
  r.std = std::sqrt(r.std / static_cast<double>(mmd.size()));
  return r;
}

InceptionScore ComputeInceptionScore(const Eigen::MatrixXd& p, int splits) {
  if (splits < 1 || splits > p.rows()) {
    throw Error("Inception Score needs 1 <= splits <= images, got " + std::to_string(splits) +
                    " splits of " + std::to_string(p.rows()) + " images",
                {}, "use fewer splits or more images");
  }
  if (p.cols() < 2) throw Error("Inception Score needs at least 2 classes");
  for (Eigen::Index i = 0; i < p.rows(); ++i) {
    if (!p.row(i).allFinite() || p.row(i).minCoeff() < 0.0 ||
        std::abs(p.row(i).sum() - 1.0) > 1e-3) {
      throw Error("class probabilities of image " + std::to_string(i) +
                      " are not a distribution (>= 0, summing to 1)",
                  {}, "give softmax outputs, not logits");
    }
  }
  std::vector<double> scores;
  const Eigen::Index n = p.rows();
  for (int s = 0; s < splits; ++s) {
    const Eigen::Index r0 = s * n / splits, r1 = (s + 1) * n / splits;
    const Eigen::MatrixXd part = p.middleRows(r0, r1 - r0);
    const Eigen::RowVectorXd py = part.colwise().mean();
    double kl = 0.0;
    for (Eigen::Index i = 0; i < part.rows(); ++i) {
      for (Eigen::Index c = 0; c < part.cols(); ++c) {
        const double v = part(i, c);
        if (v > 0.0) kl += v * (std::log(v) - std::log(py(c)));
      }
    }
    scores.push_back(std::exp(kl / static_cast<double>(part.rows())));
  }
  InceptionScore is;
  is.splits = splits;
  for (double v : scores) is.mean += v;
  is.mean /= splits;
  for (double v : scores) is.std += (v - is.mean) * (v - is.mean);
  is.std = std::sqrt(is.std / splits);
  return is;
}

PrecisionRecall ImprovedPrecisionRecall(const FeatureMatrix& real, const FeatureMatrix& fake, int k,
                                        ThreadPool* pool) {
  if (k < 1) throw Error("precision/recall needs k >= 1, got " + std::to_string(k));
  CheckFeatures(real, fake, k + 1, "precision/recall");
  PrecisionRecall pr;
  pr.k = k;
  pr.precision = Coverage(real, KnnRadii2(real, k, pool), fake, pool);
  pr.recall = Coverage(fake, KnnRadii2(fake, k, pool), real, pool);
  return pr;
}

}  // namespace flawforge::metrics
