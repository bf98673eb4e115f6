// Mesh files: import through Assimp (STL ASCII/binary, OBJ, PLY, glTF/GLB and
// whatever else Assimp reads) or, for STEP and IGES, through Open CASCADE
// (cad_io.h); export to PLY or OBJ for debugging and for comparisons in Blender.
#pragma once

#include <string>

#include "flawforge/geometry/mesh.h"

namespace flawforge::geometry {

// How to read a mesh file.
struct MeshReadOptions {
  // Units the file's coordinates are in; converted to mm. Must stay kMm for
  // STEP and IGES, which carry their own length unit.
  Units units = Units::kMm;
  // Where normals are computed (files without normals, and STL whose facet
  // normals are flat), faces meeting at more than this angle keep a crease, degrees.
  double crease_angle_deg = 30.0;
  // STEP/IGES: largest distance between a triangle and the exact surface, mm.
  double chord_deflection_mm = 0.01;
  // STEP/IGES: largest angle between the normals at the ends of a triangle
  // edge on a curved face, degrees.
  double angular_deflection_deg = 10.0;
  // Limits checked after reading.
  MeshCheckOptions check;
  void Check() const;
};

// Reads `path` into one mesh (all meshes of the file, node transforms applied,
// each Assimp mesh a region named after it). Triangulates, joins identical
// vertices, drops degenerate triangles, points and lines, keeps UVs (channel
// 0) where present, and validates. Throws flawforge::Error naming the path and
// Assimp's message for a missing, unreadable or unsupported file. A STEP or
// IGES file (IsCadPath) is read by ReadCad instead.
TriangleMesh ReadMesh(const std::string& path, const MeshReadOptions& options = {});

// Writes `mesh` to `path`, format from the extension: ".ply" (ASCII, with
// normals, UVs and the defect ground truth as extra vertex properties) or
// ".obj" (v/vt/vn; the safer choice for Blender, whose PLY importer drops
// custom normals). Atomic (temp + rename); throws flawforge::Error on failure.
void WriteMesh(const std::string& path, const TriangleMesh& mesh);

}  // namespace flawforge::geometry
