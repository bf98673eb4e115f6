// Local mesh refinement around defects.
#pragma once

#include <cstdint>
#include <vector>

#include "flawforge/geometry/mesh.h"

namespace flawforge::geometry {

// A ball that must be finely meshed.
struct RefineBall {
  // Centre, mm.
  Vec3d center = Vec3d::Zero();
  // Radius, mm.
  double radius_mm = 0.0;
};

// Splits triangles touching any ball until all their edges are at most
// `max_edge_mm`, leaving the rest of the mesh as it was. Longest-edge
// bisection with conforming closure (Rivara): a triangle with any split edge
// also splits its longest edge, so shapes stay bounded, and edges are matched
// by welded position, so a mesh watertight before (creases included) stays
// watertight. New vertices interpolate normals, UVs and regions. Unchanged
// triangles keep their index; a split triangle's first child takes its slot.
// Throws flawforge::Error if the mesh would exceed `max_triangles`.
void RefineLocally(TriangleMesh& mesh, const std::vector<RefineBall>& balls, double max_edge_mm,
                   int max_levels = 24, int64_t max_triangles = 50'000'000);

}  // namespace flawforge::geometry
