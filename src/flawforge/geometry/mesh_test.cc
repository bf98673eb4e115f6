#include "flawforge/geometry/mesh.h"

#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <limits>

#include "flawforge/geometry/mesh_io.h"
#include "flawforge/geometry/parts.h"
#include "flawforge/testing/test_util.h"
#include "flawforge/util/error.h"

namespace flawforge::geometry {
namespace {

// A unit tetrahedron, outward-oriented.
TriangleMesh Tetra() {
  TriangleMesh m;
  m.positions = {{0, 0, 0}, {10, 0, 0}, {0, 10, 0}, {0, 0, 10}};
  m.triangles = {{0, 2, 1}, {0, 1, 3}, {0, 3, 2}, {1, 2, 3}};
  RecomputeNormals(m);
  return m;
}

std::string ErrorText(const TriangleMesh& m) {
  try {
    Validate(m, "part.stl");
  } catch (const Error& e) {
    EXPECT_EQ(e.where(), "part.stl");
    EXPECT_FALSE(e.fix().empty());
    return e.what_text();
  }
  return "";
}

TEST(MeshValidateTest, ReportsEachProblem) {
  EXPECT_EQ(ErrorText(Tetra()), "");
  EXPECT_NE(ErrorText(TriangleMesh()).find("empty"), std::string::npos);
  TriangleMesh nan = Tetra();
  nan.positions[2].y() = std::numeric_limits<float>::quiet_NaN();
  EXPECT_NE(ErrorText(nan).find("NaN"), std::string::npos);
  TriangleMesh index = Tetra();
  index.triangles[1][2] = 7;
  EXPECT_NE(ErrorText(index).find("refers to vertex 7"), std::string::npos);
  TriangleMesh degenerate = Tetra();
  degenerate.triangles.push_back({0, 1, 1});
  EXPECT_NE(ErrorText(degenerate).find("degenerate"), std::string::npos);
  TriangleMesh huge = Tetra();
  ScaleMesh(huge, 1000.0);  // 10 m read as mm
  EXPECT_NE(ErrorText(huge).find("mm across"), std::string::npos);
  TriangleMesh fin = Tetra();
  fin.positions.push_back({5, 5, -5});
  fin.triangles.push_back({0, 1, 4});  // a third face on edge 0-1
  fin.normals.clear();
  EXPECT_NE(ErrorText(fin).find("non-manifold"), std::string::npos);
  MeshCheckOptions few;
  few.max_triangles = 3;
  try {
    Validate(Tetra(), "part.stl", few);
    ADD_FAILURE() << "no error for 4 triangles > max_triangles = 3";
  } catch (const Error& e) {
    EXPECT_NE(e.what_text().find("max_triangles = 3"), std::string::npos) << e.Format();
  }
  TriangleMesh bad_size = Tetra();
  bad_size.uvs.resize(2);
  EXPECT_NE(ErrorText(bad_size).find("uv array"), std::string::npos);
}

TEST(MeshTest, TopologyAreaBounds) {
  const TriangleMesh t = Tetra();
  const TopologyStats s = ComputeTopology(t);
  EXPECT_TRUE(s.watertight());
  EXPECT_EQ(s.flipped_edges, 0);
  EXPECT_EQ(s.edges, 6);
  EXPECT_NEAR(SurfaceArea(t), 3 * 50 + 0.5 * 10 * 10 * std::sqrt(3.0), 1e-3);
  EXPECT_EQ(ComputeBounds(t).hi, Vec3f(10, 10, 10));
}

TEST(MeshTest, UnitsAndPlacement) {
  EXPECT_EQ(MmPerUnit(ParseUnits("inch", "x")), 25.4);
  EXPECT_EQ(MmPerUnit(ParseUnits("m", "x")), 1000.0);
  EXPECT_THROW(ParseUnits("furlong", "x"), Error);
  TriangleMesh m = Tetra();
  ScaleMesh(m, MmPerUnit(Units::kInch));
  EXPECT_NEAR(m.positions[1].x(), 254.0f, 1e-4);
  Placement p;
  p.rotation_deg = {0, 0, 90};
  p.translation_mm = {1, 2, 3};
  p.scale = 2;
  TriangleMesh q = Tetra();
  ApplyPlacement(q, p);
  // (10, 0, 0) -> scale 20 -> rotate z 90° -> (0, 20, 0) -> + (1, 2, 3).
  EXPECT_NEAR((q.positions[1] - Vec3f(1, 22, 3)).norm(), 0, 1e-4);
  // The face normal of the bottom face (-z) stays -z under a z rotation.
  EXPECT_NEAR(SurfaceArea(q), 4 * SurfaceArea(Tetra()), 1e-2);
  Placement bad;
  bad.scale = -1;
  EXPECT_THROW(bad.Check(), Error);
}

TEST(MeshTest, AreaSamplingIsUniform) {
  // A plate of 2 x 2 cells with very unequal triangle sizes within each cell
  // would bias a per-triangle sampler; check chi-square over 10 x 10 cells.
  PlateOptions o;
  o.width_mm = 10;
  o.height_mm = 10;
  o.edge_length_mm = 3.4;  // 3 x 3 grid, cells don't align with the histogram
  const TriangleMesh m = MakePlate(o);
  AreaSampler s(m);
  EXPECT_NEAR(s.area(), 100.0, 1e-3);
  Rng rng(5, 0, Stream::kPlacement);
  const int kN = 50000, kCells = 10;
  std::vector<int> hist(kCells * kCells, 0);
  for (int i = 0; i < kN; ++i) {
    const SurfacePoint p = s.Sample(rng);
    const int cx = std::clamp(static_cast<int>((p.position.x() + 5) / 10 * kCells), 0, kCells - 1);
    const int cy = std::clamp(static_cast<int>((p.position.y() + 5) / 10 * kCells), 0, kCells - 1);
    ++hist[cy * kCells + cx];
  }
  double chi2 = 0;
  const double expected = static_cast<double>(kN) / (kCells * kCells);
  for (int h : hist) chi2 += (h - expected) * (h - expected) / expected;
  // 99 dof: the 99.9% quantile is about 148.
  EXPECT_LT(chi2, 148.0);
  EXPECT_THROW(AreaSampler(m, "nowhere"), Error);
}

TEST(MeshTest, SharpEdgesOfABox) {
  PlateOptions o;
  o.width_mm = 4;
  o.height_mm = 2;
  o.thickness_mm = 1;
  o.edge_length_mm = 1;
  const TriangleMesh box = MakePlate(o);
  const auto edges = ExtractSharpEdges(box, 30.0);
  double len = 0;
  for (const SharpEdge& e : edges) {
    EXPECT_FALSE(e.boundary);
    EXPECT_NEAR(e.dihedral_deg, 90.0f, 1e-3);
    len += (box.positions[e.a] - box.positions[e.b]).norm();
  }
  EXPECT_NEAR(len, 4 * (4 + 2 + 1), 1e-4);  // the 12 edges of the box
}

// Mesh files: written here by hand, read back through Assimp.
class MeshIoTest : public ::testing::Test {
 protected:
  testing::ScratchDir dir_;
};

void WriteText(const std::filesystem::path& p, const std::string& s) {
  std::ofstream(p, std::ios::binary) << s;
}

TEST_F(MeshIoTest, StlAsciiAndBinary) {
  const TriangleMesh t = Tetra();
  std::string ascii = "solid t\n";
  std::string bin(80, '\0');
  const auto n = static_cast<uint32_t>(t.triangles.size());
  bin.append(reinterpret_cast<const char*>(&n), 4);
  for (const Triangle& tri : t.triangles) {
    ascii += " facet normal 0 0 0\n  outer loop\n";
    const float zero[3] = {0, 0, 0};
    bin.append(reinterpret_cast<const char*>(zero), 12);
    for (uint32_t v : tri) {
      const Vec3f& p = t.positions[v];
      ascii += "   vertex " + std::to_string(p.x()) + " " + std::to_string(p.y()) + " " +
               std::to_string(p.z()) + "\n";
      bin.append(reinterpret_cast<const char*>(p.data()), 12);
    }
    ascii += "  endloop\n endfacet\n";
    bin.append(2, '\0');
  }
  ascii += "endsolid t\n";
  WriteText(dir_ / "a.stl", ascii);
  WriteText(dir_ / "b.stl", bin);
  for (const char* name : {"a.stl", "b.stl"}) {
    const TriangleMesh m = ReadMesh((dir_ / name).string());
    EXPECT_EQ(m.num_triangles(), 4u) << name;
    EXPECT_NEAR(SurfaceArea(m), SurfaceArea(t), 1e-3) << name;
    // Corners are creases: the smooth-normal pass keeps them apart, and the
    // welded topology is still closed.
    EXPECT_TRUE(ComputeTopology(m).watertight()) << name;
    EXPECT_EQ(m.normals.size(), m.positions.size());
  }
  MeshReadOptions in_m;
  in_m.units = Units::kM;
  in_m.check.max_extent_mm = 1e5;
  EXPECT_NEAR(ComputeBounds(ReadMesh((dir_ / "a.stl").string(), in_m)).hi.x(), 10000.0f, 1e-2);
}

TEST_F(MeshIoTest, ObjAndPlyRoundTrip) {
  PlateOptions o;
  o.width_mm = 3;
  o.height_mm = 2;
  o.edge_length_mm = 1;
  TriangleMesh plate = MakePlate(o);
  for (const char* name : {"p.obj", "p.ply"}) {
    const std::string path = (dir_ / name).string();
    WriteMesh(path, plate);
    const TriangleMesh back = ReadMesh(path);
    EXPECT_EQ(back.num_triangles(), plate.num_triangles()) << name;
    EXPECT_EQ(back.num_vertices(), plate.num_vertices()) << name;
    ASSERT_EQ(back.uvs.size(), back.num_vertices()) << name;
    EXPECT_NEAR(SurfaceArea(back), 6.0, 1e-4) << name;
    // UVs stay attached to their positions (corner (1.5, 1) has uv (1, 1)).
    for (size_t i = 0; i < back.num_vertices(); ++i) {
      const Vec3f& p = back.positions[i];
      EXPECT_NEAR(back.uvs[i].x(), (p.x() + 1.5f) / 3.0f, 1e-5) << name;
      EXPECT_NEAR(back.uvs[i].y(), (p.y() + 1.0f) / 2.0f, 1e-5) << name;
      EXPECT_NEAR(back.normals[i].z(), 1.0f, 1e-5) << name;
    }
  }
}

TEST_F(MeshIoTest, ErrorsNameThePath) {
  const std::string missing = (dir_ / "missing.stl").string();
  try {
    ReadMesh(missing);
    FAIL();
  } catch (const Error& e) {
    EXPECT_EQ(e.where(), missing);
  }
  WriteText(dir_ / "junk.obj", "this is not a mesh\x01\x02\n");
  WriteText(dir_ / "x.unknownformat", "solid\n");
  for (const char* name : {"junk.obj", "x.unknownformat"}) {
    try {
      ReadMesh((dir_ / name).string());
      FAIL() << name;
    } catch (const Error& e) {
      EXPECT_EQ(e.where(), (dir_ / name).string());
    }
  }
  EXPECT_THROW(WriteMesh((dir_ / "a.fbx").string(), Tetra()), Error);
}

// Damaged mesh files are errors naming the file: a binary STL cut short, an
// OBJ face that names a vertex the file does not have, a NaN coordinate.
TEST_F(MeshIoTest, DamagedFilesAreErrors) {
  const TriangleMesh t = Tetra();
  std::string bin(80, '\0');
  const auto n = static_cast<uint32_t>(t.triangles.size());
  bin.append(reinterpret_cast<const char*>(&n), 4);
  for (const Triangle& tri : t.triangles) {
    const float zero[3] = {0, 0, 0};
    bin.append(reinterpret_cast<const char*>(zero), 12);
    for (uint32_t v : tri) bin.append(reinterpret_cast<const char*>(t.positions[v].data()), 12);
    bin.append(2, '\0');
  }
  WriteText(dir_ / "cut.stl", bin.substr(0, bin.size() - 60));
  const std::string obj_head = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\n";
  WriteText(dir_ / "index.obj", obj_head + "f 1 2 3\nf 1 2 9\n");
  WriteText(dir_ / "nan.obj", "v 0 0 0\nv 1 nan 0\nv 0 1 0\nf 1 2 3\n");
  // A PLY header without end_header (Assimp's reader would never return;
  // found by tests/fuzz/mesh_fuzz.cc), also under another extension.
  const std::string ply_head =
      "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
      "property float z\nelement face 1\nproperty list uchar int vertex_indices\n";
  const std::string ply_body = "0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n";
  WriteText(dir_ / "noend.ply", ply_head + ply_body);
  WriteText(dir_ / "noend_ply.stl", ply_head + ply_body);
  WriteText(dir_ / "ok.ply", ply_head + "end_header\n" + ply_body);
  EXPECT_EQ(ReadMesh((dir_ / "ok.ply").string()).num_triangles(), 1);
  for (const char* name : {"cut.stl", "index.obj", "nan.obj", "noend.ply", "noend_ply.stl"}) {
    try {
      const TriangleMesh m = ReadMesh((dir_ / name).string());
      ADD_FAILURE() << name << " read as " << m.num_triangles() << " triangles";
    } catch (const Error& e) {
      EXPECT_EQ(e.where(), (dir_ / name).string()) << name;
      EXPECT_FALSE(e.fix().empty()) << name;
    }
  }
}

}  // namespace
}  // namespace flawforge::geometry
