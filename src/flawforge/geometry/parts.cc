#include "flawforge/geometry/parts.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <filesystem>

#include "flawforge/geometry/cad_io.h"
#include "flawforge/util/error.h"

namespace flawforge::geometry {
namespace {

int Segments(double length_mm, double edge_mm) {
  return std::max(1, static_cast<int>(std::ceil(length_mm / edge_mm - 1e-9)));
}

// Coordinates -lo .. hi split into n equal steps, computed once so that every
// face using them gets bit-identical shared vertices (watertight welding).
std::vector<float> Steps(double lo, double hi, int n) {
  std::vector<float> v(n + 1);
  for (int i = 0; i <= n; ++i) v[i] = static_cast<float>(lo + (hi - lo) * i / n);
  v[0] = static_cast<float>(lo);
  v[n] = static_cast<float>(hi);
  return v;
}

// Appends the triangles of an (nu+1) x (nv+1) vertex grid starting at `base`
// (row-major in u); `flip` reverses the winding. `wrap_u` joins the last
// column to the first.
void GridTriangles(TriangleMesh& m, uint32_t base, int nu, int nv, bool flip, bool wrap_u = false) {
  const int cols = wrap_u ? nu : nu + 1;
  for (int j = 0; j < nv; ++j) {
    for (int i = 0; i < nu; ++i) {
      const int i1 = wrap_u ? (i + 1) % nu : i + 1;
      const uint32_t a = base + j * cols + i, b = base + j * cols + i1;
      const uint32_t c = base + (j + 1) * cols + i1, d = base + (j + 1) * cols + i;
      if (flip) {
        m.triangles.push_back({a, c, b});
        m.triangles.push_back({a, d, c});
      } else {
        m.triangles.push_back({a, b, c});
        m.triangles.push_back({a, c, d});
      }
    }
  }
}

// A planar face of the plate: a grid over axes (au, av) at `fixed` on axis af.
TriangleMesh AxisFace(const std::vector<float>& us, int au, const std::vector<float>& vs, int av,
                      int af, float fixed, const Vec3f& normal, const std::string& region) {
  TriangleMesh f;
  const int nu = static_cast<int>(us.size()) - 1, nv = static_cast<int>(vs.size()) - 1;
  for (int j = 0; j <= nv; ++j) {
    for (int i = 0; i <= nu; ++i) {
      Vec3f p;
      p[au] = us[i];
      p[av] = vs[j];
      p[af] = fixed;
      f.positions.push_back(p);
      f.normals.push_back(normal);
      f.uvs.emplace_back(static_cast<float>(i) / nu, static_cast<float>(j) / nv);
    }
  }
  Vec3f eu = Vec3f::Zero(), ev = Vec3f::Zero();
  eu[au] = 1;
  ev[av] = 1;
  GridTriangles(f, 0, nu, nv, eu.cross(ev).dot(normal) < 0);
  f.AddRegion(region);
  return f;
}

// Generated parts are bounded like read meshes (MeshCheckOptions::max_triangles
// of the refinement): a tiny edge length on a large part would otherwise ask
// for hundreds of millions of triangles and exhaust memory before any check.
constexpr double kMaxGeneratedTriangles = 2e7;

void CheckGeneratedTriangles(double triangles, const char* part) {
  if (triangles > kMaxGeneratedTriangles) {
    throw Error("the " + std::string(part) + " would have up to about " +
                    std::to_string(static_cast<int64_t>(triangles)) +
                    " triangles, more than 20000000",
                {}, "raise edge_length_mm (defects refine the mesh locally where needed)")
        .WithField("edge_length_mm");
  }
}

}  // namespace

void PlateOptions::Check() const {
  FF_CHECK_OPTION(width_mm > 0 && width_mm <= 1e4, "width_mm", "use a width in (0, 10000] mm");
  FF_CHECK_OPTION(height_mm > 0 && height_mm <= 1e4, "height_mm", "use a height in (0, 10000] mm");
  FF_CHECK_OPTION(thickness_mm >= 0 && thickness_mm <= 1e4, "thickness_mm",
                  "use 0 (a sheet) or a positive thickness in mm");
  FF_CHECK_OPTION(edge_length_mm > 0, "edge_length_mm", "use a positive edge length in mm");
  FF_CHECK_OPTION(std::max(width_mm, height_mm) / edge_length_mm <= 1e4, "edge_length_mm",
                  "use at most 10000 segments per side (a coarser mesh; defects refine locally)");
  // Two faces of (w / e) × (h / e) quads, two triangles each.
  CheckGeneratedTriangles(
      4.0 * std::ceil(width_mm / edge_length_mm) * std::ceil(height_mm / edge_length_mm), "plate");
}

void CylinderOptions::Check() const {
  FF_CHECK_OPTION(radius_mm > 0 && radius_mm <= 1e4, "radius_mm", "use a radius in (0, 10000] mm");
  FF_CHECK_OPTION(length_mm > 0 && length_mm <= 1e4, "length_mm", "use a length in (0, 10000] mm");
  FF_CHECK_OPTION(angle_deg > 0 && angle_deg <= 360, "angle_deg", "use a span in (0, 360] degrees");
  FF_CHECK_OPTION(wall == "inner" || wall == "outer", "wall", "use inner or outer");
  FF_CHECK_OPTION(edge_length_mm > 0, "edge_length_mm", "use a positive edge length in mm");
  FF_CHECK_OPTION(std::max(length_mm, radius_mm * angle_deg * M_PI / 180) / edge_length_mm <= 1e4,
                  "edge_length_mm", "use at most 10000 segments per side");
  CheckGeneratedTriangles(2.0 * std::ceil(length_mm / edge_length_mm) *
                              std::ceil(radius_mm * angle_deg * M_PI / 180 / edge_length_mm),
                          "cylinder");
}

void BladeOptions::Check() const {
  FF_CHECK_OPTION(naca.size() == 4 && std::all_of(naca.begin(), naca.end(), ::isdigit), "naca",
                  "give four digits, e.g. \"0012\" or \"2412\" (quote it in YAML)");
  if (naca.size() == 4) {
    const int m = naca[0] - '0', p = naca[1] - '0', t = std::stoi(naca.substr(2));
    FF_CHECK_OPTION(t >= 1 && t <= 40, "naca", "use a thickness of 01..40 %");
    FF_CHECK_OPTION((m == 0) == (p == 0), "naca",
                    "give camber and its position together (e.g. 2412) or neither (00TT)");
  }
  FF_CHECK_OPTION(chord_mm > 0 && chord_mm <= 1e4, "chord_mm", "use a chord in (0, 10000] mm");
  FF_CHECK_OPTION(span_mm > 0 && span_mm <= 1e4, "span_mm", "use a span in (0, 10000] mm");
  FF_CHECK_OPTION(std::abs(twist_root_deg) <= 90, "twist_root_deg", "use |twist| <= 90 degrees");
  FF_CHECK_OPTION(std::abs(twist_tip_deg) <= 90, "twist_tip_deg", "use |twist| <= 90 degrees");
  FF_CHECK_OPTION(fillet_radius_mm >= 0 && fillet_radius_mm < span_mm, "fillet_radius_mm",
                  "use a fillet radius in [0, span_mm)");
  FF_CHECK_OPTION(platform_margin_mm > 0, "platform_margin_mm", "use a positive margin in mm");
  FF_CHECK_OPTION(platform_thickness_mm > 0, "platform_thickness_mm",
                  "use a positive thickness in mm");
  FF_CHECK_OPTION(chord_segments >= 4 && chord_segments <= 4096, "chord_segments",
                  "use 4..4096 segments");
  FF_CHECK_OPTION(span_segments >= 1 && span_segments <= 4096, "span_segments",
                  "use 1..4096 segments");
  FF_CHECK_OPTION(fillet_segments >= 1 && fillet_segments <= 256, "fillet_segments",
                  "use 1..256 segments");
  FF_CHECK_OPTION(platform_rings >= 1 && platform_rings <= 256, "platform_rings",
                  "use 1..256 rings");
  FF_CHECK_OPTION(edge_length_mm >= 0, "edge_length_mm", "use 0 (segment counts) or a length");
  FF_CHECK_OPTION(edge_region_fraction > 0 && edge_region_fraction < 0.5, "edge_region_fraction",
                  "use a chord fraction in (0, 0.5)");
}

NacaSection EvalNaca(const std::string& code, double x) {
  const double m = (code[0] - '0') / 100.0, p = (code[1] - '0') / 10.0;
  const double t = std::stoi(code.substr(2)) / 100.0;
  NacaSection s;
  const double sx = std::sqrt(std::max(x, 0.0));
  s.thickness =
      5.0 * t *
      (0.2969 * sx - 0.1260 * x - 0.3516 * x * x + 0.2843 * x * x * x - 0.1036 * x * x * x * x);
  if (m > 0 && p > 0) {
    if (x < p) {
      s.camber = m / (p * p) * (2 * p * x - x * x);
      s.slope = 2 * m / (p * p) * (p - x);
    } else {
      s.camber = m / ((1 - p) * (1 - p)) * ((1 - 2 * p) + 2 * p * x - x * x);
      s.slope = 2 * m / ((1 - p) * (1 - p)) * (p - x);
    }
  }
  return s;
}

TriangleMesh MakePlate(const PlateOptions& o) {
  o.Check();
  const int nx = Segments(o.width_mm, o.edge_length_mm);
  const int ny = Segments(o.height_mm, o.edge_length_mm);
  const auto xs = Steps(-o.width_mm / 2, o.width_mm / 2, nx);
  const auto ys = Steps(-o.height_mm / 2, o.height_mm / 2, ny);
  TriangleMesh m = AxisFace(xs, 0, ys, 1, 2, 0.0f, Vec3f(0, 0, 1), "top");
  if (o.thickness_mm > 0) {
    const auto zs = Steps(-o.thickness_mm, 0.0, Segments(o.thickness_mm, o.edge_length_mm));
    m.Append(AxisFace(xs, 0, ys, 1, 2, zs.front(), Vec3f(0, 0, -1), "bottom"));
    m.Append(AxisFace(ys, 1, zs, 2, 0, xs.front(), Vec3f(-1, 0, 0), "side"));
    m.Append(AxisFace(ys, 1, zs, 2, 0, xs.back(), Vec3f(1, 0, 0), "side"));
    m.Append(AxisFace(xs, 0, zs, 2, 1, ys.front(), Vec3f(0, -1, 0), "side"));
    m.Append(AxisFace(xs, 0, zs, 2, 1, ys.back(), Vec3f(0, 1, 0), "side"));
  }
  return m;
}

TriangleMesh MakeCylinder(const CylinderOptions& o) {
  o.Check();
  const double span = o.angle_deg * M_PI / 180.0;
  const bool full = o.angle_deg >= 360.0;
  const int nt = std::max(full ? 3 : 1, Segments(o.radius_mm * span, o.edge_length_mm));
  const int nz = Segments(o.length_mm, o.edge_length_mm);
  const auto zs = Steps(-o.length_mm / 2, o.length_mm / 2, nz);
  const bool inner = o.wall == "inner";
  const double theta0 = M_PI / 2 - span / 2;
  TriangleMesh m;
  const int cols = full ? nt : nt + 1;
  for (int j = 0; j <= nz; ++j) {
    for (int i = 0; i < cols; ++i) {
      const double th = theta0 + span * i / nt;
      const Vec3f radial(static_cast<float>(std::cos(th)), static_cast<float>(std::sin(th)), 0);
      m.positions.emplace_back(static_cast<float>(o.radius_mm * std::cos(th)),
                               static_cast<float>(o.radius_mm * std::sin(th)), zs[j]);
      m.normals.push_back(inner ? Vec3f(-radial) : radial);
      m.uvs.emplace_back(static_cast<float>(i) / nt, static_cast<float>(j) / nz);
    }
  }
  // u = angle, v = z: e_theta x e_z is the outward radial direction.
  GridTriangles(m, 0, nt, nz, inner, full);
  m.AddRegion("wall");
  return m;
}

TriangleMesh MakeBlade(const BladeOptions& o_in) {
  BladeOptions o = o_in;
  o.Check();
  if (o.edge_length_mm > 0) {
    // Arc length of one side is a little over the chord.
    o.chord_segments = std::clamp(Segments(1.05 * o.chord_mm, o.edge_length_mm), 4, 4096);
    o.span_segments =
        std::clamp(Segments(o.span_mm - o.fillet_radius_mm, o.edge_length_mm), 1, 4096);
  }
  const int nc = o.chord_segments;
  const int ring = 2 * nc;  // unique points around a section; index 2nc repeats the TE
  // Section points in chord units, CCW seen from +z: TE, suction side to LE,
  // pressure side back to TE.
  std::vector<Eigen::Vector2d> sec(ring + 1);
  std::vector<double> station(ring + 1);
  std::vector<bool> upper(ring + 1);
  for (int k = 0; k <= ring; ++k) {
    const bool up = k <= nc;
    const int s = up ? nc - k : k - nc;
    const double x = 0.5 * (1.0 - std::cos(M_PI * s / nc));
    const NacaSection n = EvalNaca(o.naca, x);
    const double th = std::atan(n.slope);
    const double sign = up ? 1.0 : -1.0;
    sec[k] = Eigen::Vector2d(x - sign * n.thickness * std::sin(th),
                             n.camber + sign * n.thickness * std::cos(th));
    station[k] = x;
    upper[k] = up;
  }
  sec[0] = sec[ring] = Eigen::Vector2d(1.0, EvalNaca(o.naca, 1.0).camber);
  sec[nc] = Eigen::Vector2d(0.0, 0.0);
  // In-plane outward normals, for the fillet's offset (the TE gets the bisector).
  std::vector<Eigen::Vector2d> out2(ring + 1);
  for (int k = 0; k <= ring; ++k) {
    const int prev = k == 0 ? ring - 1 : k - 1;
    const int next = k == ring ? 1 : k + 1;
    const Eigen::Vector2d t = (sec[next] - sec[prev]).normalized();
    out2[k] = Eigen::Vector2d(t.y(), -t.x());
  }
  const double c = o.chord_mm, rf = o.fillet_radius_mm;
  auto place = [&](int k, double z, double offset_mm) {
    const double twist =
        (o.twist_root_deg + (o.twist_tip_deg - o.twist_root_deg) * z / o.span_mm) * M_PI / 180.0;
    const Eigen::Vector2d q = (sec[k] - Eigen::Vector2d(0.25, 0.0)) * c + offset_mm * out2[k];
    const Eigen::Vector2d r = Eigen::Rotation2Dd(twist) * q;
    return Vec3f(static_cast<float>(r.x()), static_cast<float>(r.y()), static_cast<float>(z));
  };
  // Rows of the wall: the fillet's quarter circle, then the straight span.
  std::vector<double> row_z, row_offset;
  const int nf = rf > 0 ? o.fillet_segments : 0;
  for (int i = 0; i < nf; ++i) {
    const double a = 0.5 * M_PI * i / nf;
    row_z.push_back(rf - rf * std::cos(a));
    row_offset.push_back(rf - rf * std::sin(a));
  }
  for (int i = 0; i <= o.span_segments; ++i) {
    row_z.push_back(rf + (o.span_mm - rf) * i / o.span_segments);
    row_offset.push_back(0.0);
  }
  const int rows = static_cast<int>(row_z.size());

  TriangleMesh wall;
  const int suction = wall.AddRegion("suction_side"), pressure = wall.AddRegion("pressure_side");
  const int le = wall.AddRegion("leading_edge"), te = wall.AddRegion("trailing_edge");
  const int fillet = wall.AddRegion("fillet");
  for (int r = 0; r < rows; ++r) {
    for (int k = 0; k <= ring; ++k) {
      wall.positions.push_back(k == ring ? wall.positions[r * (ring + 1)]
                                         : place(k, row_z[r], row_offset[r]));
      wall.uvs.emplace_back(static_cast<float>(k) / ring, static_cast<float>(row_z[r] / o.span_mm));
      int reg = upper[k] ? suction : pressure;
      if (station[k] < o.edge_region_fraction) reg = le;
      if (station[k] > 1.0 - o.edge_region_fraction) reg = te;
      if (r < nf) reg = fillet;
      wall.region.push_back(reg);
    }
  }
  GridTriangles(wall, 0, ring, rows - 1, false);
  RecomputeNormals(wall);

  // Tip cap: strips between the two sides at equal chord stations.
  TriangleMesh cap;
  const uint32_t top = (rows - 1) * (ring + 1);
  for (int k = 0; k < ring; ++k) {
    cap.positions.push_back(wall.positions[top + k]);
    cap.normals.emplace_back(0, 0, 1);
    cap.uvs.emplace_back(static_cast<float>(sec[k].x()), static_cast<float>(sec[k].y()));
  }
  for (int s = 0; s < nc; ++s) {
    const uint32_t u0 = nc - s, u1 = nc - s - 1, l0 = nc + s, l1 = (nc + s + 1) % ring;
    if (l1 != u1) cap.triangles.push_back({l0, l1, u1});
    if (l0 != u0) cap.triangles.push_back({l0, u1, u0});
  }
  cap.AddRegion("tip");

  // Platform: rings from the fillet's foot out to a rectangle, then its sides and bottom.
  std::vector<Vec3f> foot(ring);
  for (int k = 0; k < ring; ++k) foot[k] = wall.positions[k];
  Eigen::Vector2f lo = foot[0].head<2>(), hi = lo;
  for (const Vec3f& p : foot) {
    lo = lo.cwiseMin(p.head<2>());
    hi = hi.cwiseMax(p.head<2>());
  }
  const float margin = static_cast<float>(o.platform_margin_mm);
  lo -= Eigen::Vector2f::Constant(margin);
  hi += Eigen::Vector2f::Constant(margin);
  // Rays from a point inside the section (mid chord on the camber line); the
  // section is star-shaped from there, so the rings never fold.
  const Vec3f mid = place(nc / 2, 0.0, 0.0);  // a suction-side point near mid chord
  const Vec3f mid_low = place(nc + nc / 2, 0.0, 0.0);
  const Eigen::Vector2f centre = 0.5f * (mid.head<2>() + mid_low.head<2>());
  std::vector<Vec3f> rim(ring);
  for (int k = 0; k < ring; ++k) {
    const Eigen::Vector2f d = foot[k].head<2>() - centre;
    float s = std::numeric_limits<float>::infinity();
    for (int a = 0; a < 2; ++a) {
      if (d[a] > 0) s = std::min(s, (hi[a] - centre[a]) / d[a]);
      if (d[a] < 0) s = std::min(s, (lo[a] - centre[a]) / d[a]);
    }
    const Eigen::Vector2f q = centre + s * d;
    rim[k] = Vec3f(q.x(), q.y(), 0.0f);
  }
  TriangleMesh plat;
  const int nr = o.platform_rings;
  const Eigen::Vector2f ext = hi - lo;
  for (int m = 0; m <= nr; ++m) {
    for (int k = 0; k < ring; ++k) {
      const float t = static_cast<float>(m) / nr;
      Vec3f p = m == 0 ? foot[k] : m == nr ? rim[k] : Vec3f(foot[k] + t * (rim[k] - foot[k]));
      if (m != 0) p.z() = 0.0f;
      plat.positions.push_back(p);
      plat.normals.emplace_back(0, 0, 1);
      plat.uvs.emplace_back((p.x() - lo.x()) / ext.x(), (p.y() - lo.y()) / ext.y());
    }
  }
  // u runs CCW, v outward: u x v points down, so flip for an upward face.
  GridTriangles(plat, 0, ring, nr, true, true);
  const float zb = static_cast<float>(-o.platform_thickness_mm);
  const uint32_t side0 = static_cast<uint32_t>(plat.positions.size());
  for (int m = 0; m < 2; ++m) {
    for (int k = 0; k < ring; ++k) {
      const Vec3f p = m == 0 ? rim[k] : Vec3f(rim[k].x(), rim[k].y(), zb);
      plat.positions.push_back(p);
      plat.normals.emplace_back(0, 0, 0);
      plat.uvs.emplace_back(static_cast<float>(k) / ring, m == 0 ? 1.0f : 0.0f);
    }
  }
  TriangleMesh side;  // separate normals from the top face: the rim is a sharp edge
  side.positions.assign(plat.positions.begin() + side0, plat.positions.end());
  side.uvs.assign(plat.uvs.begin() + side0, plat.uvs.end());
  plat.positions.resize(side0);
  plat.normals.resize(side0);
  plat.uvs.resize(side0);
  // u runs CCW, v downward: u x v points outward.
  GridTriangles(side, 0, ring, 1, true, true);
  RecomputeNormals(side);
  TriangleMesh bottom;
  for (int k = 0; k < ring; ++k) {
    bottom.positions.push_back(side.positions[ring + k]);
    bottom.normals.emplace_back(0, 0, -1);
    bottom.uvs.push_back(plat.uvs[nr * ring + k]);
  }
  bottom.positions.emplace_back(centre.x(), centre.y(), zb);
  bottom.normals.emplace_back(0, 0, -1);
  bottom.uvs.emplace_back((centre.x() - lo.x()) / ext.x(), (centre.y() - lo.y()) / ext.y());
  for (int k = 0; k < ring; ++k) {
    bottom.triangles.push_back({static_cast<uint32_t>(ring), static_cast<uint32_t>((k + 1) % ring),
                                static_cast<uint32_t>(k)});
  }
  plat.AddRegion("platform");
  side.AddRegion("platform");
  bottom.AddRegion("platform");

  TriangleMesh blade = std::move(wall);
  blade.Append(cap);
  blade.Append(plat);
  blade.Append(side);
  blade.Append(bottom);
  return blade;
}

void PartOptions::Check() const {
  FF_CHECK_OPTION(type == "plate" || type == "cylinder" || type == "blade" || type == "mesh",
                  "type", "use plate, cylinder, blade or mesh");
  if (type == "plate") plate.Check();
  if (type == "cylinder") cylinder.Check();
  if (type == "blade") blade.Check();
  if (type == "mesh") {
    FF_CHECK_OPTION(!mesh_path.empty(), "path", "give the mesh file's path");
    read.Check();
  }
  placement.Check();
}

PartOptions ParsePart(const recipe::Dict& d) {
  PartOptions o;
  o.type = d.GetEnum("type", o.type, {"plate", "cylinder", "blade", "mesh"});
  if (o.type == "plate") {
    PlateOptions& p = o.plate;
    p.width_mm = d.GetDouble("width_mm", p.width_mm);
    p.height_mm = d.GetDouble("height_mm", p.height_mm);
    p.thickness_mm = d.GetDouble("thickness_mm", p.thickness_mm);
    p.edge_length_mm = d.GetDouble("edge_length_mm", p.edge_length_mm);
  } else if (o.type == "cylinder") {
    CylinderOptions& c = o.cylinder;
    c.radius_mm = d.GetDouble("radius_mm", c.radius_mm);
    c.length_mm = d.GetDouble("length_mm", c.length_mm);
    c.angle_deg = d.GetDouble("angle_deg", c.angle_deg);
    c.wall = d.GetEnum("wall", c.wall, {"inner", "outer"});
    c.edge_length_mm = d.GetDouble("edge_length_mm", c.edge_length_mm);
  } else if (o.type == "blade") {
    BladeOptions& b = o.blade;
    b.naca = d.GetString("naca", b.naca);
    b.chord_mm = d.GetDouble("chord_mm", b.chord_mm);
    b.span_mm = d.GetDouble("span_mm", b.span_mm);
    b.twist_root_deg = d.GetDouble("twist_root_deg", b.twist_root_deg);
    b.twist_tip_deg = d.GetDouble("twist_tip_deg", b.twist_tip_deg);
    b.fillet_radius_mm = d.GetDouble("fillet_radius_mm", b.fillet_radius_mm);
    b.platform_margin_mm = d.GetDouble("platform_margin_mm", b.platform_margin_mm);
    b.platform_thickness_mm = d.GetDouble("platform_thickness_mm", b.platform_thickness_mm);
    b.chord_segments = static_cast<int>(d.GetInt("chord_segments", b.chord_segments));
    b.span_segments = static_cast<int>(d.GetInt("span_segments", b.span_segments));
    b.fillet_segments = static_cast<int>(d.GetInt("fillet_segments", b.fillet_segments));
    b.platform_rings = static_cast<int>(d.GetInt("platform_rings", b.platform_rings));
    b.edge_length_mm = d.GetDouble("edge_length_mm", b.edge_length_mm);
    b.edge_region_fraction = d.GetDouble("edge_region_fraction", b.edge_region_fraction);
  } else {
    // `mesh: {path, units, ...}` or the same keys directly in `part:`.
    const recipe::Dict m = d.Has("mesh") ? d.Child("mesh") : d;
    o.mesh_path = m.RequireString("path");
    namespace fs = std::filesystem;
    const fs::path rel = fs::path(m.file()).parent_path() / o.mesh_path;
    std::error_code ec;
    if (fs::path(o.mesh_path).is_relative() && !fs::exists(o.mesh_path, ec) &&
        fs::exists(rel, ec)) {
      o.mesh_path = rel.string();
    }
    if (IsCadPath(o.mesh_path)) {
      // STEP/IGES: the unit comes from the file, normals from the exact
      // surfaces; the tessellation is ours to choose.
      for (const char* key : {"units", "crease_angle_deg"}) {
        if (m.Has(key)) {
          m.Fail(key, "does not apply to a STEP/IGES file",
                 std::string("leave it out: ") +
                     (std::string(key) == "units"
                          ? "the file's own length unit is converted to mm"
                          : "normals come from the exact surfaces, faces meet in creases"));
        }
      }
      o.read.chord_deflection_mm = m.GetDouble("chord_deflection_mm", o.read.chord_deflection_mm);
      o.read.angular_deflection_deg =
          m.GetDouble("angular_deflection_deg", o.read.angular_deflection_deg);
    } else {
      for (const char* key : {"chord_deflection_mm", "angular_deflection_deg"}) {
        if (m.Has(key)) {
          m.Fail(key, "applies only to STEP/IGES files",
                 "leave it out for a mesh file, or give a .step/.stp/.iges/.igs path");
        }
      }
      const std::string units = m.GetEnum("units", "mm", {"mm", "m", "inch"});
      o.read.units = ParseUnits(units, m.LocationOf("units"));
      o.read.crease_angle_deg = m.GetDouble("crease_angle_deg", o.read.crease_angle_deg);
    }
    o.read.check.max_extent_mm = m.GetDouble("max_extent_mm", o.read.check.max_extent_mm);
    o.read.check.max_triangles = m.GetInt("max_triangles", o.read.check.max_triangles);
    o.read.check.allow_non_manifold =
        m.GetBool("allow_non_manifold", o.read.check.allow_non_manifold);
    m.Checked([&] { o.read.Check(); });
    if (d.Has("mesh") && m.Has("placement")) {
      const recipe::Dict pl = m.Child("placement");
      o.placement.translation_mm = pl.GetDoubles("translation_mm", o.placement.translation_mm);
      o.placement.rotation_deg = pl.GetDoubles("rotation_deg", o.placement.rotation_deg);
      o.placement.scale = pl.GetDouble("scale", o.placement.scale);
      pl.Checked([&] { o.placement.Check(); });
    }
  }
  if (d.Has("placement")) {
    const recipe::Dict pl = d.Child("placement");
    o.placement.translation_mm = pl.GetDoubles("translation_mm", o.placement.translation_mm);
    o.placement.rotation_deg = pl.GetDoubles("rotation_deg", o.placement.rotation_deg);
    o.placement.scale = pl.GetDouble("scale", o.placement.scale);
    pl.Checked([&] { o.placement.Check(); });
  }
  d.Checked([&] { o.Check(); });
  return o;
}

TriangleMesh MakePart(const PartOptions& o) {
  o.Check();
  TriangleMesh m;
  if (o.type == "plate") m = MakePlate(o.plate);
  if (o.type == "cylinder") m = MakeCylinder(o.cylinder);
  if (o.type == "blade") m = MakeBlade(o.blade);
  if (o.type == "mesh") m = ReadMesh(o.mesh_path, o.read);
  ApplyPlacement(m, o.placement);
  m.EnsureDefectArrays();
  return m;
}

}  // namespace flawforge::geometry
