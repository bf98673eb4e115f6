#include "flawforge/geometry/mesh.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <cstring>
#include <unordered_map>

#include "flawforge/util/error.h"

namespace flawforge::geometry {
namespace {

struct PositionKey {
  uint32_t x, y, z;
  bool operator==(const PositionKey& o) const { return x == o.x && y == o.y && z == o.z; }
};
struct PositionKeyHash {
  size_t operator()(const PositionKey& k) const {
    return static_cast<size_t>(MixSeed((static_cast<uint64_t>(k.x) << 32) | k.y, k.z));
  }
};

PositionKey KeyOf(const Vec3f& p) {
  PositionKey k;
  // +0.0f normalises -0.0 so that the two zeros weld.
  const float x = p.x() + 0.0f, y = p.y() + 0.0f, z = p.z() + 0.0f;
  std::memcpy(&k.x, &x, 4);
  std::memcpy(&k.y, &y, 4);
  std::memcpy(&k.z, &z, 4);
  return k;
}

uint64_t EdgeKey(uint32_t a, uint32_t b) {
  return a < b ? (static_cast<uint64_t>(a) << 32) | b : (static_cast<uint64_t>(b) << 32) | a;
}

Vec3d D(const Vec3f& v) { return v.cast<double>(); }

std::string Num(double v) {
  std::ostringstream os;
  os << v;
  return os.str();
}

}  // namespace

int32_t TriangleMesh::RegionId(const std::string& name) const {
  for (size_t i = 0; i < region_names.size(); ++i) {
    if (region_names[i] == name) return static_cast<int32_t>(i);
  }
  return -1;
}

int32_t TriangleMesh::AddRegion(const std::string& name) {
  int32_t id = RegionId(name);
  if (id < 0) {
    region_names.push_back(name);
    id = static_cast<int32_t>(region_names.size() - 1);
  }
  if (region.size() != positions.size()) region.resize(positions.size(), 0);
  return id;
}

void TriangleMesh::EnsureDefectArrays() {
  defect_depth_um.resize(positions.size(), 0.0f);
  defect_id.resize(positions.size(), -1);
}

void TriangleMesh::Append(const TriangleMesh& other) {
  const auto base = static_cast<uint32_t>(positions.size());
  const bool had = !positions.empty();
  auto fill = [&](auto& mine, const auto& theirs, auto def) {
    // An attribute present on only one side is padded so arrays stay parallel.
    if (theirs.empty() && mine.empty()) return;
    mine.resize(base, def);
    if (theirs.empty()) {
      mine.resize(base + other.positions.size(), def);
    } else {
      mine.insert(mine.end(), theirs.begin(), theirs.end());
    }
  };
  fill(normals, other.normals, Vec3f(0, 0, 1));
  fill(uvs, other.uvs, Vec2f(0, 0));
  fill(defect_depth_um, other.defect_depth_um, 0.0f);
  fill(defect_id, other.defect_id, -1);
  if (!other.region.empty() || !region.empty()) {
    region.resize(base, 0);
    if (region_names.empty() && had) region_names.push_back("default");
    for (size_t i = 0; i < other.positions.size(); ++i) {
      int32_t id = 0;
      if (!other.region.empty()) {
        const std::string& name = other.region_names[other.region[i]];
        id = RegionId(name);
        if (id < 0) {
          region_names.push_back(name);
          id = static_cast<int32_t>(region_names.size() - 1);
        }
      } else {
        id = RegionId("default");
        if (id < 0) {
          region_names.push_back("default");
          id = static_cast<int32_t>(region_names.size() - 1);
        }
      }
      region.push_back(id);
    }
  }
  positions.insert(positions.end(), other.positions.begin(), other.positions.end());
  for (const Triangle& t : other.triangles) {
    triangles.push_back({t[0] + base, t[1] + base, t[2] + base});
  }
}

void MeshCheckOptions::Check() const {
  FF_CHECK_OPTION(max_extent_mm > 0, "max_extent_mm", "use a positive size in mm");
  FF_CHECK_OPTION(min_extent_mm >= 0 && min_extent_mm < max_extent_mm, "min_extent_mm",
                  "use 0 <= min_extent_mm < max_extent_mm");
  FF_CHECK_OPTION(max_triangles > 0, "max_triangles", "use a positive triangle count");
}

void Validate(const TriangleMesh& mesh, const std::string& where, const MeshCheckOptions& options) {
  const size_t n = mesh.positions.size();
  if (n == 0 || mesh.triangles.empty()) {
    throw Error("the mesh is empty (" + std::to_string(n) + " vertices, " +
                    std::to_string(mesh.triangles.size()) + " triangles)",
                where, "give a mesh with at least one triangle (is the file a point cloud?)");
  }
  auto check_size = [&](size_t size, const char* name) {
    if (size != 0 && size != n) {
      throw Error(std::string("the mesh's ") + name + " array has " + std::to_string(size) +
                      " entries for " + std::to_string(n) + " vertices",
                  where, "give one entry per vertex or none");
    }
  };
  check_size(mesh.normals.size(), "normal");
  check_size(mesh.uvs.size(), "uv");
  check_size(mesh.region.size(), "region");
  check_size(mesh.defect_depth_um.size(), "defect depth");
  check_size(mesh.defect_id.size(), "defect id");
  for (size_t i = 0; i < n; ++i) {
    if (!mesh.positions[i].allFinite()) {
      throw Error("vertex " + std::to_string(i) + " has a NaN or infinite coordinate", where,
                  "repair or re-export the mesh; NaN vertices usually come from a broken export");
    }
    if (!mesh.normals.empty() && !mesh.normals[i].allFinite()) {
      throw Error("the normal of vertex " + std::to_string(i) + " is NaN or infinite", where,
                  "re-export without normals (they are then recomputed)");
    }
  }
  for (int32_t r : mesh.region) {
    if (r < 0 || static_cast<size_t>(r) >= mesh.region_names.size()) {
      throw Error("a vertex region id " + std::to_string(r) + " has no name", where,
                  "give a name per region id");
    }
  }
  if (static_cast<int64_t>(mesh.triangles.size()) > options.max_triangles) {
    throw Error(
        "the mesh has " + std::to_string(mesh.triangles.size()) +
            " triangles, more than max_triangles = " + std::to_string(options.max_triangles),
        where, "decimate the mesh, or raise max_triangles if you have the memory");
  }
  const Bounds b = ComputeBounds(mesh);
  const double diag = b.diagonal();
  if (diag > options.max_extent_mm || diag < options.min_extent_mm) {
    throw Error("the mesh is " + Num(diag) + " mm across, outside [" + Num(options.min_extent_mm) +
                    ", " + Num(options.max_extent_mm) + "] mm",
                where,
                "check `units:` (mm, m or inch) and the placement scale; the file may be in "
                "other units than you think");
  }
  // Degenerate: repeated index or an area that is zero at float precision of the part.
  const double min_area = 1e-14 * diag * diag;
  int64_t degenerate = 0;
  size_t first_degenerate = 0;
  for (size_t t = 0; t < mesh.triangles.size(); ++t) {
    const Triangle& tri = mesh.triangles[t];
    for (uint32_t v : tri) {
      if (v >= n) {
        throw Error("triangle " + std::to_string(t) + " refers to vertex " + std::to_string(v) +
                        " but the mesh has only " + std::to_string(n) + " vertices",
                    where, "the index buffer is corrupt; re-export the mesh");
      }
    }
    const bool repeated = tri[0] == tri[1] || tri[1] == tri[2] || tri[0] == tri[2];
    if (repeated || TriangleArea(mesh, t) <= min_area) {
      if (degenerate++ == 0) first_degenerate = t;
    }
  }
  if (degenerate > 0) {
    throw Error(std::to_string(degenerate) + " degenerate (zero-area) triangles, the first is " +
                    std::to_string(first_degenerate),
                where,
                "remove them (MeshLab: Remove Zero Area Faces) or import through ReadMesh, which "
                "drops them");
  }
  if (!options.allow_non_manifold) {
    const TopologyStats topo = ComputeTopology(mesh);
    if (topo.non_manifold_edges > 0) {
      throw Error(std::to_string(topo.non_manifold_edges) +
                      " non-manifold edges (shared by more than two triangles)",
                  where,
                  "repair the mesh (MeshLab: Repair non Manifold Edges), or set "
                  "allow_non_manifold: true to accept it");
    }
  }
}

Bounds ComputeBounds(const TriangleMesh& mesh) {
  Bounds b;
  if (mesh.positions.empty()) return b;
  b.lo = b.hi = mesh.positions[0];
  for (const Vec3f& p : mesh.positions) {
    b.lo = b.lo.cwiseMin(p);
    b.hi = b.hi.cwiseMax(p);
  }
  return b;
}

double TriangleArea(const TriangleMesh& mesh, size_t t) {
  const Triangle& tri = mesh.triangles[t];
  const Vec3d a = D(mesh.positions[tri[0]]);
  return 0.5 * (D(mesh.positions[tri[1]]) - a).cross(D(mesh.positions[tri[2]]) - a).norm();
}

double SurfaceArea(const TriangleMesh& mesh) {
  double sum = 0.0;
  for (size_t t = 0; t < mesh.triangles.size(); ++t) sum += TriangleArea(mesh, t);
  return sum;
}

std::vector<uint32_t> WeldByPosition(const TriangleMesh& mesh) {
  std::vector<uint32_t> canon(mesh.positions.size());
  std::unordered_map<PositionKey, uint32_t, PositionKeyHash> first;
  first.reserve(mesh.positions.size());
  for (uint32_t i = 0; i < mesh.positions.size(); ++i) {
    canon[i] = first.try_emplace(KeyOf(mesh.positions[i]), i).first->second;
  }
  return canon;
}

namespace {

// Welded edge -> the triangles using it, with the direction each traverses it.
struct EdgeUse {
  uint32_t t0 = 0, t1 = 0;
  int count = 0;
  bool forward0 = false, forward1 = false;
};

std::unordered_map<uint64_t, EdgeUse> WeldedEdges(const TriangleMesh& mesh,
                                                  const std::vector<uint32_t>& canon) {
  std::unordered_map<uint64_t, EdgeUse> edges;
  edges.reserve(mesh.triangles.size() * 2);
  for (uint32_t t = 0; t < mesh.triangles.size(); ++t) {
    for (int k = 0; k < 3; ++k) {
      const uint32_t a = canon[mesh.triangles[t][k]];
      const uint32_t b = canon[mesh.triangles[t][(k + 1) % 3]];
      if (a == b) continue;
      EdgeUse& e = edges[EdgeKey(a, b)];
      if (e.count == 0) {
        e.t0 = t;
        e.forward0 = a < b;
      } else if (e.count == 1) {
        e.t1 = t;
        e.forward1 = a < b;
      }
      ++e.count;
    }
  }
  return edges;
}

Vec3d FaceNormal(const TriangleMesh& mesh, uint32_t t) {
  const Triangle& tri = mesh.triangles[t];
  const Vec3d a = D(mesh.positions[tri[0]]);
  return (D(mesh.positions[tri[1]]) - a).cross(D(mesh.positions[tri[2]]) - a).normalized();
}

}  // namespace

TopologyStats ComputeTopology(const TriangleMesh& mesh) {
  TopologyStats s;
  const auto edges = WeldedEdges(mesh, WeldByPosition(mesh));
  s.edges = static_cast<int64_t>(edges.size());
  for (const auto& [key, e] : edges) {
    if (e.count == 1) ++s.boundary_edges;
    if (e.count > 2) ++s.non_manifold_edges;
    if (e.count == 2 && e.forward0 == e.forward1) ++s.flipped_edges;
  }
  return s;
}

AreaSampler::AreaSampler(const TriangleMesh& mesh, const std::string& region) : mesh_(&mesh) {
  int32_t id = -1;
  if (!region.empty()) {
    id = mesh.RegionId(region);
    if (id < 0 || mesh.region.empty()) {
      std::string names;
      for (const auto& r : mesh.region_names) names += (names.empty() ? "" : ", ") + r;
      throw Error("the part has no region '" + region + "'", "region",
                  names.empty() ? "this part has no named regions; leave `region` out"
                                : "use one of: " + names);
    }
  }
  double sum = 0.0;
  for (uint32_t t = 0; t < mesh.triangles.size(); ++t) {
    if (id >= 0) {
      const Triangle& tri = mesh.triangles[t];
      if (mesh.region[tri[0]] != id || mesh.region[tri[1]] != id || mesh.region[tri[2]] != id) {
        continue;
      }
    }
    const double a = TriangleArea(mesh, t);
    if (a <= 0) continue;
    sum += a;
    triangles_.push_back(t);
    cumulative_.push_back(sum);
  }
  if (triangles_.empty()) {
    throw Error(
        "no surface to place defects on" + (region.empty() ? "" : " in region '" + region + "'"),
        region.empty() ? "part" : "region", "use a region with triangles in it");
  }
}

SurfacePoint AreaSampler::Sample(Rng& rng) const {
  const double u = rng.Uniform() * cumulative_.back();
  size_t i = std::upper_bound(cumulative_.begin(), cumulative_.end(), u) - cumulative_.begin();
  i = std::min(i, triangles_.size() - 1);
  const uint32_t t = triangles_[i];
  // Uniform barycentric coordinates by the square-root warp (Osada et al. 2002).
  const double r1 = std::sqrt(rng.Uniform()), r2 = rng.Uniform();
  const Vec3d bary(1.0 - r1, r1 * (1.0 - r2), r1 * r2);
  const Triangle& tri = mesh_->triangles[t];
  SurfacePoint p;
  p.triangle = t;
  p.barycentric = bary;
  p.position = bary[0] * D(mesh_->positions[tri[0]]) + bary[1] * D(mesh_->positions[tri[1]]) +
               bary[2] * D(mesh_->positions[tri[2]]);
  Vec3d n = Vec3d::Zero();
  if (!mesh_->normals.empty()) {
    n = bary[0] * D(mesh_->normals[tri[0]]) + bary[1] * D(mesh_->normals[tri[1]]) +
        bary[2] * D(mesh_->normals[tri[2]]);
  }
  p.normal = n.norm() > 1e-12 ? n.normalized() : FaceNormal(*mesh_, t);
  return p;
}

std::vector<Vec3f> AngleWeightedNormals(const TriangleMesh& mesh,
                                        const std::vector<Vec3f>& positions,
                                        const std::vector<uint8_t>& only) {
  std::vector<Vec3d> acc(positions.size(), Vec3d::Zero());
  const bool all = only.empty();
  for (const Triangle& tri : mesh.triangles) {
    if (!all && !only[tri[0]] && !only[tri[1]] && !only[tri[2]]) continue;
    const Vec3d p[3] = {D(positions[tri[0]]), D(positions[tri[1]]), D(positions[tri[2]])};
    const Vec3d fn = (p[1] - p[0]).cross(p[2] - p[0]);
    const double len = fn.norm();
    if (len <= 0) continue;
    const Vec3d unit = fn / len;
    for (int k = 0; k < 3; ++k) {
      const Vec3d e1 = p[(k + 1) % 3] - p[k], e2 = p[(k + 2) % 3] - p[k];
      const double angle = std::atan2(e1.cross(e2).norm(), e1.dot(e2));
      acc[tri[k]] += angle * unit;
    }
  }
  std::vector<Vec3f> out(positions.size(), Vec3f::Zero());
  for (size_t i = 0; i < positions.size(); ++i) {
    if (!all && !only[i]) continue;
    const double len = acc[i].norm();
    out[i] = len > 0 ? (acc[i] / len).cast<float>() : Vec3f(0, 0, 1);
  }
  return out;
}

void RecomputeNormals(TriangleMesh& mesh) {
  mesh.normals = AngleWeightedNormals(mesh, mesh.positions, {});
}

std::vector<SharpEdge> ExtractSharpEdges(const TriangleMesh& mesh, double min_angle_deg,
                                         bool include_boundary) {
  const std::vector<uint32_t> canon = WeldByPosition(mesh);
  const auto edges = WeldedEdges(mesh, canon);
  const double cos_min = std::cos(min_angle_deg * M_PI / 180.0);
  std::vector<std::pair<uint64_t, SharpEdge>> out;
  for (const auto& [key, e] : edges) {
    if (e.count > 2) continue;  // non-manifold: no well-defined fold
    SharpEdge s;
    s.a = static_cast<uint32_t>(key >> 32);
    s.b = static_cast<uint32_t>(key & 0xffffffffu);
    const Vec3d n0 = FaceNormal(mesh, e.t0);
    if (e.count == 1) {
      if (!include_boundary) continue;
      s.boundary = true;
      s.n0 = s.n1 = n0.cast<float>();
      s.dihedral_deg = 90.0f;
      // Outward: away from the triangle's third vertex, within its plane.
      const Vec3d pa = D(mesh.positions[s.a]), pb = D(mesh.positions[s.b]);
      Vec3d out_dir = n0.cross(pb - pa).normalized();
      const Vec3d centroid =
          (D(mesh.positions[mesh.triangles[e.t0][0]]) + D(mesh.positions[mesh.triangles[e.t0][1]]) +
           D(mesh.positions[mesh.triangles[e.t0][2]])) /
          3.0;
      if (out_dir.dot(centroid - pa) > 0) out_dir = -out_dir;
      s.outward = out_dir.cast<float>();
    } else {
      const Vec3d n1 = FaceNormal(mesh, e.t1);
      const double c = std::clamp(n0.dot(n1), -1.0, 1.0);
      if (c > cos_min) continue;
      s.n0 = n0.cast<float>();
      s.n1 = n1.cast<float>();
      s.dihedral_deg = static_cast<float>(std::acos(c) * 180.0 / M_PI);
    }
    out.emplace_back(key, s);
  }
  // Hash-map order is not portable; sort so that edge sampling is deterministic.
  std::sort(out.begin(), out.end(), [](const auto& x, const auto& y) { return x.first < y.first; });
  std::vector<SharpEdge> result;
  result.reserve(out.size());
  for (auto& [k, s] : out) result.push_back(s);
  return result;
}

double MmPerUnit(Units units) {
  switch (units) {
    case Units::kMm:
      return 1.0;
    case Units::kM:
      return 1000.0;
    case Units::kInch:
      return 25.4;
  }
  return 1.0;
}

Units ParseUnits(const std::string& text, const std::string& where) {
  if (text == "mm") return Units::kMm;
  if (text == "m") return Units::kM;
  if (text == "inch" || text == "in") return Units::kInch;
  throw Error("unknown units '" + text + "'", where, "use mm, m or inch");
}

void Placement::Check() const {
  FF_CHECK_OPTION(translation_mm.size() == 3, "translation_mm", "give [x, y, z] in mm");
  FF_CHECK_OPTION(rotation_deg.size() == 3, "rotation_deg", "give [rx, ry, rz] in degrees");
  for (double v : translation_mm) {
    FF_CHECK_OPTION(std::isfinite(v), "translation_mm", "give finite numbers");
  }
  for (double v : rotation_deg) {
    FF_CHECK_OPTION(std::isfinite(v), "rotation_deg", "give finite numbers");
  }
  FF_CHECK_OPTION(scale > 0 && std::isfinite(scale), "scale", "use a positive scale factor");
}

void ApplyPlacement(TriangleMesh& mesh, const Placement& placement) {
  const double k = M_PI / 180.0;
  // x first, then y, then z: R = Rz * Ry * Rx.
  const Eigen::Matrix3d r = (Eigen::AngleAxisd(placement.rotation_deg[2] * k, Vec3d::UnitZ()) *
                             Eigen::AngleAxisd(placement.rotation_deg[1] * k, Vec3d::UnitY()) *
                             Eigen::AngleAxisd(placement.rotation_deg[0] * k, Vec3d::UnitX()))
                                .toRotationMatrix();
  const Vec3d t(placement.translation_mm[0], placement.translation_mm[1],
                placement.translation_mm[2]);
  for (Vec3f& p : mesh.positions) p = (r * (placement.scale * D(p)) + t).cast<float>();
  for (Vec3f& n : mesh.normals) n = (r * D(n)).normalized().cast<float>();
}

void ScaleMesh(TriangleMesh& mesh, double factor) {
  for (Vec3f& p : mesh.positions) p = (factor * D(p)).cast<float>();
}

}  // namespace flawforge::geometry
