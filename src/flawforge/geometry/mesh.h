// The triangle mesh that route 2 displaces and renders.
//
// Flat arrays, so the Embree scene can share or copy them without conversion:
// positions and normals are float xyz in millimetres (the part's frame), UVs
// float, triangles three uint32 indices counter-clockwise seen from outside
// (the geometric normal (b - a) x (c - a) points out of the material).
// Sharp creases are made of duplicated vertices with the same position and
// different normals; topology queries (watertightness, manifoldness, sharp
// edges) therefore weld vertices by exact position first.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "flawforge/util/rng.h"

namespace flawforge::geometry {

using Vec2f = Eigen::Vector2f;
using Vec3f = Eigen::Vector3f;
using Vec3d = Eigen::Vector3d;
using Triangle = std::array<uint32_t, 3>;

// A triangle mesh with per-vertex attributes and defect ground truth.
struct TriangleMesh {
  // Vertex positions, mm.
  std::vector<Vec3f> positions;
  // Unit vertex normals pointing out of the material (same size as positions, or empty).
  std::vector<Vec3f> normals;
  // Texture coordinates (same size as positions, or empty).
  std::vector<Vec2f> uvs;
  // Vertex indices, counter-clockwise seen from outside.
  std::vector<Triangle> triangles;
  // Per-vertex region id, an index into region_names (same size as positions, or empty).
  std::vector<int32_t> region;
  // Names of the regions ("suction_side", "platform", ...).
  std::vector<std::string> region_names;
  // Per-vertex defect depth below the undamaged surface, µm (0 where undamaged).
  std::vector<float> defect_depth_um;
  // Per-vertex defect instance id, -1 where undamaged.
  std::vector<int32_t> defect_id;

  size_t num_vertices() const { return positions.size(); }
  size_t num_triangles() const { return triangles.size(); }
  // Raw float xyz arrays for a renderer (3 floats per vertex).
  const float* position_data() const { return positions.empty() ? nullptr : positions[0].data(); }
  const float* normal_data() const { return normals.empty() ? nullptr : normals[0].data(); }
  // Raw uint32 index array (3 per triangle).
  const uint32_t* index_data() const { return triangles.empty() ? nullptr : triangles[0].data(); }

  // Id of region `name`, or -1 if the mesh has no such region.
  int32_t RegionId(const std::string& name) const;
  // Id of region `name`, adding it to region_names if new (and sizing `region`).
  int32_t AddRegion(const std::string& name);
  // Sizes defect_depth_um / defect_id to the vertex count (0 / -1), keeping values.
  void EnsureDefectArrays();
  // Appends `other` (its regions are merged by name).
  void Append(const TriangleMesh& other);
};

// Limits for Validate().
struct MeshCheckOptions {
  // Largest allowed bounding-box diagonal, mm (larger usually means wrong units).
  double max_extent_mm = 1.0e4;
  // Smallest allowed bounding-box diagonal, mm.
  double min_extent_mm = 1.0e-2;
  // Most triangles accepted.
  int64_t max_triangles = 50'000'000;
  // Accept edges shared by more than two triangles.
  bool allow_non_manifold = false;
  void Check() const;
};

// Throws a flawforge::Error (what, `where`, how to fix) for an empty mesh,
// attribute arrays of the wrong size, NaN/inf positions or normals,
// out-of-range indices, degenerate triangles, an absurd size or triangle count,
// and (unless allowed) non-manifold edges.
void Validate(const TriangleMesh& mesh, const std::string& where,
              const MeshCheckOptions& options = {});

// An axis-aligned box, mm.
struct Bounds {
  Vec3f lo = Vec3f::Constant(0.0f);
  Vec3f hi = Vec3f::Constant(0.0f);
  Vec3f extent() const { return hi - lo; }
  float diagonal() const { return extent().norm(); }
};
// Bounding box of the positions (zero box for an empty mesh).
Bounds ComputeBounds(const TriangleMesh& mesh);

// Area of triangle `t`, mm².
double TriangleArea(const TriangleMesh& mesh, size_t t);
// Total surface area, mm².
double SurfaceArea(const TriangleMesh& mesh);

// For each vertex, the smallest index of a vertex at exactly the same position
// (so duplicated crease vertices map to one id).
std::vector<uint32_t> WeldByPosition(const TriangleMesh& mesh);

// Edge topology after welding by position.
struct TopologyStats {
  // Edges with one adjacent triangle.
  int64_t boundary_edges = 0;
  // Edges with more than two adjacent triangles.
  int64_t non_manifold_edges = 0;
  // Interior edges whose two triangles traverse them in the same direction
  // (inconsistent orientation).
  int64_t flipped_edges = 0;
  // Total distinct edges.
  int64_t edges = 0;
  bool watertight() const { return boundary_edges == 0 && non_manifold_edges == 0; }
};
// Counts boundary, non-manifold and inconsistently oriented edges.
TopologyStats ComputeTopology(const TriangleMesh& mesh);

// A point on the surface.
struct SurfacePoint {
  // Position, mm.
  Vec3d position = Vec3d::Zero();
  // Interpolated unit vertex normal (the smooth undamaged normal).
  Vec3d normal = Vec3d::UnitZ();
  // Triangle the point lies in.
  uint32_t triangle = 0;
  // Barycentric coordinates of the point in that triangle (weights of a, b, c).
  Vec3d barycentric = Vec3d(1, 0, 0);
};

// Draws points uniformly by area, over the whole mesh or within one region
// (triangles whose three vertices are in it).
class AreaSampler {
 public:
  // `region` empty: the whole mesh. Throws flawforge::Error if the region is
  // unknown or has no area.
  explicit AreaSampler(const TriangleMesh& mesh, const std::string& region = {});
  // One point, uniform by area.
  SurfacePoint Sample(Rng& rng) const;
  // Area the sampler covers, mm².
  double area() const { return cumulative_.empty() ? 0.0 : cumulative_.back(); }

 private:
  const TriangleMesh* mesh_;
  std::vector<uint32_t> triangles_;
  std::vector<double> cumulative_;
};

// Recomputes unit vertex normals as the angle-weighted mean of the incident
// triangles' normals (Thürmer & Wüthrich 1998). Vertices are not welded, so
// creases made of duplicated vertices stay sharp.
void RecomputeNormals(TriangleMesh& mesh);
// Angle-weighted normals of `positions` with `mesh`'s triangles, for the
// vertices flagged in `only` (others left zero); the fast path for local updates.
std::vector<Vec3f> AngleWeightedNormals(const TriangleMesh& mesh,
                                        const std::vector<Vec3f>& positions,
                                        const std::vector<uint8_t>& only);

// An edge where the surface folds by more than a threshold (or an open boundary).
struct SharpEdge {
  // End vertices (indices into the mesh).
  uint32_t a = 0, b = 0;
  // Unit normals of the adjacent triangles (n1 == n0 on a boundary edge).
  Vec3f n0 = Vec3f::UnitZ(), n1 = Vec3f::UnitZ();
  // Outward in-surface direction perpendicular to the edge, for boundary edges (else zero).
  Vec3f outward = Vec3f::Zero();
  // Angle between the two triangle normals, degrees (90 for a boundary edge).
  float dihedral_deg = 0.0f;
  bool boundary = false;
};
// Edges whose adjacent triangle normals differ by more than `min_angle_deg`;
// boundary edges too when `include_boundary`. Topology is welded by position.
std::vector<SharpEdge> ExtractSharpEdges(const TriangleMesh& mesh, double min_angle_deg,
                                         bool include_boundary = true);

// Length units of an input mesh.
enum class Units { kMm, kM, kInch };
// Millimetres per unit.
double MmPerUnit(Units units);
// Parses "mm", "m" or "inch"; throws flawforge::Error naming `where` otherwise.
Units ParseUnits(const std::string& text, const std::string& where);

// Where a part sits in the world: scale, then rotate (x, then y, then z, about
// the origin), then translate.
struct Placement {
  // Translation, mm.
  std::vector<double> translation_mm = {0.0, 0.0, 0.0};
  // Rotation angles about x, y and z, degrees (applied in that order).
  std::vector<double> rotation_deg = {0.0, 0.0, 0.0};
  // Uniform scale factor.
  double scale = 1.0;
  void Check() const;
};
// Applies `placement` to positions and normals in place.
void ApplyPlacement(TriangleMesh& mesh, const Placement& placement);
// Scales positions by `factor` (e.g. MmPerUnit); normals are unchanged.
void ScaleMesh(TriangleMesh& mesh, double factor);

}  // namespace flawforge::geometry
