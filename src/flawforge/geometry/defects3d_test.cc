#include "flawforge/geometry/defects3d.h"

#include <gtest/gtest.h>

#include <cmath>
#include <opencv2/core.hpp>

#include "flawforge/geometry/parts.h"
#include "flawforge/geometry/refine.h"
#include "flawforge/image/io.h"
#include "flawforge/testing/test_util.h"

namespace flawforge::geometry {
namespace {

TriangleMesh Plate(double size = 10, double edge = 1.0, double thickness = 0) {
  PlateOptions o;
  o.width_mm = size;
  o.height_mm = size;
  o.thickness_mm = thickness;
  o.edge_length_mm = edge;
  TriangleMesh m = MakePlate(o);
  m.EnsureDefectArrays();
  return m;
}

std::vector<Defect3dRecord> Apply(TriangleMesh& m, const std::string& yaml, uint64_t index = 0) {
  const recipe::Dict d = recipe::Dict::Parse(yaml, "d.yaml");
  const DefectSet3d set = ParseDefects3d(d);
  d.ReportUnused();
  return ApplyDefects(m, set, 7, index);
}

// Depth profile along +x through a plate-centred defect (the deepest vertex per bin).
double DepthAt(const TriangleMesh& m, double x, double y, double tol = 0.012) {
  double best = 0;
  for (size_t i = 0; i < m.num_vertices(); ++i) {
    if (std::abs(m.positions[i].x() - x) < tol && std::abs(m.positions[i].y() - y) < tol) {
      best = std::max<double>(best, m.defect_depth_um[i]);
    }
  }
  return best;
}

TEST(RefineTest, OnlyLocalAndBoundMet) {
  TriangleMesh m = Plate(20, 1.0, 2.0);
  const TriangleMesh before = m;
  RefineLocally(m, {{Vec3d(0, 0, 0), 1.0}}, 0.05);
  EXPECT_GT(m.num_triangles(), before.num_triangles() + 1000);
  EXPECT_TRUE(ComputeTopology(m).watertight());
  EXPECT_EQ(ComputeTopology(m).flipped_edges, 0);
  EXPECT_NEAR(SurfaceArea(m), SurfaceArea(before), 1e-3);
  size_t far_same = 0, far = 0;
  for (size_t t = 0; t < before.num_triangles(); ++t) {
    const Vec3f c =
        (before.positions[before.triangles[t][0]] + before.positions[before.triangles[t][1]] +
         before.positions[before.triangles[t][2]]) /
        3.0f;
    if (c.head<2>().norm() > 4.0f) {
      ++far;
      far_same += m.triangles[t] == before.triangles[t];
    }
  }
  EXPECT_EQ(far_same, far);
  for (const Triangle& t : m.triangles) {
    const Vec3f c = (m.positions[t[0]] + m.positions[t[1]] + m.positions[t[2]]) / 3.0f;
    if (c.norm() > 0.95f) continue;
    for (int k = 0; k < 3; ++k) {
      EXPECT_LE((m.positions[t[k]] - m.positions[t[(k + 1) % 3]]).norm(), 0.05f + 1e-6f);
    }
  }
}

TEST(DentTest, DepthAndProfiles) {
  for (const char* profile : {"spherical_cap", "gaussian", "ellipsoidal"}) {
    TriangleMesh m = Plate();
    // Placement is random; put the dent at the centre by restricting a small region.
    const auto rec =
        Apply(m, std::string("defects: [{type: dent, depth_um: 50, radius_mm: 1, ") +
                     "aspect: 1, profile: " + profile + "}]\nrefine: {max_edge_um: 20}\n");
    ASSERT_EQ(rec.size(), 1u);
    EXPECT_NEAR(rec[0].max_depth_um, 50.0, 0.5) << profile;
    // Geometry moved by the recorded depth.
    double moved = 0;
    for (size_t i = 0; i < m.num_vertices(); ++i)
      moved = std::max<double>(moved, -m.positions[i].z());
    EXPECT_NEAR(moved * 1000, 50.0, 0.5) << profile;
    const Vec3d c = rec[0].center;
    const double half = DepthAt(m, c.x() + 0.5, c.y(), 0.011);
    if (std::string(profile) == "ellipsoidal") {
      EXPECT_NEAR(half, 50 * std::sqrt(0.75), 1.5);
    }
    if (std::string(profile) == "spherical_cap") {
      const double rs = (1 + 0.05 * 0.05) / 0.1;
      EXPECT_NEAR(half, (std::sqrt(rs * rs - 0.25) - (rs - 0.05)) * 1000, 1.5);
    }
    if (std::string(profile) == "gaussian") {
      EXPECT_LT(half, 30.0);
    }
    EXPECT_EQ(DepthAt(m, c.x() + 1.2, c.y(), 0.05), 0.0);
    EXPECT_NEAR(rec[0].area_mm2, M_PI, 0.25) << profile;
    EXPECT_TRUE(ComputeTopology(m).boundary_edges > 0);  // a sheet, still manifold
    EXPECT_EQ(ComputeTopology(m).non_manifold_edges, 0);
  }
}

TEST(ScratchTest, VAndUSections) {
  double v_half = 0, u_half = 0;
  for (const char* section : {"V", "U"}) {
    TriangleMesh m = Plate(12, 1.0);
    const auto rec = Apply(m, std::string("defects: [{type: scratch, section: ") + section +
                                  ", depth_um: 40, depth_end_ratio: 1, width_mm: 0.4, "
                                  "length_mm: 4, bow: 0, orientation_deg: 0}]\n"
                                  "refine: {max_edge_um: 10}\n");
    ASSERT_EQ(rec.size(), 1u);
    EXPECT_NEAR(rec[0].max_depth_um, 40.0, 0.6) << section;
    const Vec3d c = rec[0].center;
    // Across the middle, 0.1 mm off the centre line (half the half-width).
    const double half = DepthAt(m, c.x(), c.y() + 0.1, 0.006);
    (std::string(section) == "V" ? v_half : u_half) = half;
    EXPECT_EQ(DepthAt(m, c.x(), c.y() + 0.25, 0.02), 0.0);
  }
  EXPECT_NEAR(v_half, 20.0, 2.0);
  EXPECT_NEAR(u_half, 40.0 * std::sqrt(0.75), 2.0);
}

TEST(NickTest, LiesOnASharpEdgeAndKeepsTheBoxClosed) {
  TriangleMesh m = Plate(6, 0.5, 2.0);
  const std::vector<SharpEdge> edges = ExtractSharpEdges(m, 30);
  const auto rec = Apply(m, "defects: [{type: nick, depth_um: 60, radius_mm: 0.4, count: 2}]\n", 3);
  ASSERT_EQ(rec.size(), 2u);
  const TriangleMesh box = Plate(6, 0.5, 2.0);
  for (const Defect3dRecord& r : rec) {
    double best = 1e9;
    for (const SharpEdge& e : edges) {
      const Vec3d a = box.positions[e.a].cast<double>(), b = box.positions[e.b].cast<double>();
      const double t = std::clamp((r.center - a).dot(b - a) / (b - a).squaredNorm(), 0.0, 1.0);
      best = std::min(best, (r.center - a - t * (b - a)).norm());
    }
    EXPECT_LT(best, 1e-4);
    EXPECT_NEAR(r.max_depth_um, 60.0, 3.0);
    EXPECT_NEAR(r.params["edge_fold_deg"].get<double>(), 90.0, 1e-3);
  }
  EXPECT_TRUE(ComputeTopology(m).watertight());
}

TEST(StampTest, FollowsTheDepthMap) {
  testing::ScratchDir dir;
  cv::Mat map(20, 20, CV_16UC1, cv::Scalar(0));
  map(cv::Rect(5, 5, 10, 10)).setTo(65535);
  const std::string path = (dir / "stamp.png").string();
  image::Write(path, map);
  TriangleMesh m = Plate(8, 1.0);
  const auto rec = Apply(m, "defects: [{type: stamp, path: " + path +
                                ", size_mm: [2, 2], depth_um: 30, orientation_deg: 0}]\n"
                                "refine: {max_edge_um: 25}\n");
  EXPECT_NEAR(rec[0].max_depth_um, 30.0, 1e-3);
  // The 10 x 10 px core of a 2 mm map, widened by bilinear interpolation to
  // the neighbouring pixel centres: 11 x 11 px of 0.1 mm.
  EXPECT_NEAR(rec[0].area_mm2, 1.21, 0.05);
  EXPECT_THROW(Apply(m, "defects: [{type: stamp, path: /nonexistent.png}]\n"), Error);
}

TEST(Defects3dTest, DeterministicAndRecipeErrors) {
  const std::string yaml =
      "defects:\n  - {type: dent, count: 2}\n  - {type: scratch}\n"
      "refine: {pixel_footprint_um: 60}\n";
  TriangleMesh a = Plate(20, 1.0), b = Plate(20, 1.0), c = Plate(20, 1.0);
  Apply(a, yaml, 4);
  Apply(b, yaml, 4);
  Apply(c, yaml, 5);
  EXPECT_EQ(a.positions, b.positions);
  EXPECT_EQ(a.defect_depth_um, b.defect_depth_um);
  EXPECT_NE(a.positions, c.positions);
  EXPECT_THROW(Apply(a, "defects: [{type: dnet}]\n"), Error);
  EXPECT_THROW(Apply(a, "defects: [{type: dent, depth_um: -1}]\n"), Error);
  EXPECT_THROW(Apply(a, "defects: [{type: dent, region: nowhere}]\n"), Error);
  EXPECT_THROW(Apply(a, "defects: [{type: dent, depht_um: 3}]\n"), Error);  // unused key
}

TEST(Defects3dTest, BladeWithFiveDefects) {
  TriangleMesh m = MakeBlade(BladeOptions());
  const size_t before = m.num_triangles();
  const auto rec = Apply(m,
                         "defects:\n  - {type: dent, count: 2, region: suction_side}\n"
                         "  - {type: scratch, region: pressure_side}\n"
                         "  - {type: nick, region: trailing_edge, count: 2}\n"
                         "refine: {max_edge_um: 25}\n");
  ASSERT_EQ(rec.size(), 5u);
  EXPECT_GT(m.num_triangles(), before);
  Validate(m, "blade");
  EXPECT_TRUE(ComputeTopology(m).watertight());
  for (const Defect3dRecord& r : rec) {
    EXPECT_GT(r.max_depth_um, 0.0) << r.type;
    EXPECT_GT(r.area_mm2, 0.0) << r.type;
  }
}

}  // namespace
}  // namespace flawforge::geometry
