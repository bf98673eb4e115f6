#include "flawforge/geometry/cad_io.h"

#include <gtest/gtest.h>

#include <BRepBuilderAPI_MakeEdge.hxx>
#include <BRepBuilderAPI_Transform.hxx>
#include <BRepFilletAPI_MakeFillet.hxx>
#include <BRepPrimAPI_MakeBox.hxx>
#include <BRepPrimAPI_MakeCylinder.hxx>
#include <BRep_Tool.hxx>
#include <IGESControl_Controller.hxx>
#include <IGESControl_Writer.hxx>
#include <Interface_Static.hxx>
#include <STEPControl_Writer.hxx>
#include <TopExp.hxx>
#include <TopExp_Explorer.hxx>
#include <TopTools_IndexedMapOfShape.hxx>
#include <TopoDS.hxx>
#include <TopoDS_Vertex.hxx>
#include <array>
#include <chrono>
#include <cmath>
#include <fstream>
#include <numbers>
#include <set>
#include <string>

#include "flawforge/geometry/mesh.h"
#include "flawforge/geometry/mesh_io.h"
#include "flawforge/geometry/parts.h"
#include "flawforge/recipe/dict.h"
#include "flawforge/testing/test_util.h"
#include "flawforge/util/error.h"
#include "flawforge/util/file.h"

namespace flawforge::geometry {
namespace {

// The test part: a 60 x 40 x 8 mm plate (corner at the origin) whose four
// vertical edges are rounded with a radius of 4 mm: 10 faces.
constexpr double kWidth = 60.0, kDepth = 40.0, kThickness = 8.0, kRadius = 4.0;
constexpr int kNumFaces = 10;

TopoDS_Shape FilletedPlate() {
  const TopoDS_Shape box = BRepPrimAPI_MakeBox(kWidth, kDepth, kThickness).Shape();
  BRepFilletAPI_MakeFillet fillet(box);
  TopTools_IndexedMapOfShape edges;
  TopExp::MapShapes(box, TopAbs_EDGE, edges);
  for (Standard_Integer i = 1; i <= edges.Extent(); ++i) {
    TopoDS_Vertex a, b;
    TopExp::Vertices(TopoDS::Edge(edges(i)), a, b);
    const gp_Pnt pa = BRep_Tool::Pnt(a), pb = BRep_Tool::Pnt(b);
    if (std::abs(pa.X() - pb.X()) < 1e-9 && std::abs(pa.Y() - pb.Y()) < 1e-9) {
      fillet.Add(kRadius, TopoDS::Edge(edges(i)));
    }
  }
  return fillet.Shape();
}

// `shape` scaled by `factor` about the origin.
TopoDS_Shape Scaled(const TopoDS_Shape& shape, double factor) {
  gp_Trsf scale;
  scale.SetScale(gp_Pnt(0, 0, 0), factor);
  return BRepBuilderAPI_Transform(shape, scale, /*theCopy=*/true).Shape();
}

// Writes `shape` as STEP, its numbers labelled as lengths in `unit` ("MM", "INCH", "M").
void WriteStep(const TopoDS_Shape& shape, const std::string& path, const char* unit) {
  STEPControl_Writer writer;  // defines the write.step.* parameters
  ASSERT_TRUE(Interface_Static::SetCVal("write.step.unit", unit));
  ASSERT_EQ(writer.Transfer(shape, STEPControl_AsIs), IFSelect_RetDone);
  ASSERT_EQ(writer.Write(path.c_str()), IFSelect_RetDone);
  Interface_Static::SetCVal("write.step.unit", "MM");
}

// Writes `shape` as IGES trimmed surfaces (loose faces) with lengths in `unit`.
void WriteIges(const TopoDS_Shape& shape, const std::string& path, const char* unit) {
  IGESControl_Controller::Init();
  ASSERT_TRUE(Interface_Static::SetCVal("write.iges.unit", unit));
  ASSERT_TRUE(Interface_Static::SetIVal("write.iges.brep.mode", 0));
  IGESControl_Writer writer;
  ASSERT_TRUE(writer.AddShape(shape));
  writer.ComputeModel();
  ASSERT_TRUE(writer.Write(path.c_str()));
  Interface_Static::SetCVal("write.iges.unit", "MM");
}

// Signed volume by the divergence theorem: positive for an outward-oriented closed mesh.
double SignedVolume(const TriangleMesh& m) {
  double v = 0;
  for (const Triangle& t : m.triangles) {
    const Vec3d a = m.positions[t[0]].cast<double>(), b = m.positions[t[1]].cast<double>(),
                c = m.positions[t[2]].cast<double>();
    v += a.dot(b.cross(c)) / 6.0;
  }
  return v;
}

double PlateVolume() {
  return kThickness * (kWidth * kDepth - 4.0 * (1.0 - std::numbers::pi / 4.0) * kRadius * kRadius);
}

// Distance in xy from `p` to the axis of the nearest rounded corner.
double DistanceToCornerAxis(const Vec3d& p) {
  const double cx = p.x() < kWidth / 2 ? kRadius : kWidth - kRadius;
  const double cy = p.y() < kDepth / 2 ? kRadius : kDepth - kRadius;
  return std::hypot(p.x() - cx, p.y() - cy);
}

// Deviation of the tessellated fillets from the exact ones: the largest
// |distance to the corner axis - radius| over the centroids and edge midpoints
// of the triangles of the fillet faces (whose vertices all lie on a corner
// cylinder, away from the plate's flat faces).
struct FilletStats {
  int fillet_faces = 0;
  double max_deviation_mm = 0.0;
};
FilletStats MeasureFillets(const TriangleMesh& m) {
  // A fillet face: all vertices on a corner cylinder, some inside the
  // corner's square, and spanning the thickness (the top and bottom faces'
  // outlines also lie on the cylinders, at one height).
  const size_t n = m.region_names.size();
  std::vector<int> on_cylinder(n, 1), curved(n, 0);
  std::vector<double> z_lo(n, 1e9), z_hi(n, -1e9);
  for (size_t v = 0; v < m.positions.size(); ++v) {
    const Vec3d p = m.positions[v].cast<double>();
    const auto r = static_cast<size_t>(m.region[v]);
    if (std::abs(DistanceToCornerAxis(p) - kRadius) > 1e-3) on_cylinder[r] = 0;
    const bool in_corner = (p.x() < kRadius - 1e-3 || p.x() > kWidth - kRadius + 1e-3) &&
                           (p.y() < kRadius - 1e-3 || p.y() > kDepth - kRadius + 1e-3);
    if (in_corner) curved[r] = 1;
    z_lo[r] = std::min(z_lo[r], p.z());
    z_hi[r] = std::max(z_hi[r], p.z());
  }
  for (size_t r = 0; r < n; ++r) {
    if (z_hi[r] - z_lo[r] < kThickness / 2) curved[r] = 0;
  }
  FilletStats s;
  for (size_t r = 0; r < on_cylinder.size(); ++r) s.fillet_faces += on_cylinder[r] && curved[r];
  for (const Triangle& t : m.triangles) {
    const auto r = static_cast<size_t>(m.region[t[0]]);
    if (!on_cylinder[r] || !curved[r]) continue;
    const Vec3d a = m.positions[t[0]].cast<double>(), b = m.positions[t[1]].cast<double>(),
                c = m.positions[t[2]].cast<double>();
    for (const Vec3d& q : {Vec3d((a + b + c) / 3.0), Vec3d((a + b) / 2.0), Vec3d((b + c) / 2.0),
                           Vec3d((c + a) / 2.0)}) {
      s.max_deviation_mm =
          std::max(s.max_deviation_mm, std::abs(DistanceToCornerAxis(q) - kRadius));
    }
  }
  return s;
}

void ExpectPlateBounds(const TriangleMesh& m, float tol_mm) {
  const Bounds b = ComputeBounds(m);
  EXPECT_NEAR(b.lo.x(), 0.0f, tol_mm);
  EXPECT_NEAR(b.lo.y(), 0.0f, tol_mm);
  EXPECT_NEAR(b.lo.z(), 0.0f, tol_mm);
  EXPECT_NEAR(b.hi.x(), kWidth, tol_mm);
  EXPECT_NEAR(b.hi.y(), kDepth, tol_mm);
  EXPECT_NEAR(b.hi.z(), kThickness, tol_mm);
}

// A closed, consistently outward-oriented solid of the plate's volume.
void ExpectClosedPlate(const TriangleMesh& m) {
  const TopologyStats topo = ComputeTopology(m);
  EXPECT_TRUE(topo.watertight()) << topo.boundary_edges << " boundary, " << topo.non_manifold_edges
                                 << " non-manifold edges";
  EXPECT_EQ(topo.flipped_edges, 0);
  EXPECT_NEAR(SignedVolume(m), PlateVolume(), 2e-3 * PlateVolume());
  ASSERT_EQ(m.normals.size(), m.positions.size());
  ASSERT_EQ(m.region.size(), m.positions.size());
  // Vertex normals (exact surface normals) point the way the triangles face.
  for (const Triangle& t : m.triangles) {
    const Vec3f face = (m.positions[t[1]] - m.positions[t[0]])
                           .cross(m.positions[t[2]] - m.positions[t[0]])
                           .normalized();
    for (uint32_t v : t) ASSERT_GT(m.normals[v].dot(face), 0.5f);
  }
}

std::string ReadText(const testing::fs::path& p) { return ReadFile(p.string()); }
void WriteText(const testing::fs::path& p, const std::string& text) {
  std::ofstream(p, std::ios::binary) << text;
}

class CadIoTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() { plate_ = new TopoDS_Shape(FilletedPlate()); }
  static void TearDownTestSuite() {
    delete plate_;
    plate_ = nullptr;
  }
  static const TopoDS_Shape& Plate() { return *plate_; }
  testing::ScratchDir dir_;

 private:
  static TopoDS_Shape* plate_;
};
TopoDS_Shape* CadIoTest::plate_ = nullptr;

TEST_F(CadIoTest, ReadsStepInMillimetresWithOneRegionPerFace) {
  const std::string path = (dir_ / "plate.step").string();
  WriteStep(Plate(), path, "MM");
  const auto start = std::chrono::steady_clock::now();
  const TriangleMesh m = ReadMesh(path);  // ReadMesh hands .step to ReadCad
  const double ms =
      std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
  std::cout << "plate.step (default tessellation): " << m.num_triangles() << " triangles, "
            << m.num_vertices() << " vertices, " << ms << " ms\n";
  ExpectPlateBounds(m, 1e-4f);
  ExpectClosedPlate(m);
  ASSERT_EQ(m.region_names.size(), static_cast<size_t>(kNumFaces));
  std::set<std::string> names(m.region_names.begin(), m.region_names.end());
  for (int i = 0; i < kNumFaces; ++i) EXPECT_EQ(names.count("face_" + std::to_string(i)), 1u);
  // Every region has triangles (one face each), and the four fillets are found.
  std::vector<int> per_region(m.region_names.size(), 0);
  for (const Triangle& t : m.triangles) ++per_region[m.region[t[0]]];
  for (int n : per_region) EXPECT_GT(n, 0);
  EXPECT_EQ(MeasureFillets(m).fillet_faces, 4);
  EXPECT_NO_THROW(AreaSampler(m, "face_0"));
  EXPECT_NO_THROW(Validate(m, path));
}

TEST_F(CadIoTest, ConvertsTheFileUnitToMillimetres) {
  // OCCT 7.6's writer labels the file with write.step.unit and writes the
  // shape's numbers as they are, so the plate is scaled into the file's unit
  // first: 60 mm are 2.3622 inches and 0.06 m.
  const std::string inch = (dir_ / "plate_inch.stp").string();
  const std::string metre = (dir_ / "plate_m.STEP").string();
  WriteStep(Scaled(Plate(), 1.0 / 25.4), inch, "INCH");
  WriteStep(Scaled(Plate(), 1e-3), metre, "M");
  EXPECT_NE(ReadText(inch).find("INCH"), std::string::npos);
  EXPECT_NE(ReadText(inch).find("2.36220"), std::string::npos);
  EXPECT_EQ(ReadText(metre).find(".MILLI."), std::string::npos);
  EXPECT_NE(ReadText(metre).find(".METRE."), std::string::npos);
  EXPECT_NE(ReadText(metre).find("6.E-02"), std::string::npos);
  for (const std::string& path : {inch, metre}) {
    SCOPED_TRACE(path);
    const TriangleMesh m = ReadCad(path);
    ExpectPlateBounds(m, 1e-4f);
    ExpectClosedPlate(m);
    EXPECT_EQ(m.region_names.size(), static_cast<size_t>(kNumFaces));
  }
}

TEST_F(CadIoTest, SmallerChordDeflectionGivesMoreTrianglesCloserToTheFillet) {
  const std::string path = (dir_ / "plate.step").string();
  WriteStep(Plate(), path, "MM");
  struct Case {
    double chord_mm, angle_deg;
  };
  size_t previous_triangles = 0;
  double previous_deviation = 1e9;
  for (const Case c : {Case{0.2, 45.0}, Case{0.02, 45.0}, Case{0.002, 45.0}}) {
    MeshReadOptions o;
    o.chord_deflection_mm = c.chord_mm;
    o.angular_deflection_deg = c.angle_deg;
    const TriangleMesh m = ReadCad(path, o);
    const FilletStats f = MeasureFillets(m);
    std::cout << "chord " << c.chord_mm << " mm, angle " << c.angle_deg
              << " deg: " << m.num_triangles() << " triangles, fillet deviation "
              << f.max_deviation_mm * 1e3 << " um\n";
    ExpectClosedPlate(m);
    EXPECT_EQ(f.fillet_faces, 4);
    EXPECT_GT(m.num_triangles(), previous_triangles);
    EXPECT_LT(f.max_deviation_mm, previous_deviation);
    // The tessellation keeps to the asked deflection (10% slack for the
    // edge midpoints the mesher does not test).
    EXPECT_LE(f.max_deviation_mm, 1.1 * c.chord_mm);
    previous_triangles = m.num_triangles();
    previous_deviation = f.max_deviation_mm;
  }
  // The angular deflection bounds the fillets on its own.
  MeshReadOptions o;
  o.chord_deflection_mm = 1.0;
  o.angular_deflection_deg = 5.0;
  const double sagitta = kRadius * (1.0 - std::cos(2.5 * std::numbers::pi / 180.0));
  EXPECT_LE(MeasureFillets(ReadCad(path, o)).max_deviation_mm, 1.1 * sagitta);
}

TEST_F(CadIoTest, UsesTheNamesTheStepFileGivesFacesAndSolids) {
  const std::string plain = (dir_ / "plain.step").string();
  WriteStep(Plate(), plain, "MM");
  std::string text = ReadText(plain);
  // Name two faces "seal" (one region of two faces) and the solid "plate".
  for (int k = 0; k < 2; ++k) {
    const size_t at = text.find("ADVANCED_FACE(''");
    ASSERT_NE(at, std::string::npos);
    text.replace(at, 16, "ADVANCED_FACE('seal'");
  }
  const size_t solid = text.find("MANIFOLD_SOLID_BREP(''");
  ASSERT_NE(solid, std::string::npos);
  text.replace(solid, 22, "MANIFOLD_SOLID_BREP('plate'");
  const std::string named = (dir_ / "named.step").string();
  WriteText(named, text);
  const TriangleMesh m = ReadCad(named);
  ExpectClosedPlate(m);
  ASSERT_EQ(m.region_names.size(), static_cast<size_t>(kNumFaces - 1));
  int seal = 0, in_plate = 0;
  for (const std::string& name : m.region_names) {
    seal += name == "seal";
    in_plate += name.rfind("plate.face_", 0) == 0;
  }
  EXPECT_EQ(seal, 1);
  EXPECT_EQ(in_plate, kNumFaces - 2);
  // Defects can be placed on the named region.
  EXPECT_GT(AreaSampler(m, "seal").area(), 0.0);
}

TEST_F(CadIoTest, SewsIgesTrimmedSurfacesIntoAClosedMesh) {
  const std::string path = (dir_ / "plate.IGS").string();
  WriteIges(Plate(), path, "M");
  // Lengths in the file are in metres (unit flag 6, name "M").
  EXPECT_NE(ReadText(path).find("6,1HM"), std::string::npos);
  const TriangleMesh m = ReadMesh(path);
  ExpectPlateBounds(m, 1e-3f);
  ExpectClosedPlate(m);
  EXPECT_EQ(m.region_names.size(), static_cast<size_t>(kNumFaces));
  EXPECT_EQ(MeasureFillets(m).fillet_faces, 4);
}

// A cylinder's wall is one periodic face with a seam edge (used twice by
// the face) and circular edges: still a closed mesh, through STEP and IGES.
TEST_F(CadIoTest, ClosesSeamsOfPeriodicFaces) {
  const TopoDS_Shape cylinder = BRepPrimAPI_MakeCylinder(3.0, 5.0).Shape();
  const std::string step = (dir_ / "cylinder.step").string();
  const std::string iges = (dir_ / "cylinder.iges").string();
  WriteStep(cylinder, step, "MM");
  WriteIges(cylinder, iges, "MM");
  for (const std::string& path : {step, iges}) {
    SCOPED_TRACE(path);
    const TriangleMesh m = ReadCad(path);
    const TopologyStats topo = ComputeTopology(m);
    EXPECT_TRUE(topo.watertight()) << topo.boundary_edges << " boundary edges";
    EXPECT_EQ(topo.flipped_edges, 0);
    const double volume = std::numbers::pi * 9.0 * 5.0;
    EXPECT_NEAR(SignedVolume(m), volume, 0.01 * volume);
    EXPECT_EQ(m.region_names.size(), 3u);
  }
}

TEST_F(CadIoTest, BadFilesAreErrorsThatSayWhereAndHowToFix) {
  const std::string good = (dir_ / "plate.step").string();
  WriteStep(Plate(), good, "MM");
  const std::string text = ReadText(good);
  const auto expect_error = [](const std::string& path, const std::string& what) {
    SCOPED_TRACE(path);
    try {
      ReadMesh(path);
      ADD_FAILURE() << "no error";
    } catch (const Error& e) {
      EXPECT_NE(e.what_text().find(what), std::string::npos) << e.Format();
      EXPECT_EQ(e.where(), path);
      EXPECT_FALSE(e.fix().empty());
    }
  };
  expect_error((dir_ / "missing.step").string(), "not found");
  WriteText(dir_ / "empty.step", "");
  expect_error((dir_ / "empty.step").string(), "cannot read the STEP file");
  WriteText(dir_ / "garbage.stp", "solid cube\n  facet normal 0 0 1\n\x01\x02\xff garbage\n");
  expect_error((dir_ / "garbage.stp").string(), "cannot read the STEP file");
  WriteText(dir_ / "half.step", text.substr(0, text.size() / 2));
  expect_error((dir_ / "half.step").string(), "cannot read the STEP file");
  WriteText(dir_ / "garbage.iges", "not an IGES file at all\n");
  expect_error((dir_ / "garbage.iges").string(), "IGES");
  WriteText(dir_ / "empty.igs", "");
  expect_error((dir_ / "empty.igs").string(), "IGES");
  // A file of one edge: something to transfer, but no faces.
  const std::string edge = (dir_ / "edge.step").string();
  WriteStep(BRepBuilderAPI_MakeEdge(gp_Pnt(0, 0, 0), gp_Pnt(10, 0, 0)).Edge(), edge, "MM");
  expect_error(edge, "no");
  // Options: a unit for a file that has its own, and an absurd deflection.
  MeshReadOptions inch;
  inch.units = Units::kInch;
  EXPECT_NE(testing::ErrorOf([&] { ReadCad(good, inch); }).find("units"), std::string::npos);
  MeshReadOptions zero;
  zero.chord_deflection_mm = 0.0;
  EXPECT_NE(testing::ErrorOf([&] { ReadCad(good, zero); }).find("chord_deflection_mm"),
            std::string::npos);
  MeshReadOptions flat;
  flat.angular_deflection_deg = 120.0;
  EXPECT_NE(testing::ErrorOf([&] { ReadCad(good, flat); }).find("angular_deflection_deg"),
            std::string::npos);
  // Too large (checked before tessellating) or too many triangles: the
  // limits of the mesh checks apply.
  MeshReadOptions small;
  small.check.max_extent_mm = 50.0;
  EXPECT_NE(testing::ErrorOf([&] { ReadCad(good, small); }).find("mm across"), std::string::npos);
  // Too many triangles for the limit: the existing mesh checks apply.
  MeshReadOptions few;
  few.check.max_triangles = 100;
  EXPECT_NE(testing::ErrorOf([&] { ReadCad(good, few); }).find("triangles"), std::string::npos);
}

TEST_F(CadIoTest, RecipePartReadsStepWithItsKeys) {
  WriteStep(Scaled(Plate(), 1.0 / 25.4), (dir_ / "plate.Step").string(), "INCH");
  const std::string recipe = (dir_ / "r.yaml").string();
  const auto parse = [&](const std::string& text) {
    return ParsePart(recipe::Dict::Parse(text, recipe));
  };
  // The path is relative to the recipe's folder; the extension's case does not matter.
  const PartOptions o = parse(
      "type: mesh\nmesh: {path: plate.Step, chord_deflection_mm: 0.05, angular_deflection_deg: "
      "20, placement: {translation_mm: [0, 0, -8]}}\n");
  EXPECT_DOUBLE_EQ(o.read.chord_deflection_mm, 0.05);
  EXPECT_DOUBLE_EQ(o.read.angular_deflection_deg, 20.0);
  const TriangleMesh m = MakePart(o);
  EXPECT_NEAR(ComputeBounds(m).hi.x(), kWidth, 1e-4);
  EXPECT_NEAR(ComputeBounds(m).hi.z(), 0.0, 1e-4);
  EXPECT_EQ(m.region_names.size(), static_cast<size_t>(kNumFaces));
  EXPECT_EQ(m.defect_id.size(), m.num_vertices());
  // Finer tessellation from the recipe: more triangles.
  const TriangleMesh fine =
      MakePart(parse("type: mesh\npath: plate.Step\nchord_deflection_mm: 0.002\n"));
  EXPECT_GT(fine.num_triangles(), m.num_triangles());
  const auto error_at = [&](const std::string& text) {
    try {
      parse(text);
    } catch (const Error& e) {
      EXPECT_FALSE(e.fix().empty()) << e.Format();
      return e.what_text() + " @ " + e.where();
    }
    ADD_FAILURE() << "no error for " << text;
    return std::string();
  };
  EXPECT_NE(error_at("type: mesh\nmesh: {path: plate.Step, chord_deflection_mm: 0}\n")
                .find("chord_deflection_mm"),
            std::string::npos);
  EXPECT_NE(error_at("type: mesh\npath: plate.Step\nangular_deflection_deg: 0\n").find(":3:"),
            std::string::npos);
  EXPECT_NE(error_at("type: mesh\npath: plate.Step\nunits: inch\n").find("r.yaml:3:"),
            std::string::npos);
  EXPECT_NE(error_at("type: mesh\npath: plate.Step\ncrease_angle_deg: 20\n").find("STEP/IGES"),
            std::string::npos);
  EXPECT_NE(error_at("type: mesh\npath: part.stl\nchord_deflection_mm: 0.1\n").find("only"),
            std::string::npos);
}

// A STEP file with one number changed that crashes Open CASCADE 7.6's reader
// (a null handle dereferenced in StepGeom_Vector::Orientation; found by
// tests/fuzz/cad_fuzz.cc): an error naming the file, and the process lives on
// to read a good file. (The corpus file's first byte is the fuzzer's choice
// of extension.)
TEST_F(CadIoTest, AFileThatCrashesTheReaderIsAnError) {
  const std::string fuzzed =
      ReadFile(testing::SourceDir() / "tests/fuzz/corpus/cad/occt_segv_stepgeom_vector");
  const fs::path bad = dir_ / "crashes.step";
  WriteFileAtomic(bad, fuzzed.substr(1));
  try {
    (void)ReadCad(bad.string());
    ADD_FAILURE() << "read a malformed file";
  } catch (const Error& e) {
    EXPECT_EQ(e.where(), bad.string());
    EXPECT_FALSE(e.fix().empty());
    std::cout << e.Format() << "\n";
  }
  const std::string good_path = (dir_ / "after.step").string();
  WriteStep(Plate(), good_path, "MM");
  const TriangleMesh good = ReadCad(good_path);
  EXPECT_EQ(good.region_names.size(), 10U);
}

}  // namespace
}  // namespace flawforge::geometry
