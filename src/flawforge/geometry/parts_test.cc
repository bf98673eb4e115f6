#include "flawforge/geometry/parts.h"

#include <gtest/gtest.h>

#include <cmath>

#include "flawforge/util/error.h"

namespace flawforge::geometry {
namespace {

// Signed volume by the divergence theorem: positive for an outward-oriented closed mesh.
double SignedVolume(const TriangleMesh& m) {
  double v = 0;
  for (const Triangle& t : m.triangles) {
    const Vec3d a = m.positions[t[0]].cast<double>(), b = m.positions[t[1]].cast<double>();
    const Vec3d c = m.positions[t[2]].cast<double>();
    v += a.dot(b.cross(c)) / 6.0;
  }
  return v;
}

// Fraction of triangles whose winding agrees with their vertex normals.
double NormalAgreement(const TriangleMesh& m) {
  int ok = 0;
  for (const Triangle& t : m.triangles) {
    const Vec3f g =
        (m.positions[t[1]] - m.positions[t[0]]).cross(m.positions[t[2]] - m.positions[t[0]]);
    ok += g.dot(m.normals[t[0]] + m.normals[t[1]] + m.normals[t[2]]) > 0;
  }
  return static_cast<double>(ok) / m.triangles.size();
}

TEST(NacaTest, ThicknessOf0012) {
  double best = 0, at = 0;
  for (int i = 0; i <= 1000; ++i) {
    const double x = i / 1000.0;
    const double t = 2 * EvalNaca("0012", x).thickness;
    if (t > best) {
      best = t;
      at = x;
    }
  }
  EXPECT_NEAR(best, 0.12, 0.0005);
  EXPECT_NEAR(at, 0.30, 0.01);
  EXPECT_NEAR(EvalNaca("0012", 1.0).thickness, 0.0, 1e-12);  // closed trailing edge
  EXPECT_NEAR(EvalNaca("2412", 0.4).camber, 0.02, 1e-12);
}

TEST(PartsTest, PlateBoxIsClosedWithTheRightArea) {
  PlateOptions o;
  o.width_mm = 20;
  o.height_mm = 10;
  o.thickness_mm = 2;
  o.edge_length_mm = 0.7;
  const TriangleMesh m = MakePlate(o);
  Validate(m, "plate");
  EXPECT_TRUE(ComputeTopology(m).watertight());
  EXPECT_EQ(ComputeTopology(m).flipped_edges, 0);
  EXPECT_NEAR(SurfaceArea(m), 2 * 200 + 2 * 2 * (20 + 10), 1e-3);
  EXPECT_NEAR(SignedVolume(m), 400.0, 1e-3);
  EXPECT_EQ(NormalAgreement(m), 1.0);
  for (const Triangle& t : m.triangles) {
    for (int k = 0; k < 3; ++k) {
      EXPECT_LE((m.positions[t[k]] - m.positions[t[(k + 1) % 3]]).norm(), 0.7 * 1.4143f);
    }
  }
}

TEST(PartsTest, CylinderInnerNormalsPointToTheAxis) {
  CylinderOptions o;
  o.radius_mm = 10;
  o.length_mm = 20;
  o.angle_deg = 120;
  o.wall = "inner";
  o.edge_length_mm = 0.5;
  const TriangleMesh m = MakeCylinder(o);
  Validate(m, "cylinder");
  for (size_t i = 0; i < m.num_vertices(); ++i) {
    const Vec3f radial(m.positions[i].x(), m.positions[i].y(), 0);
    EXPECT_LT(m.normals[i].dot(radial.normalized()), -0.999f);
  }
  EXPECT_EQ(NormalAgreement(m), 1.0);
  // Chords under-estimate the arc: (sin(h/2)/(h/2)) with h the angular step.
  const double area = 10 * (120 * M_PI / 180) * 20;
  EXPECT_NEAR(SurfaceArea(m), area, area * 1e-3);
  o.wall = "outer";
  o.angle_deg = 360;
  const TriangleMesh full = MakeCylinder(o);
  EXPECT_EQ(NormalAgreement(full), 1.0);
  const TopologyStats s = ComputeTopology(full);
  EXPECT_EQ(s.non_manifold_edges, 0);
  // Open only at its two end circles.
  const int segments = static_cast<int>(std::ceil(10 * 2 * M_PI / 0.5));
  EXPECT_EQ(s.boundary_edges, 2 * segments);
}

TEST(PartsTest, BladeIsClosedOrientedAndLabelled) {
  BladeOptions o;
  o.chord_segments = 48;
  o.span_segments = 40;
  const TriangleMesh m = MakeBlade(o);
  Validate(m, "blade");
  const TopologyStats s = ComputeTopology(m);
  EXPECT_TRUE(s.watertight()) << s.boundary_edges << " open, " << s.non_manifold_edges;
  EXPECT_EQ(s.flipped_edges, 0);
  EXPECT_GT(SignedVolume(m), 0);
  EXPECT_GT(NormalAgreement(m), 0.999);
  for (const char* r : {"suction_side", "pressure_side", "leading_edge", "trailing_edge", "fillet",
                        "tip", "platform"}) {
    EXPECT_GE(m.RegionId(r), 0) << r;
    EXPECT_GT(AreaSampler(m, r).area(), 0) << r;
  }
  EXPECT_EQ(m.uvs.size(), m.num_vertices());
  // The trailing edge is a sharp edge.
  bool te = false;
  for (const SharpEdge& e : ExtractSharpEdges(m, 30)) {
    te |= m.region[e.a] == m.RegionId("trailing_edge") && m.positions[e.a].z() > 10;
  }
  EXPECT_TRUE(te);
  // Twist: the tip section is rotated by 20° (TE direction from the quarter chord).
  Vec3f tip_te(0, 0, 0);
  for (const Vec3f& p : m.positions) {
    if (std::abs(p.z() - 80.0f) < 1e-4f && p.x() > tip_te.x()) tip_te = p;
  }
  EXPECT_NEAR(std::atan2(tip_te.y(), tip_te.x()) * 180 / M_PI, 20.0, 1.5);
  // Default tessellation is about 100k triangles.
  const TriangleMesh dense = MakeBlade(BladeOptions());
  EXPECT_GT(dense.num_triangles(), 80000u);
  EXPECT_LT(dense.num_triangles(), 120000u);
}

TEST(PartsTest, RecipeParsing) {
  const recipe::Dict d = recipe::Dict::Parse(
      "type: cylinder\nradius_mm: 12\nwall: inner\nplacement: {translation_mm: [0, 0, 5]}\n",
      "r.yaml");
  const PartOptions o = ParsePart(d);
  d.ReportUnused();
  EXPECT_EQ(o.cylinder.wall, "inner");
  const TriangleMesh m = MakePart(o);
  EXPECT_NEAR(ComputeBounds(m).lo.z(), -20.0f, 1e-4);
  EXPECT_EQ(m.defect_id.size(), m.num_vertices());
  const recipe::Dict bad = recipe::Dict::Parse("type: plate\nwidth_mm: -3\n", "r.yaml");
  try {
    ParsePart(bad);
    FAIL();
  } catch (const Error& e) {
    EXPECT_EQ(e.where(), "r.yaml:2:1") << e.Format();
  }
  EXPECT_THROW(
      ParsePart(recipe::Dict::Parse("type: mesh\nmesh: {path: x.stl, units: ft}\n", "r.yaml")),
      Error);
  EXPECT_THROW(ParsePart(recipe::Dict::Parse("type: blade\nnaca: \"12\"\n", "r.yaml")), Error);
  // A generated part too fine to hold in memory is refused before it is built.
  const recipe::Dict fine = recipe::Dict::Parse(
      "type: plate\nwidth_mm: 5000\nheight_mm: 5000\nedge_length_mm: 0.5\n", "r.yaml");
  try {
    ParsePart(fine);
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_NE(e.what_text().find("triangles"), std::string::npos) << e.Format();
    EXPECT_EQ(e.where(), "r.yaml:4:1") << e.Format();
  }
  EXPECT_THROW(
      ParsePart(recipe::Dict::Parse(
          "type: cylinder\nradius_mm: 1000\nangle_deg: 360\nlength_mm: 5000\nedge_length_mm: 1\n",
          "r.yaml")),
      Error);
}

}  // namespace
}  // namespace flawforge::geometry
