#include "flawforge/image/poisson.h"

#include <Eigen/SparseCholesky>
#include <Eigen/SparseCore>
#include <array>
#include <vector>

#include "flawforge/util/error.h"

namespace flawforge::image {

cv::Mat PoissonClone(const cv::Mat& src, const cv::Mat& dst, const cv::Mat& region) {
  FF_CHECK_MSG(src.size() == dst.size() && src.type() == dst.type(),
               "PoissonClone: source and destination differ in size or type");
  FF_CHECK_MSG(src.depth() == CV_32F && (src.channels() == 1 || src.channels() == 3),
               "PoissonClone: images must be CV_32FC1 or CV_32FC3");
  FF_CHECK_MSG(region.type() == CV_8UC1 && region.size() == src.size(),
               "PoissonClone: the region must be CV_8UC1 of the images' size");
  cv::Mat out = dst.clone();
  const int rows = src.rows, cols = src.cols, channels = src.channels();

  // Unknowns: the region's pixels in raster order.
  cv::Mat index(src.size(), CV_32SC1, cv::Scalar(-1));
  int n = 0;
  for (int y = 0; y < rows; ++y) {
    const uint8_t* r = region.ptr<uint8_t>(y);
    int* idx = index.ptr<int>(y);
    for (int x = 0; x < cols; ++x) {
      if (r[x] != 0) idx[x] = n++;
    }
  }
  if (n == 0) return out;

  // A tiny pull towards the source keeps a region part with no outside
  // neighbour (whose equations fix f only up to a constant) solvable, at the
  // source; elsewhere it changes f by far less than a grey level.
  constexpr double kPin = 1e-6;
  std::vector<Eigen::Triplet<double>> entries;
  entries.reserve(static_cast<size_t>(n) * 5);
  Eigen::MatrixXd rhs = Eigen::MatrixXd::Zero(n, channels);
  constexpr std::array<std::array<int, 2>, 4> kNeighbours = {{{-1, 0}, {1, 0}, {0, -1}, {0, 1}}};
  for (int y = 0; y < rows; ++y) {
    const int* idx = index.ptr<int>(y);
    const float* s = src.ptr<float>(y);
    for (int x = 0; x < cols; ++x) {
      const int p = idx[x];
      if (p < 0) continue;
      double diag = kPin;
      for (int c = 0; c < channels; ++c) rhs(p, c) = kPin * s[x * channels + c];
      for (const auto& d : kNeighbours) {
        const int qx = x + d[0], qy = y + d[1];
        if (qx < 0 || qy < 0 || qx >= cols || qy >= rows) continue;  // free border
        diag += 1.0;
        const float* sq = src.ptr<float>(qy) + qx * channels;
        const int q = index.at<int>(qy, qx);
        if (q >= 0) {
          entries.emplace_back(p, q, -1.0);
        } else {
          const float* dq = dst.ptr<float>(qy) + qx * channels;
          for (int c = 0; c < channels; ++c) rhs(p, c) += dq[c];
        }
        for (int c = 0; c < channels; ++c) rhs(p, c) += s[x * channels + c] - sq[c];
      }
      entries.emplace_back(p, p, diag);
    }
  }
  Eigen::SparseMatrix<double> a(n, n);
  a.setFromTriplets(entries.begin(), entries.end());
  const Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>> solver(a);
  FF_CHECK_MSG(solver.info() == Eigen::Success, "PoissonClone: the system did not factorise");
  const Eigen::MatrixXd f = solver.solve(rhs);

  for (int y = 0; y < rows; ++y) {
    const int* idx = index.ptr<int>(y);
    float* o = out.ptr<float>(y);
    for (int x = 0; x < cols; ++x) {
      if (idx[x] < 0) continue;
      for (int c = 0; c < channels; ++c) o[x * channels + c] = static_cast<float>(f(idx[x], c));
    }
  }
  return out;
}

}  // namespace flawforge::image
