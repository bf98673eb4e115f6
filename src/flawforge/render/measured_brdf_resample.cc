// Resampling scattered BRDF measurements onto a measured table
// (MeasuredBrdf::Resample): each cell averages its k nearest measurements,
// by inverse squared distance, in a Euclidean embedding of the half /
// difference angles.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <memory>
#include <string>
#include <vector>

#include "flawforge/render/measured_brdf.h"
#include "flawforge/render/measured_brdf_internal.h"
#include "flawforge/util/error.h"

namespace flawforge::render {

using measured_internal::kHalfPi;
using measured_internal::kMaxDim;

void CsvResampleOptions::Check() const {
  FF_CHECK_OPTION(n_theta_h >= 2 && n_theta_h <= kMaxDim, "n_theta_h", "use 2..1024 cells");
  FF_CHECK_OPTION(n_theta_d >= 2 && n_theta_d <= kMaxDim, "n_theta_d", "use 2..1024 cells");
  FF_CHECK_OPTION(n_phi_d >= 1 && n_phi_d <= kMaxDim, "n_phi_d", "use 1..1024 cells");
  FF_CHECK_OPTION(k_nearest >= 1 && k_nearest <= 64, "k_nearest", "use 1..64 samples");
  FF_CHECK_OPTION(max_distance > 0.0f && max_distance <= 2.0f, "max_distance",
                  "use (0, 2] radians");
  FF_CHECK_OPTION(min_samples >= 1, "min_samples", "use at least 1");
}

namespace {

// The Euclidean embedding of half / difference angles used for neighbours.
Vec3f Embed(const HalfDiffCoords& c) {
  return Vec3f(c.theta_h, c.theta_d * std::cos(2.0f * c.phi_d),
               c.theta_d * std::sin(2.0f * c.phi_d));
}

// A uniform grid over the embedded samples for radius-bounded k-NN queries.
class SampleGrid {
 public:
  SampleGrid(const std::vector<Vec3f>& points, float cell) : points_(points), cell_(cell) {
    lo_ = Vec3f(-0.01f, -kHalfPi - 0.01f, -kHalfPi - 0.01f);
    // Every embedded coordinate is at most pi / 2.
    const float hi = kHalfPi + 0.01f;
    for (int a = 0; a < 3; ++a) {
      dims_[a] = std::max(1, static_cast<int>(std::ceil((hi - lo_[a]) / cell_)));
    }
    std::vector<int> counts(static_cast<size_t>(dims_[0] * dims_[1] * dims_[2]) + 1, 0);
    for (const Vec3f& p : points_) ++counts[static_cast<size_t>(CellOf(p)) + 1];
    for (size_t i = 1; i < counts.size(); ++i) counts[i] += counts[i - 1];
    start_ = counts;
    order_.resize(points_.size());
    for (size_t i = 0; i < points_.size(); ++i) {
      order_[static_cast<size_t>(counts[static_cast<size_t>(CellOf(points_[i]))]++)] =
          static_cast<int>(i);
    }
  }

  // Up to `k` nearest points within `radius` of q: their indices and squared
  // distances, nearest first. Returns how many.
  int Nearest(const Vec3f& q, int k, float radius, int* idx, float* d2) const {
    int found = 0;
    int c[3];
    for (int a = 0; a < 3; ++a) c[a] = Coord(q, a);
    const int max_shell = static_cast<int>(std::ceil(radius / cell_)) + 1;
    const float r2 = radius * radius;
    for (int s = 0; s <= max_shell; ++s) {
      for (int x = c[0] - s; x <= c[0] + s; ++x) {
        if (x < 0 || x >= dims_[0]) continue;
        for (int y = c[1] - s; y <= c[1] + s; ++y) {
          if (y < 0 || y >= dims_[1]) continue;
          for (int z = c[2] - s; z <= c[2] + s; ++z) {
            if (z < 0 || z >= dims_[2]) continue;
            const int cheb = std::max({std::abs(x - c[0]), std::abs(y - c[1]), std::abs(z - c[2])});
            if (cheb != s) continue;
            const int cell = (x * dims_[1] + y) * dims_[2] + z;
            for (int j = start_[static_cast<size_t>(cell)];
                 j < start_[static_cast<size_t>(cell) + 1]; ++j) {
              const int pi = order_[static_cast<size_t>(j)];
              const float dd = (points_[static_cast<size_t>(pi)] - q).squaredNorm();
              if (dd > r2 || (found == k && dd >= d2[k - 1])) continue;
              // Insert, keeping the list sorted.
              int pos = found < k ? found++ : k - 1;
              while (pos > 0 && d2[pos - 1] > dd) {
                d2[pos] = d2[pos - 1];
                idx[pos] = idx[pos - 1];
                --pos;
              }
              d2[pos] = dd;
              idx[pos] = pi;
            }
          }
        }
      }
      // Points not yet visited are at least s·cell away.
      const float bound = static_cast<float>(s) * cell_;
      if (found == k && d2[k - 1] <= bound * bound) break;
      if (bound > radius) break;
    }
    return found;
  }

 private:
  int Coord(const Vec3f& p, int a) const {
    return std::clamp(static_cast<int>((p[a] - lo_[a]) / cell_), 0, dims_[a] - 1);
  }
  int CellOf(const Vec3f& p) const {
    return (Coord(p, 0) * dims_[1] + Coord(p, 1)) * dims_[2] + Coord(p, 2);
  }

  const std::vector<Vec3f>& points_;
  float cell_;
  Vec3f lo_;
  int dims_[3];
  std::vector<int> start_, order_;
};

}  // namespace

std::shared_ptr<MeasuredBrdf> MeasuredBrdf::Resample(const std::vector<BrdfMeasurement>& samples,
                                                     const CsvResampleOptions& options,
                                                     const std::string& where) {
  options.Check();
  if (static_cast<int>(samples.size()) < options.min_samples) {
    throw Error("too few BRDF measurements to build a table: " + std::to_string(samples.size()) +
                    " (need at least " + std::to_string(options.min_samples) + ")",
                where, "measure more directions, spread over the hemisphere");
  }
  std::vector<Vec3f> points;
  points.reserve(samples.size());
  for (const BrdfMeasurement& m : samples) points.push_back(Embed(ToHalfDiff(m.wo, m.wi)));
  const SampleGrid grid(points, options.max_distance / 3.0f);
  auto table =
      std::make_shared<MeasuredBrdf>(options.n_theta_h, options.n_theta_d, options.n_phi_d);
  const int k = options.k_nearest;
  std::vector<int> idx(static_cast<size_t>(k));
  std::vector<float> d2(static_cast<size_t>(k));
  // Keeps an exact hit from dividing by zero while letting it dominate.
  constexpr float kEps2 = 1e-6f;
  int64_t filled = 0;
  for (int ih = 0; ih < options.n_theta_h; ++ih) {
    for (int id = 0; id < options.n_theta_d; ++id) {
      for (int ip = 0; ip < options.n_phi_d; ++ip) {
        const Vec3f q = Embed(table->CellCoords(ih, id, ip));
        const int found = grid.Nearest(q, k, options.max_distance, idx.data(), d2.data());
        if (found == 0) continue;  // far from every sample: stays invalid
        Rgb sum = Rgb::Zero();
        float wsum = 0.0f;
        for (int j = 0; j < found; ++j) {
          const float w = 1.0f / (d2[static_cast<size_t>(j)] + kEps2);
          sum += w * samples[static_cast<size_t>(idx[static_cast<size_t>(j)])].value;
          wsum += w;
        }
        table->SetCell(ih, id, ip, sum / wsum);
        ++filled;
      }
    }
  }
  if (filled == 0) {
    throw Error("no table cell lies within max_distance of a measurement", where,
                "check the angles (degrees) or raise max_distance");
  }
  return table;
}

}  // namespace flawforge::render
