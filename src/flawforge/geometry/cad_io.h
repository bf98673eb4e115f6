// CAD files: STEP (AP203/AP214/AP242) and IGES through Open CASCADE,
// tessellated into a TriangleMesh with one region per face.
//
//   part: {type: mesh, path: bracket.step, chord_deflection_mm: 0.005}
//
// Only this header's implementation (cad_io.cc) includes Open CASCADE.
#pragma once

#include <string>

#include "flawforge/geometry/mesh.h"
#include "flawforge/geometry/mesh_io.h"

namespace flawforge::geometry {

// True for the extensions ReadCad reads: .step, .stp, .iges, .igs (any case).
bool IsCadPath(const std::string& path);

// Reads a STEP or IGES file (by extension) and tessellates its faces at
// `options.chord_deflection_mm` and `options.angular_deflection_deg`
// (BRepMesh_IncrementalMesh). Lengths are converted from the file's unit to
// mm. Loose faces (IGES trimmed surfaces) are sewn first, so that shared edges
// get shared vertices. Each face becomes a region: the name the file gives
// the face (STEP ADVANCED_FACE name, IGES entity name), else `face_<i>` with
// i the face's 0-based index in the file's shape; faces with the same name
// form one region. Vertex normals are the exact surface normals; faces are
// creases (vertices duplicated per face). The result passes Validate with
// `options.check`. Throws flawforge::Error (what, the path, how to fix) for a
// missing, unreadable, truncated or empty file, a file with no faces, units
// other than mm in `options`, and meshing failures.
TriangleMesh ReadCad(const std::string& path, const MeshReadOptions& options = {});

}  // namespace flawforge::geometry
