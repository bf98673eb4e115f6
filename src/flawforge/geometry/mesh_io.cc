#include "flawforge/geometry/mesh_io.h"

#include <assimp/postprocess.h>
#include <assimp/scene.h>

#include <algorithm>
#include <assimp/Importer.hpp>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <stdexcept>
#include <string>

#include "flawforge/geometry/cad_io.h"
#include "flawforge/geometry/child_read.h"
#include "flawforge/util/error.h"
#include "flawforge/util/file.h"
#include "flawforge/util/log.h"

// Debian builds Assimp with ASSIMP_BUILD_DEBUG, whose ai_assert ends the
// process (print, then abort) when one of its post-processing steps meets
// data it did not expect: a damaged mesh file would kill `flawforge` with
// SIGABRT and no message (found by tests/fuzz/mesh_fuzz.cc). This
// definition takes the place of Assimp's own (the executable's symbol wins
// over the shared library's) and throws instead; Importer::ReadFile catches
// it and returns no scene, so the file is reported as unreadable.
namespace Assimp {
void aiAssertViolation(const char* failed_expression, const char* file, int line);
void aiAssertViolation(const char* failed_expression, const char* file, int line) {
  throw std::runtime_error(std::string("Assimp's check '") + failed_expression + "' failed (" +
                           file + ":" + std::to_string(line) + ")");
}
}  // namespace Assimp

namespace flawforge::geometry {
namespace {

std::string LowerExtension(const std::string& path) {
  std::string ext = std::filesystem::path(path).extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return ext;
}

void AddNode(const aiScene& scene, const aiNode& node, const aiMatrix4x4& parent,
             TriangleMesh& out) {
  const aiMatrix4x4 m = parent * node.mTransformation;
  aiMatrix3x3 nm(m);
  nm.Inverse().Transpose();  // normals transform by the inverse transpose
  for (unsigned k = 0; k < node.mNumMeshes; ++k) {
    const aiMesh& mesh = *scene.mMeshes[node.mMeshes[k]];
    if ((mesh.mPrimitiveTypes & aiPrimitiveType_TRIANGLE) == 0) continue;
    TriangleMesh part;
    part.positions.reserve(mesh.mNumVertices);
    for (unsigned i = 0; i < mesh.mNumVertices; ++i) {
      const aiVector3D p = m * mesh.mVertices[i];
      part.positions.emplace_back(p.x, p.y, p.z);
    }
    if (mesh.HasNormals()) {
      for (unsigned i = 0; i < mesh.mNumVertices; ++i) {
        aiVector3D n = nm * mesh.mNormals[i];
        n.Normalize();
        part.normals.emplace_back(n.x, n.y, n.z);
      }
    }
    if (mesh.HasTextureCoords(0)) {
      for (unsigned i = 0; i < mesh.mNumVertices; ++i) {
        part.uvs.emplace_back(mesh.mTextureCoords[0][i].x, mesh.mTextureCoords[0][i].y);
      }
    }
    for (unsigned f = 0; f < mesh.mNumFaces; ++f) {
      const aiFace& face = mesh.mFaces[f];
      if (face.mNumIndices != 3) continue;
      part.triangles.push_back({face.mIndices[0], face.mIndices[1], face.mIndices[2]});
    }
    const std::string name = mesh.mName.length > 0 ? std::string(mesh.mName.C_Str())
                                                   : "mesh" + std::to_string(node.mMeshes[k]);
    part.AddRegion(name);
    out.Append(part);
  }
  for (unsigned c = 0; c < node.mNumChildren; ++c) AddNode(scene, *node.mChildren[c], m, out);
}

std::string F(float v) {
  char buf[32];
  std::snprintf(buf, sizeof(buf), "%.9g", static_cast<double>(v));
  return buf;
}

// Assimp 5.2's PLY reader loops forever on a header without its
// end_header line (found by tests/fuzz/mesh_fuzz.cc), so a file that starts
// as a PLY must have one, whatever its extension (Assimp also picks readers
// by content).
void CheckPlyHeader(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::string head(1 << 16, '\0');
  in.read(head.data(), static_cast<std::streamsize>(head.size()));
  head.resize(static_cast<size_t>(in.gcount()));
  if (head.compare(0, 3, "ply") != 0) return;
  size_t at = 0;
  while ((at = head.find("end_header", at)) != std::string::npos) {
    const bool line_start = at > 0 && (head[at - 1] == '\n' || head[at - 1] == '\r');
    const size_t after = at + std::string("end_header").size();
    const bool line_end = after < head.size() && (head[after] == '\n' || head[after] == '\r');
    if (line_start && line_end) return;
    at = after;
  }
  throw Error("the PLY file's header has no end_header line (in its first 64 KiB)", path,
              "give a complete PLY file (export it again), or an STL, OBJ or glTF");
}

}  // namespace

void MeshReadOptions::Check() const {
  FF_CHECK_OPTION(crease_angle_deg >= 0 && crease_angle_deg <= 180, "crease_angle_deg",
                  "use an angle in [0, 180] degrees");
  // Below 0.1 µm a part of centimetres takes billions of triangles; above
  // 100 mm nothing curved is left.
  FF_CHECK_OPTION(chord_deflection_mm >= 1e-4 && chord_deflection_mm <= 100.0,
                  "chord_deflection_mm",
                  "use a distance in [0.0001, 100] mm (0.01 suits parts of centimetres)");
  FF_CHECK_OPTION(angular_deflection_deg >= 0.1 && angular_deflection_deg <= 90.0,
                  "angular_deflection_deg", "use an angle in [0.1, 90] degrees");
  check.Check();
}

namespace {

// ReadMesh in this process, through Assimp.
TriangleMesh ImportMesh(const std::string& path, const MeshReadOptions& options) {
  Assimp::Importer importer;
  importer.SetPropertyBool(AI_CONFIG_PP_FD_REMOVE, true);
  importer.SetPropertyInteger(AI_CONFIG_PP_SBP_REMOVE,
                              aiPrimitiveType_POINT | aiPrimitiveType_LINE);
  importer.SetPropertyFloat(AI_CONFIG_PP_GSN_MAX_SMOOTHING_ANGLE,
                            static_cast<float>(options.crease_angle_deg));
  unsigned flags = aiProcess_Triangulate | aiProcess_JoinIdenticalVertices |
                   aiProcess_GenSmoothNormals | aiProcess_FindDegenerates | aiProcess_SortByPType;
  // STL stores one flat normal per facet; smooth ones with creases are what a
  // renderer needs, so they are regenerated.
  if (LowerExtension(path) == ".stl") flags |= aiProcess_ForceGenNormals;
  const aiScene* scene = importer.ReadFile(path, flags);
  if (scene == nullptr || scene->mRootNode == nullptr) {
    throw Error("cannot read the mesh: " + std::string(importer.GetErrorString()), path,
                "give an STL, OBJ, PLY or glTF/GLB file that opens in a mesh viewer");
  }
  if ((scene->mFlags & AI_SCENE_FLAGS_INCOMPLETE) != 0 && scene->mNumMeshes == 0) {
    throw Error("the file holds no mesh (incomplete scene)", path,
                "export the part's surface as triangles");
  }
  TriangleMesh mesh;
  AddNode(*scene, *scene->mRootNode, aiMatrix4x4(), mesh);
  if (mesh.normals.size() != mesh.positions.size()) {
    mesh.normals.clear();
    RecomputeNormals(mesh);
  }
  ScaleMesh(mesh, MmPerUnit(options.units));
  Validate(mesh, path, options.check);
  FF_LOG(Debug) << "read " << path << ": " << mesh.num_vertices() << " vertices, "
                << mesh.num_triangles() << " triangles";
  return mesh;
}

}  // namespace

TriangleMesh ReadMesh(const std::string& path, const MeshReadOptions& options) {
  if (IsCadPath(path)) return ReadCad(path, options);
  options.Check();
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec)) {
    throw Error("mesh file not found", path,
                "check the path (relative paths are from the "
                "working directory)");
  }
  CheckPlyHeader(path);
  // Assimp's importers can corrupt the heap or fail an assertion on a
  // malformed file (tests/fuzz/mesh_fuzz.cc found both), so they run in a
  // child process.
  const std::string key =
      "mesh|" + FileIdentity(path) + "|" + std::to_string(static_cast<int>(options.units)) + "|" +
      std::to_string(options.crease_angle_deg) + "|" + std::to_string(options.check.max_extent_mm) +
      "|" + std::to_string(options.check.min_extent_mm) + "|" +
      std::to_string(options.check.max_triangles) + "|" +
      std::to_string(static_cast<int>(options.check.allow_non_manifold));
  return ReadInChildProcess(
      path, "Assimp's importer",
      "the file is malformed: check it in a mesh viewer and export it again (STL, OBJ, PLY or "
      "glTF)",
      key, [&] { return ImportMesh(path, options); });
}

void WriteMesh(const std::string& path, const TriangleMesh& mesh) {
  const std::string ext = LowerExtension(path);
  const size_t n = mesh.positions.size();
  const bool has_n = mesh.normals.size() == n, has_uv = mesh.uvs.size() == n;
  const bool has_gt = mesh.defect_depth_um.size() == n && mesh.defect_id.size() == n;
  std::string out;
  out.reserve(n * 80 + mesh.triangles.size() * 30);
  if (ext == ".ply") {
    out += "ply\nformat ascii 1.0\ncomment flawforge mesh, units mm\n";
    out += "element vertex " + std::to_string(n) + "\n";
    out += "property float x\nproperty float y\nproperty float z\n";
    if (has_n) out += "property float nx\nproperty float ny\nproperty float nz\n";
    if (has_uv) out += "property float s\nproperty float t\n";
    if (has_gt) out += "property float defect_depth_um\nproperty int defect_id\n";
    out += "element face " + std::to_string(mesh.triangles.size()) + "\n";
    out += "property list uchar uint vertex_indices\nend_header\n";
    for (size_t i = 0; i < n; ++i) {
      const Vec3f& p = mesh.positions[i];
      out += F(p.x()) + " " + F(p.y()) + " " + F(p.z());
      if (has_n) {
        out += " " + F(mesh.normals[i].x()) + " " + F(mesh.normals[i].y()) + " " +
               F(mesh.normals[i].z());
      }
      if (has_uv) out += " " + F(mesh.uvs[i].x()) + " " + F(mesh.uvs[i].y());
      if (has_gt) {
        out += " " + F(mesh.defect_depth_um[i]) + " " + std::to_string(mesh.defect_id[i]);
      }
      out += "\n";
    }
    for (const Triangle& t : mesh.triangles) {
      out += "3 " + std::to_string(t[0]) + " " + std::to_string(t[1]) + " " + std::to_string(t[2]) +
             "\n";
    }
  } else if (ext == ".obj") {
    out += "# flawforge mesh, units mm\n";
    for (const Vec3f& p : mesh.positions) {
      out += "v " + F(p.x()) + " " + F(p.y()) + " " + F(p.z()) + "\n";
    }
    if (has_uv) {
      for (const Vec2f& t : mesh.uvs) out += "vt " + F(t.x()) + " " + F(t.y()) + "\n";
    }
    if (has_n) {
      for (const Vec3f& v : mesh.normals) {
        out += "vn " + F(v.x()) + " " + F(v.y()) + " " + F(v.z()) + "\n";
      }
    }
    for (const Triangle& t : mesh.triangles) {
      out += "f";
      for (uint32_t v : t) {
        const std::string i = std::to_string(v + 1);  // OBJ indices are 1-based
        out += " " + i;
        if (has_uv || has_n) out += "/" + (has_uv ? i : "");
        if (has_n) out += "/" + i;
      }
      out += "\n";
    }
  } else {
    throw Error("cannot write a mesh as '" + ext + "'", path, "use a .ply or .obj file name");
  }
  WriteFileAtomic(path, out);
}

}  // namespace flawforge::geometry
