#include "flawforge/geometry/refine.h"

#include <algorithm>
#include <unordered_map>
#include <unordered_set>

#include "flawforge/util/error.h"

namespace flawforge::geometry {
namespace {

uint64_t Key(uint32_t a, uint32_t b) {
  return a < b ? (static_cast<uint64_t>(a) << 32) | b : (static_cast<uint64_t>(b) << 32) | a;
}

}  // namespace

void RefineLocally(TriangleMesh& mesh, const std::vector<RefineBall>& balls, double max_edge_mm,
                   int max_levels, int64_t max_triangles) {
  FF_CHECK(max_edge_mm > 0);
  if (balls.empty() || mesh.triangles.empty()) return;
  mesh.EnsureDefectArrays();
  Vec3d lo = balls[0].center, hi = lo;
  for (const RefineBall& b : balls) {
    lo = lo.cwiseMin(b.center - Vec3d::Constant(b.radius_mm));
    hi = hi.cwiseMax(b.center + Vec3d::Constant(b.radius_mm));
  }
  std::vector<uint32_t> canon = WeldByPosition(mesh);
  const float max2 = static_cast<float>(max_edge_mm * max_edge_mm);
  const bool has_n = !mesh.normals.empty(), has_uv = !mesh.uvs.empty();
  const bool has_region = !mesh.region.empty();

  for (int level = 0; level < max_levels; ++level) {
    const size_t num_tris = mesh.triangles.size();
    // 1. Long edges of triangles that touch a ball, keyed by welded vertices.
    std::unordered_set<uint64_t> marked;
    std::vector<uint8_t> touched(mesh.positions.size(), 0);
    auto mark = [&](uint32_t a, uint32_t b) {
      if (marked.insert(Key(canon[a], canon[b])).second) touched[canon[a]] = touched[canon[b]] = 1;
    };
    for (size_t t = 0; t < num_tris; ++t) {
      const Triangle& tri = mesh.triangles[t];
      const Vec3f& p0 = mesh.positions[tri[0]];
      const Vec3f& p1 = mesh.positions[tri[1]];
      const Vec3f& p2 = mesh.positions[tri[2]];
      const float l0 = (p1 - p0).squaredNorm(), l1 = (p2 - p1).squaredNorm();
      const float l2 = (p0 - p2).squaredNorm();
      if (l0 <= max2 && l1 <= max2 && l2 <= max2) continue;
      const Vec3d c = ((p0 + p1 + p2) / 3.0f).cast<double>();
      const double reach = std::sqrt(std::max({l0, l1, l2}));  // bounds the triangle around c
      if ((c.array() + reach < lo.array()).any() || (c.array() - reach > hi.array()).any()) {
        continue;
      }
      bool near = false;
      for (const RefineBall& b : balls) {
        const double r = b.radius_mm + reach;
        if ((c - b.center).squaredNorm() < r * r) {
          near = true;
          break;
        }
      }
      if (!near) continue;
      if (l0 > max2) mark(tri[0], tri[1]);
      if (l1 > max2) mark(tri[1], tri[2]);
      if (l2 > max2) mark(tri[2], tri[0]);
    }
    if (marked.empty()) return;
    // 2. Closure: a triangle with a split edge splits its longest edge too.
    auto longest = [&](const Triangle& tri) {
      int best = 0;
      float best_len = -1.0f;
      for (int k = 0; k < 3; ++k) {
        const float len = (mesh.positions[tri[(k + 1) % 3]] - mesh.positions[tri[k]]).squaredNorm();
        if (len > best_len) {
          best_len = len;
          best = k;
        }
      }
      return best;
    };
    auto is_marked = [&](uint32_t a, uint32_t b) {
      return touched[canon[a]] && touched[canon[b]] && marked.count(Key(canon[a], canon[b])) > 0;
    };
    for (bool changed = true; changed;) {
      changed = false;
      for (size_t t = 0; t < num_tris; ++t) {
        const Triangle& tri = mesh.triangles[t];
        if (!touched[canon[tri[0]]] && !touched[canon[tri[1]]] && !touched[canon[tri[2]]]) continue;
        bool any = false;
        for (int k = 0; k < 3 && !any; ++k) any = is_marked(tri[k], tri[(k + 1) % 3]);
        if (!any) continue;
        const int l = longest(tri);
        if (!is_marked(tri[l], tri[(l + 1) % 3])) {
          mark(tri[l], tri[(l + 1) % 3]);
          changed = true;
        }
      }
    }
    // 3. Split. Midpoints are made per index pair (each side of a crease gets
    // its own normal) but at bit-identical positions, so welding still matches.
    std::unordered_map<uint64_t, uint32_t> mids;
    std::unordered_map<uint64_t, uint32_t> welded_mid;
    auto midpoint = [&](uint32_t a, uint32_t b) {
      const auto [it, fresh] = mids.try_emplace(Key(a, b), 0);
      if (!fresh) return it->second;
      const auto m = static_cast<uint32_t>(mesh.positions.size());
      it->second = m;
      const uint32_t lo_i = std::min(a, b), hi_i = std::max(a, b);
      mesh.positions.push_back((mesh.positions[lo_i] + mesh.positions[hi_i]) * 0.5f);
      if (has_n) {
        const Vec3f n = mesh.normals[lo_i] + mesh.normals[hi_i];
        const float len = n.norm();
        mesh.normals.push_back(len > 0 ? Vec3f(n / len) : mesh.normals[lo_i]);
      }
      if (has_uv) mesh.uvs.push_back((mesh.uvs[lo_i] + mesh.uvs[hi_i]) * 0.5f);
      if (has_region) {
        mesh.region.push_back(std::min(mesh.region[lo_i], mesh.region[hi_i]));
      }
      mesh.defect_depth_um.push_back(0.0f);
      mesh.defect_id.push_back(-1);
      canon.push_back(welded_mid.try_emplace(Key(canon[a], canon[b]), m).first->second);
      return m;
    };
    for (size_t t = 0; t < num_tris; ++t) {
      const Triangle tri = mesh.triangles[t];
      bool any = false;
      for (int k = 0; k < 3 && !any; ++k) any = is_marked(tri[k], tri[(k + 1) % 3]);
      if (!any) continue;
      const int l = longest(tri);
      const uint32_t a = tri[l], b = tri[(l + 1) % 3], c = tri[(l + 2) % 3];
      const bool split_bc = is_marked(b, c), split_ca = is_marked(c, a);
      const uint32_t m = midpoint(a, b);
      std::vector<Triangle> kids;
      if (split_ca) {
        const uint32_t mca = midpoint(c, a);
        kids.push_back({a, m, mca});
        kids.push_back({m, c, mca});
      } else {
        kids.push_back({a, m, c});
      }
      if (split_bc) {
        const uint32_t mbc = midpoint(b, c);
        kids.push_back({m, b, mbc});
        kids.push_back({m, mbc, c});
      } else {
        kids.push_back({m, b, c});
      }
      mesh.triangles[t] = kids[0];
      mesh.triangles.insert(mesh.triangles.end(), kids.begin() + 1, kids.end());
    }
    if (static_cast<int64_t>(mesh.triangles.size()) > max_triangles) {
      throw Error(
          "local refinement would make more than " + std::to_string(max_triangles) + " triangles",
          "refine", "raise max_edge_um (or pixel_footprint_um), or use smaller defects");
    }
    touched.resize(mesh.positions.size(), 0);
  }
}

}  // namespace flawforge::geometry
