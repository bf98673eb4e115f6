// Route-2 defects: the mesh is refined locally and its vertices displaced
// inward (the paper's §3.1 method). A defect type is one file plus one
// registration line, as in surface/defects.h:
//
//   FF_REGISTER_DEFECT3D_MODEL("dent", MakeDentModel);
//
// Recipe (siblings of `part:`):
//   defects:
//     - {type: dent, count: 2, region: suction_side, depth_um: {uniform: [20, 80]}}
//     - {type: nick, depth_um: 50, radius_mm: 0.3}
//   refine: {max_edge_um: 20, margin_mm: 0.1}
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "flawforge/geometry/mesh.h"
#include "flawforge/geometry/refine.h"
#include "flawforge/recipe/dict.h"
#include "flawforge/recipe/distribution.h"
#include "flawforge/util/registry.h"
#include "flawforge/util/rng.h"

namespace flawforge::geometry {

// Depths below this (µm) do not count toward a defect's area.
inline constexpr double kMinDefectDepthUm = 0.05;

// A tangent frame at a surface point: t, b, n right-handed, n the outward normal.
struct LocalFrame {
  Vec3d origin = Vec3d::Zero();
  Vec3d t = Vec3d::UnitX(), b = Vec3d::UnitY(), n = Vec3d::UnitZ();
  // (u, v, w) of `p` in this frame, mm.
  Vec3d ToLocal(const Vec3d& p) const {
    const Vec3d d = p - origin;
    return {d.dot(t), d.dot(b), d.dot(n)};
  }
  // The frame rotated by `angle_rad` about n.
  LocalFrame Rotated(double angle_rad) const;
  // Whether a vertex at local (u, v, w) with normal `normal` belongs to the
  // surface this frame is tangent to (not the far side of a thin wall).
  bool Faces(const Vec3d& local, const Vec3d& normal, double reach_mm) const {
    return normal.dot(n) > 0.3 && std::abs(local.z()) < reach_mm;
  }
};
// A frame at `point`: t is world x projected onto the tangent plane (world y
// where x is nearly normal).
LocalFrame FrameAt(const Vec3d& point, const Vec3d& normal);

// Where an instance goes.
struct DefectSite {
  // The frame at the chosen point (origin on the surface).
  LocalFrame frame;
  // For edge sites: the adjacent face normals and the edge's direction.
  Vec3d n0 = Vec3d::UnitZ(), n1 = Vec3d::UnitZ(), edge_dir = Vec3d::UnitX();
  // For boundary-edge sites: the outward in-surface direction (else zero).
  Vec3d outward = Vec3d::Zero();
};

// One drawn instance: its footprint and its depth as a function of position.
class DefectShape3d {
 public:
  virtual ~DefectShape3d() = default;
  // Depth below the undamaged surface (µm, >= 0) at an undisplaced vertex
  // position `p` with smooth normal `n`; 0 outside the footprint.
  virtual double DepthUm(const Vec3d& p, const Vec3d& n) const = 0;
  // Unit direction the vertex moves against (its outward normal by default).
  virtual Vec3d Direction(const Vec3d& n) const { return n; }

  // Balls covering the footprint (refined, and the only place DepthUm is asked).
  std::vector<RefineBall> footprint;
  // The drawn parameters (recorded per instance).
  nlohmann::json params = nlohmann::json::object();
  // Centre of the instance on the surface, mm.
  Vec3d center = Vec3d::Zero();
};

// How instances are placed.
enum class SiteKind { kArea, kSharpEdge };

// A defect type: draws instances from its options.
class Defect3dModel {
 public:
  virtual ~Defect3dModel() = default;
  // Draws one instance at `site`; const and a pure function of (options, site, rng).
  virtual std::unique_ptr<DefectShape3d> Draw(const DefectSite& site, Rng& rng) const = 0;
  // Where instances go: uniform by area, or on sharp edges.
  virtual SiteKind site_kind() const { return SiteKind::kArea; }
  // For edge sites: the smallest fold that counts as a sharp edge, degrees.
  virtual double min_edge_angle_deg() const { return 30.0; }
};

// Builds a model from its recipe item (reads every key it uses, checks via dict.Checked()).
using Defect3dFactory = std::function<std::unique_ptr<Defect3dModel>(const recipe::Dict& dict)>;
// Registers a type (from a static initialiser, via FF_REGISTER_DEFECT3D_MODEL;
// `where` is that line). A type registered twice is an error at first use
// (util/registry.h).
bool RegisterDefect3dModel(const std::string& type, Defect3dFactory factory,
                           const RegistrationSite& where = {});
// Registered type names, sorted.
std::vector<std::string> Defect3dModelNames();

// One item of `defects:`.
struct Defect3dEntry {
  // Registered type name.
  std::string type;
  // Instances per sample (rounded; negative draws give 0).
  recipe::Distribution count = 1.0;
  // Region to place instances in (empty: anywhere on the part).
  std::string region;
  // The model drawing the instances.
  std::shared_ptr<const Defect3dModel> model;
};

// How finely the mesh is refined around defects.
struct RefineOptions {
  // Longest edge inside a defect footprint, µm (0: from pixel_footprint_um).
  double max_edge_um = 0.0;
  // Size of one pixel on the part, µm; with vertices_per_pixel gives max_edge_um.
  double pixel_footprint_um = 0.0;
  // Vertices per pixel footprint along a line.
  double vertices_per_pixel = 3.0;
  // Refine this far beyond each footprint, mm.
  double margin_mm = 0.1;
  // Most bisection levels.
  int max_levels = 24;
  // Most triangles the refined mesh may have.
  int64_t max_triangles = 20'000'000;
  // The edge bound in mm (20 µm if neither max_edge_um nor pixel_footprint_um is set).
  double MaxEdgeMm() const;
  void Check() const;
};

// The `defects:` list and `refine:` options.
struct DefectSet3d {
  std::vector<Defect3dEntry> entries;
  RefineOptions refine;
};

// Reads one `defects:` item: `type` (required, registered), `count`, `region`,
// and the model's keys.
Defect3dEntry ParseDefect3dEntry(const recipe::Dict& dict);
// Reads `defects:` and `refine:` from the mapping holding them.
DefectSet3d ParseDefects3d(const recipe::Dict& dict);

// What was made: one record per instance (its id is its index).
struct Defect3dRecord {
  std::string type;
  // The drawn parameters.
  nlohmann::json params;
  // Centre on the undamaged surface, mm.
  Vec3d center = Vec3d::Zero();
  // Deepest vertex displacement, µm.
  double max_depth_um = 0.0;
  // Area of displaced surface deeper than kMinDefectDepthUm, mm².
  double area_mm2 = 0.0;
};

// Draws the instances of `set` for sample `index` (positions from stream
// kPlacement, shapes from kDefect, forked per entry and instance), refines the
// mesh around them, displaces vertices and fills the mesh's per-vertex ground
// truth (deepest instance wins where they overlap). Normals are updated where
// the surface moved. Coincident vertices (creases) move together.
std::vector<Defect3dRecord> ApplyDefects(TriangleMesh& mesh, const DefectSet3d& set, uint64_t seed,
                                         uint64_t index);

// Lower-level: refines and displaces for already drawn shapes (ids 0..n-1).
std::vector<Defect3dRecord> ApplyShapes(TriangleMesh& mesh,
                                        const std::vector<std::unique_ptr<DefectShape3d>>& shapes,
                                        const std::vector<std::string>& types,
                                        const RefineOptions& refine);

}  // namespace flawforge::geometry

#define FF_REGISTER_DEFECT3D_CONCAT2(a, b) a##b
#define FF_REGISTER_DEFECT3D_CONCAT(a, b) FF_REGISTER_DEFECT3D_CONCAT2(a, b)
#define FF_REGISTER_DEFECT3D_MODEL(type, factory)                                         \
  [[maybe_unused]] static const bool FF_REGISTER_DEFECT3D_CONCAT(ff_defect3d_registered_, \
                                                                 __LINE__) =              \
      ::flawforge::geometry::RegisterDefect3dModel(type, factory, FF_REGISTRATION_SITE)
