// Distribution metrics between two sets of feature vectors (one row per image,
// e.g. the 2048-d pool features of Inception-v3): FID, KID, improved precision
// and recall; and the Inception Score from class probabilities.
//
// The figures depend on the feature extractor: values from different
// extractors (or input sizes, or normalisations) are not comparable.
#pragma once

#include <Eigen/Dense>
#include <cstdint>

namespace flawforge {
class ThreadPool;
}

namespace flawforge::metrics {

using FeatureMatrix = Eigen::MatrixXd;  // N x D, one row per image

// Fréchet distance between Gaussians fitted to `a` and `b` (Heusel et al. 2017):
//   |mu_a - mu_b|^2 + tr(S_a) + tr(S_b) - 2 tr((S_a^1/2 S_b S_a^1/2)^1/2)
// with unbiased covariances (N - 1, as numpy.cov and pytorch-fid). The trace
// of the matrix square root is taken as the sum of the square roots of the
// eigenvalues of the symmetric S_a^1/2 S_b S_a^1/2 (S_a^1/2 itself from an
// eigendecomposition; eigenvalues below 0 from rounding are clamped to 0), so
// no non-symmetric sqrtm is needed. Needs >= 2 rows each and equal D.
double Fid(const FeatureMatrix& a, const FeatureMatrix& b);

// Kernel Inception Distance (Bińkowski et al. 2018): the unbiased MMD^2 with
// the kernel k(x, y) = (x.y / D + 1)^3, averaged over `subsets` random subsets
// of `subset_size` rows from each set (size capped at the smaller set; rows
// drawn without replacement from a stream seeded by `seed`).
struct KidOptions {
  // Number of subsets (torch-fidelity's default).
  int subsets = 100;
  // Rows per subset (1000 in Bińkowski et al.); capped at the smaller set.
  int subset_size = 1000;
  // Seed of the subset draws.
  uint64_t seed = 0;
  void Check() const;
};
struct KidResult {
  double mean = 0.0, std = 0.0;  // over subsets; std with ddof 0, as numpy.std
  int subsets = 0, subset_size = 0;
};
KidResult Kid(const FeatureMatrix& a, const FeatureMatrix& b, const KidOptions& options = {},
              ThreadPool* pool = nullptr);

// Inception Score (Salimans et al. 2016) from class probabilities (N x C,
// rows summing to 1): exp(mean_x KL(p(y|x) || p(y))) per split of consecutive
// rows, mean and std (ddof 0) over `splits` splits (10 by convention).
struct InceptionScore {
  double mean = 0.0, std = 0.0;
  int splits = 0;
};
InceptionScore ComputeInceptionScore(const Eigen::MatrixXd& probabilities, int splits = 10);

// Improved precision and recall (Kynkäänniemi et al. 2019): precision is the
// share of `fake` rows inside the real manifold (within the k-NN radius, k = 3,
// of some real row; radii from distances to the other real rows), recall the
// share of `real` rows inside the fake manifold. Brute-force Euclidean
// distances, row blocks in parallel on `pool`.
struct PrecisionRecall {
  double precision = 0.0, recall = 0.0;
  int k = 3;
};
PrecisionRecall ImprovedPrecisionRecall(const FeatureMatrix& real, const FeatureMatrix& fake,
                                        int k = 3, ThreadPool* pool = nullptr);

}  // namespace flawforge::metrics
