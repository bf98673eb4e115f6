#include "flawforge/geometry/defects3d.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <limits>
#include <map>

#include "flawforge/util/error.h"
#include "flawforge/util/registry.h"

namespace flawforge::geometry {
namespace {

Registry<Defect3dFactory>& Defect3dModels() {
  static Registry<Defect3dFactory> registry("3-D defect type");
  return registry;
}

// Sharp edges with their lengths' running sum, for placement by length.
struct EdgeSampler {
  std::vector<SharpEdge> edges;
  std::vector<double> cumulative;
};

}  // namespace

LocalFrame LocalFrame::Rotated(double angle_rad) const {
  LocalFrame f = *this;
  const double c = std::cos(angle_rad), s = std::sin(angle_rad);
  f.t = c * t + s * b;
  f.b = -s * t + c * b;
  return f;
}

LocalFrame FrameAt(const Vec3d& point, const Vec3d& normal) {
  LocalFrame f;
  f.origin = point;
  f.n = normal.normalized();
  Vec3d t = Vec3d::UnitX() - f.n * f.n.x();
  if (t.norm() < 0.1) t = Vec3d::UnitY() - f.n * f.n.y();
  f.t = t.normalized();
  f.b = f.n.cross(f.t);
  return f;
}

bool RegisterDefect3dModel(const std::string& type, Defect3dFactory factory,
                           const RegistrationSite& where) {
  return Defect3dModels().Add(type, std::move(factory), where);
}

std::vector<std::string> Defect3dModelNames() { return Defect3dModels().Names(); }

double RefineOptions::MaxEdgeMm() const {
  if (max_edge_um > 0) return max_edge_um * 1e-3;
  if (pixel_footprint_um > 0) return pixel_footprint_um / vertices_per_pixel * 1e-3;
  return 0.02;
}

void RefineOptions::Check() const {
  FF_CHECK_OPTION(max_edge_um >= 0, "max_edge_um", "use a positive edge length in µm (or 0)");
  FF_CHECK_OPTION(max_edge_um == 0 || max_edge_um >= 0.5, "max_edge_um",
                  "use at least 0.5 µm; finer meshes exceed float precision of mm positions");
  FF_CHECK_OPTION(pixel_footprint_um >= 0, "pixel_footprint_um", "use a positive size in µm");
  FF_CHECK_OPTION(vertices_per_pixel >= 1 && vertices_per_pixel <= 16, "vertices_per_pixel",
                  "use 1..16");
  FF_CHECK_OPTION(margin_mm >= 0, "margin_mm", "use a margin of 0 or more mm");
  FF_CHECK_OPTION(max_levels >= 1 && max_levels <= 40, "max_levels", "use 1..40 levels");
  FF_CHECK_OPTION(max_triangles > 0, "max_triangles", "use a positive count");
}

Defect3dEntry ParseDefect3dEntry(const recipe::Dict& dict) {
  Defect3dEntry e;
  e.type = dict.RequireString("type");
  const Defect3dFactory* factory = Defect3dModels().Find(e.type);
  if (factory == nullptr) {
    const Error unknown = Defect3dModels().UnknownName(e.type);
    dict.Fail("type", unknown.what_text(), unknown.fix());
  }
  e.count = dict.GetDist("count", e.count);
  e.region = dict.GetString("region", e.region);
  dict.Checked(
      [&] { recipe::CheckRange(e.count, "count", 0, true, 1000, "use a count in [0, 1000]"); });
  e.model = (*factory)(dict);
  return e;
}

DefectSet3d ParseDefects3d(const recipe::Dict& dict) {
  DefectSet3d s;
  for (const recipe::Dict& item : dict.ChildList("defects")) {
    s.entries.push_back(ParseDefect3dEntry(item));
  }
  const recipe::Dict r = dict.Child("refine");
  RefineOptions& o = s.refine;
  o.max_edge_um = r.GetDouble("max_edge_um", o.max_edge_um);
  o.pixel_footprint_um = r.GetDouble("pixel_footprint_um", o.pixel_footprint_um);
  o.vertices_per_pixel = r.GetDouble("vertices_per_pixel", o.vertices_per_pixel);
  o.margin_mm = r.GetDouble("margin_mm", o.margin_mm);
  o.max_levels = static_cast<int>(r.GetInt("max_levels", o.max_levels));
  o.max_triangles = r.GetInt("max_triangles", o.max_triangles);
  r.Checked([&] { o.Check(); });
  return s;
}

std::vector<Defect3dRecord> ApplyDefects(TriangleMesh& mesh, const DefectSet3d& set, uint64_t seed,
                                         uint64_t index) {
  if (mesh.normals.size() != mesh.positions.size()) RecomputeNormals(mesh);
  std::map<std::string, std::unique_ptr<AreaSampler>> samplers;
  std::map<std::pair<double, std::string>, EdgeSampler> edge_samplers;
  std::vector<std::unique_ptr<DefectShape3d>> shapes;
  std::vector<std::string> types;
  const Rng placement_root(seed, index, Stream::kPlacement);
  const Rng defect_root(seed, index, Stream::kDefect);
  for (size_t e = 0; e < set.entries.size(); ++e) {
    const Defect3dEntry& entry = set.entries[e];
    Rng count_rng = placement_root.Fork(e);
    const int64_t count = std::max<int64_t>(0, entry.count.SampleInt(count_rng));
    for (int64_t k = 0; k < count; ++k) {
      Rng place = placement_root.Fork(MixSeed(e, static_cast<uint64_t>(k) + 1));
      DefectSite site;
      if (entry.model->site_kind() == SiteKind::kArea) {
        auto& sampler = samplers[entry.region];
        if (!sampler) sampler = std::make_unique<AreaSampler>(mesh, entry.region);
        const SurfacePoint p = sampler->Sample(place);
        site.frame = FrameAt(p.position, p.normal);
        site.n0 = site.n1 = p.normal;
      } else {
        EdgeSampler& es = edge_samplers[{entry.model->min_edge_angle_deg(), entry.region}];
        if (es.edges.empty()) {
          const int32_t rid = entry.region.empty() ? -1 : mesh.RegionId(entry.region);
          if (!entry.region.empty() && rid < 0) {
            throw Error("the part has no region '" + entry.region + "'", "region",
                        "use a region of the part, or leave `region` out");
          }
          double sum = 0.0;
          for (const SharpEdge& s : ExtractSharpEdges(mesh, entry.model->min_edge_angle_deg())) {
            if (rid >= 0 && (mesh.region[s.a] != rid || mesh.region[s.b] != rid)) continue;
            sum += (mesh.positions[s.a] - mesh.positions[s.b]).cast<double>().norm();
            es.edges.push_back(s);
            es.cumulative.push_back(sum);
          }
          if (es.edges.empty()) {
            throw Error("the part has no sharp edge for a '" + entry.type + "'" +
                            (entry.region.empty() ? "" : " in region '" + entry.region + "'"),
                        "defects", "lower edge_angle_deg, or use a part with edges");
          }
        }
        const double u = place.Uniform() * es.cumulative.back();
        const size_t i = std::min<size_t>(
            std::upper_bound(es.cumulative.begin(), es.cumulative.end(), u) - es.cumulative.begin(),
            es.edges.size() - 1);
        const SharpEdge& s = es.edges[i];
        const Vec3d a = mesh.positions[s.a].cast<double>(), b = mesh.positions[s.b].cast<double>();
        const Vec3d p = a + place.Uniform() * (b - a);
        site.n0 = s.n0.cast<double>();
        site.n1 = s.n1.cast<double>();
        site.outward = s.outward.cast<double>();
        site.edge_dir = (b - a).normalized();
        Vec3d bis = s.boundary ? Vec3d(site.n0 + site.outward) : Vec3d(site.n0 + site.n1);
        if (bis.norm() < 1e-9) bis = site.n0;
        site.frame = FrameAt(p, bis.normalized());
      }
      Rng shape_rng = defect_root.Fork(MixSeed(e, static_cast<uint64_t>(k)));
      shapes.push_back(entry.model->Draw(site, shape_rng));
      types.push_back(entry.type);
    }
  }
  return ApplyShapes(mesh, shapes, types, set.refine);
}

std::vector<Defect3dRecord> ApplyShapes(TriangleMesh& mesh,
                                        const std::vector<std::unique_ptr<DefectShape3d>>& shapes,
                                        const std::vector<std::string>& types,
                                        const RefineOptions& refine) {
  FF_CHECK(shapes.size() == types.size());
  std::vector<Defect3dRecord> records(shapes.size());
  if (shapes.empty()) return records;
  if (mesh.normals.size() != mesh.positions.size()) RecomputeNormals(mesh);
  mesh.EnsureDefectArrays();
  std::vector<RefineBall> balls;
  for (const auto& s : shapes) {
    for (RefineBall b : s->footprint) {
      b.radius_mm += refine.margin_mm;
      balls.push_back(b);
    }
  }
  RefineLocally(mesh, balls, refine.MaxEdgeMm(), refine.max_levels, refine.max_triangles);

  // Depth per vertex: the deepest instance wins.
  const size_t n = mesh.positions.size();
  std::vector<float> depth(n, 0.0f);
  std::vector<int32_t> id(n, -1);
  for (size_t s = 0; s < shapes.size(); ++s) {
    const DefectShape3d& shape = *shapes[s];
    Vec3d lo = Vec3d::Constant(std::numeric_limits<double>::infinity()), hi = -lo;
    for (const RefineBall& b : shape.footprint) {
      lo = lo.cwiseMin(b.center - Vec3d::Constant(b.radius_mm));
      hi = hi.cwiseMax(b.center + Vec3d::Constant(b.radius_mm));
    }
    for (size_t v = 0; v < n; ++v) {
      const Vec3d p = mesh.positions[v].cast<double>();
      if ((p.array() < lo.array()).any() || (p.array() > hi.array()).any()) continue;
      const double d = shape.DepthUm(p, mesh.normals[v].cast<double>());
      if (d > depth[v]) {
        depth[v] = static_cast<float>(d);
        id[v] = static_cast<int32_t>(s);
      }
    }
  }
  // Coincident vertices (the sides of a crease) take the deepest member's move,
  // so the surface stays closed.
  const std::vector<uint32_t> canon = WeldByPosition(mesh);
  std::vector<uint32_t> leader(n);
  for (size_t v = 0; v < n; ++v) leader[v] = static_cast<uint32_t>(v);
  for (size_t v = 0; v < n; ++v) {
    uint32_t& l = leader[canon[v]];
    if (depth[v] > depth[l]) l = static_cast<uint32_t>(v);
  }
  const std::vector<Vec3f> before = mesh.positions;
  std::vector<uint8_t> moved(n, 0);
  for (size_t v = 0; v < n; ++v) {
    const uint32_t l = leader[canon[v]];
    if (depth[l] <= 0.0f) continue;
    const Vec3d dir = shapes[id[l]]->Direction(mesh.normals[l].cast<double>());
    mesh.positions[v] = (before[v].cast<double>() - dir * (depth[l] * 1e-3)).cast<float>();
    // Ground truth is cumulative over calls: a second call adds to the first.
    mesh.defect_depth_um[v] += depth[l];
    mesh.defect_id[v] = id[l];
    moved[v] = 1;
  }
  // New normals: the smooth normal turned by how much the facets turned, so
  // normals are unchanged exactly where the surface did not move.
  std::vector<uint8_t> ring(n, 0);
  for (const Triangle& t : mesh.triangles) {
    if (moved[t[0]] || moved[t[1]] || moved[t[2]]) ring[t[0]] = ring[t[1]] = ring[t[2]] = 1;
  }
  const std::vector<Vec3f> n_before = AngleWeightedNormals(mesh, before, ring);
  const std::vector<Vec3f> n_after = AngleWeightedNormals(mesh, mesh.positions, ring);
  for (size_t v = 0; v < n; ++v) {
    if (!ring[v]) continue;
    const Vec3f nn = mesh.normals[v] + (n_after[v] - n_before[v]);
    if (nn.norm() > 1e-6f) mesh.normals[v] = nn.normalized();
  }
  // Records.
  for (size_t s = 0; s < shapes.size(); ++s) {
    records[s].type = types[s];
    records[s].params = shapes[s]->params;
    records[s].center = shapes[s]->center;
  }
  for (size_t v = 0; v < n; ++v) {
    if (id[v] >= 0)
      records[id[v]].max_depth_um = std::max<double>(records[id[v]].max_depth_um, depth[v]);
  }
  for (size_t t = 0; t < mesh.triangles.size(); ++t) {
    const Triangle& tri = mesh.triangles[t];
    int32_t who = -1;
    int k = 0;
    for (uint32_t v : tri) {
      if (depth[v] > kMinDefectDepthUm && id[v] >= 0) {
        who = id[v];
        ++k;
      }
    }
    if (who >= 0) records[who].area_mm2 += TriangleArea(mesh, t) * k / 3.0;
  }
  return records;
}

}  // namespace flawforge::geometry
