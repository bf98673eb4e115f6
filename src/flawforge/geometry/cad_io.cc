#include "flawforge/geometry/cad_io.h"

#include <poll.h>
#include <sys/wait.h>
#include <unistd.h>

#include <BRepBndLib.hxx>
#include <BRepBuilderAPI_Sewing.hxx>
#include <BRepMesh_IncrementalMesh.hxx>
#include <BRepTools.hxx>
#include <BRep_Tool.hxx>
#include <Bnd_Box.hxx>
#include <GeomLProp_SLProps.hxx>
#include <Geom_Surface.hxx>
#include <IFSelect_ReturnStatus.hxx>
#include <IGESControl_Reader.hxx>
#include <IGESData_IGESEntity.hxx>
#include <IMeshTools_Parameters.hxx>
#include <Interface_InterfaceModel.hxx>
#include <Interface_Static.hxx>
#include <Message.hxx>
#include <Message_Messenger.hxx>
#include <Message_Printer.hxx>
#include <NCollection_DataMap.hxx>
#include <Poly_PolygonOnTriangulation.hxx>
#include <Poly_Triangulation.hxx>
#include <STEPControl_Reader.hxx>
#include <Standard_Failure.hxx>
#include <StepRepr_RepresentationItem.hxx>
#include <TCollection_HAsciiString.hxx>
#include <TopExp.hxx>
#include <TopExp_Explorer.hxx>
#include <TopTools_IndexedDataMapOfShapeListOfShape.hxx>
#include <TopTools_IndexedMapOfShape.hxx>
#include <TopTools_ShapeMapHasher.hxx>
#include <TopoDS.hxx>
#include <TopoDS_Edge.hxx>
#include <TopoDS_Face.hxx>
#include <TopoDS_Vertex.hxx>
#include <TransferBRep.hxx>
#include <Transfer_TransientProcess.hxx>
#include <XSControl_Reader.hxx>
#include <XSControl_TransferReader.hxx>
#include <XSControl_WorkSession.hxx>
#include <algorithm>
#include <cctype>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <csignal>
#include <cstring>
#include <filesystem>
#include <map>
#include <memory>
#include <mutex>
#include <numbers>
#include <sstream>
#include <string>
#include <tuple>
#include <type_traits>
#include <unordered_map>
#include <vector>

#include "flawforge/geometry/child_read.h"
#include "flawforge/util/error.h"
#include "flawforge/util/log.h"

namespace flawforge::geometry {
namespace {

// Sewing tolerance for loose faces, mm: closes the gaps CAD exporters leave
// between trimmed surfaces without merging real features.
constexpr double kSewingToleranceMm = 0.01;

std::string LowerExtension(const std::string& path) {
  std::string ext = std::filesystem::path(path).extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return ext;
}

bool IsIges(const std::string& path) {
  const std::string ext = LowerExtension(path);
  return ext == ".iges" || ext == ".igs";
}

// What the reading says along the way (in ReadCad's child process, the log
// keeps the lines for the parent: geometry/child_read.h).
void Note(bool warning, const std::string& text) {
  if (warning) {
    FF_LOG(Warning) << text;
  } else {
    FF_LOG(Debug) << text;
  }
}

// Open CASCADE's messages (transfer statistics, parser complaints) go to our
// log instead of stdout.
class LogPrinter : public Message_Printer {
 protected:
  void send(const TCollection_AsciiString& text, const Message_Gravity gravity) const override {
    Note(gravity >= Message_Fail, std::string("Open CASCADE: ") + text.ToCString());
  }
};

void RouteMessagesToLog() {
  static std::once_flag once;
  std::call_once(once, [] {
    const Handle(Message_Messenger)& messenger = Message::DefaultMessenger();
    messenger->ChangePrinters().Clear();
    messenger->AddPrinter(new LogPrinter());
  });
}

// A name the file gives an entity, or "" ("NONE" is what some exporters
// write for no name).
std::string EntityName(const Handle(Standard_Transient) & entity) {
  Handle(TCollection_HAsciiString) name;
  if (const auto item = Handle(StepRepr_RepresentationItem)::DownCast(entity); !item.IsNull()) {
    name = item->Name();
  } else if (const auto iges = Handle(IGESData_IGESEntity)::DownCast(entity);
             !iges.IsNull() && iges->HasName()) {
    name = iges->NameValue();
  }
  if (name.IsNull()) return {};
  std::string text = name->ToCString();
  while (!text.empty() && std::isspace(static_cast<unsigned char>(text.back()))) text.pop_back();
  if (text == "NONE") return {};
  return text;
}

// Names of shapes by their TShape (so that located instances in assemblies
// find the name of the shape they place).
using NameMap = std::unordered_map<const TopoDS_TShape*, std::string>;

NameMap CollectNames(const XSControl_Reader& reader) {
  NameMap names;
  const Handle(XSControl_WorkSession) ws = reader.WS();
  const Handle(Interface_InterfaceModel) model = ws->Model();
  const Handle(Transfer_TransientProcess) process = ws->TransferReader()->TransientProcess();
  if (model.IsNull() || process.IsNull()) return names;
  for (Standard_Integer i = 1; i <= model->NbEntities(); ++i) {
    const Handle(Standard_Transient) entity = model->Value(i);
    std::string name = EntityName(entity);
    if (name.empty()) continue;
    const TopoDS_Shape shape = TransferBRep::ShapeResult(process, entity);
    if (shape.IsNull()) continue;
    names.emplace(shape.TShape().get(), std::move(name));
  }
  return names;
}

std::string StatusText(IFSelect_ReturnStatus status) {
  switch (status) {
    case IFSelect_RetVoid:
      return "no data";
    case IFSelect_RetDone:
      return "done";
    case IFSelect_RetError:
      return "error in the data";
    case IFSelect_RetFail:
      return "the read failed";
    case IFSelect_RetStop:
      return "the read stopped";
  }
  return "unknown status";
}

// Reads and transfers the file into one shape with the names it gives its
// entities; lengths in mm.
TopoDS_Shape ReadShape(const std::string& path, NameMap& names) {
  const bool iges = IsIges(path);
  const char* kind = iges ? "IGES" : "STEP";
  std::unique_ptr<XSControl_Reader> reader;
  if (iges) {
    reader = std::make_unique<IGESControl_Reader>();
  } else {
    reader = std::make_unique<STEPControl_Reader>();
  }
  // The readers convert the file's length unit to this one (the constructors
  // above define the parameter).
  Interface_Static::SetCVal("xstep.cascade.unit", "MM");
  const IFSelect_ReturnStatus status = reader->ReadFile(path.c_str());
  if (status != IFSelect_RetDone) {
    throw Error(std::string("cannot read the ") + kind + " file (" + StatusText(status) + ")", path,
                std::string("give a complete ") + kind +
                    " file (export it again from the CAD program; a file cut short or "
                    "renamed from another format cannot be read)");
  }
  if (reader->TransferRoots() == 0 || reader->NbShapes() == 0) {
    throw Error(std::string("the ") + kind + " file holds no shape that can be transferred", path,
                "export the part as a solid or as surfaces (not only drawings, curves or "
                "points)");
  }
  TopoDS_Shape shape = reader->OneShape();
  if (shape.IsNull()) {
    throw Error(std::string("the ") + kind + " file holds no shape", path,
                "export the part as a solid or as surfaces");
  }
  names = CollectNames(*reader);
  return shape;
}

// Sews faces that belong to no shell (IGES trimmed surfaces, loose STEP
// faces), so that neighbouring faces share their edges and the mesh closes.
TopoDS_Shape SewLooseFaces(const TopoDS_Shape& shape, NameMap& names) {
  TopTools_IndexedDataMapOfShapeListOfShape shells_of_face;
  TopExp::MapShapesAndAncestors(shape, TopAbs_FACE, TopAbs_SHELL, shells_of_face);
  int loose = 0;
  for (Standard_Integer i = 1; i <= shells_of_face.Extent(); ++i) {
    if (shells_of_face(i).IsEmpty()) ++loose;
  }
  if (loose < 2) return shape;
  BRepBuilderAPI_Sewing sewing(kSewingToleranceMm);
  sewing.Add(shape);
  sewing.Perform();
  const TopoDS_Shape& sewn = sewing.SewedShape();
  if (sewn.IsNull()) return shape;
  for (Standard_Integer i = 1; i <= shells_of_face.Extent(); ++i) {
    const TopoDS_Shape& face = shells_of_face.FindKey(i);
    const auto it = names.find(face.TShape().get());
    if (it == names.end()) continue;
    const TopoDS_Shape& modified = sewing.Modified(face);
    if (!modified.IsNull()) names.emplace(modified.TShape().get(), it->second);
  }
  std::ostringstream line;
  line << "sewed " << loose << " loose faces: " << sewing.NbFreeEdges() << " free, "
       << sewing.NbContigousEdges() << " shared, " << sewing.NbMultipleEdges()
       << " multiple edges; result type " << sewn.ShapeType();
  Note(false, line.str());
  return sewn;
}

// Where the nodes of each edge and each vertex are, as the first face that
// was appended with them put them.
struct SharedNodes {
  NCollection_DataMap<TopoDS_Shape, std::vector<Vec3f>, TopTools_ShapeMapHasher> edges;
  NCollection_DataMap<TopoDS_Shape, Vec3f, TopTools_ShapeMapHasher> vertices;
};

// Moves `p` to where the first face put the node of `vertex`.
void ShareVertexNode(const TopoDS_Vertex& vertex, Vec3f& p, SharedNodes& shared) {
  if (const Vec3f* known = shared.vertices.Seek(vertex); known != nullptr) {
    p = *known;
  } else {
    shared.vertices.Bind(vertex, p);
  }
}

// BRepMesh discretises each edge once, but each face evaluates its own
// nodes on it (through its own parametric curve), so two faces may put a
// node of an edge or a corner a rounding error apart, and topology welds by
// exact position: the nodes are moved to where the first face put them.
void ShareEdgeNodes(const TopoDS_Face& face, const Handle(Poly_Triangulation) & tri,
                    const TopLoc_Location& location, std::vector<Vec3f>& positions,
                    SharedNodes& shared) {
  for (TopExp_Explorer it(face, TopAbs_EDGE); it.More(); it.Next()) {
    const TopoDS_Edge& edge = TopoDS::Edge(it.Current());
    const Handle(Poly_PolygonOnTriangulation)& poly =
        BRep_Tool::PolygonOnTriangulation(edge, tri, location);
    if (poly.IsNull() || poly->NbNodes() < 2) continue;
    std::vector<uint32_t> nodes;
    for (Standard_Integer i = 1; i <= poly->NbNodes(); ++i) {
      const Standard_Integer n = poly->Node(i);
      if (n < 1 || n > tri->NbNodes()) return;  // not this triangulation's polygon
      nodes.push_back(static_cast<uint32_t>(n - 1));
    }
    // The ends: each to the nearer of the edge's vertices.
    TopoDS_Vertex first, last;
    TopExp::Vertices(edge, first, last);
    if (!first.IsNull() && !last.IsNull()) {
      const gp_Pnt a = BRep_Tool::Pnt(first);
      const Vec3f pa(static_cast<float>(a.X()), static_cast<float>(a.Y()),
                     static_cast<float>(a.Z()));
      Vec3f& front = positions[nodes.front()];
      Vec3f& back = positions[nodes.back()];
      const bool front_is_first = (front - pa).squaredNorm() <= (back - pa).squaredNorm();
      ShareVertexNode(front_is_first ? first : last, front, shared);
      ShareVertexNode(front_is_first ? last : first, back, shared);
    }
    std::vector<Vec3f>* known = shared.edges.ChangeSeek(edge);
    if (known == nullptr) {
      std::vector<Vec3f> here;
      here.reserve(nodes.size());
      for (uint32_t n : nodes) here.push_back(positions[n]);
      shared.edges.Bind(edge, here);
      continue;
    }
    if (known->size() != nodes.size()) continue;
    // The other face may run along the edge the other way.
    const bool reverse = (positions[nodes.front()] - known->back()).squaredNorm() <
                         (positions[nodes.front()] - known->front()).squaredNorm();
    for (size_t i = 1; i + 1 < nodes.size(); ++i) {
      positions[nodes[i]] = (*known)[reverse ? nodes.size() - 1 - i : i];
    }
  }
}

// Appends the triangulation of `face` as one region; returns false when the
// face has no triangulation.
bool AppendFace(const TopoDS_Face& face, const std::string& region, TriangleMesh& out,
                std::vector<uint8_t>& no_normal, SharedNodes& shared) {
  TopLoc_Location location;
  const Handle(Poly_Triangulation)& tri = BRep_Tool::Triangulation(face, location);
  if (tri.IsNull() || tri->NbTriangles() == 0) return false;
  const gp_Trsf trsf = location.Transformation();
  const bool reversed = face.Orientation() == TopAbs_REVERSED;
  // BRep_Tool::Surface(face) carries the face's location, so its normals
  // are in the same frame as the transformed nodes.
  const Handle(Geom_Surface) surface = BRep_Tool::Surface(face);
  const bool has_uv = tri->HasUVNodes() && !surface.IsNull();
  TriangleMesh part;
  part.positions.reserve(static_cast<size_t>(tri->NbNodes()));
  part.normals.reserve(static_cast<size_t>(tri->NbNodes()));
  std::vector<uint8_t> missing;
  for (Standard_Integer i = 1; i <= tri->NbNodes(); ++i) {
    const gp_Pnt p = tri->Node(i).Transformed(trsf);
    part.positions.emplace_back(static_cast<float>(p.X()), static_cast<float>(p.Y()),
                                static_cast<float>(p.Z()));
    Vec3f n = Vec3f::Zero();
    bool defined = false;
    if (has_uv) {
      const gp_Pnt2d uv = tri->UVNode(i);
      GeomLProp_SLProps props(surface, uv.X(), uv.Y(), 1, 1e-9);
      if (props.IsNormalDefined()) {
        gp_Dir d = props.Normal();
        if (reversed) d.Reverse();
        n = Vec3f(static_cast<float>(d.X()), static_cast<float>(d.Y()), static_cast<float>(d.Z()));
        defined = true;
      }
    }
    part.normals.push_back(n);
    missing.push_back(defined ? 0 : 1);
  }
  ShareEdgeNodes(face, tri, location, part.positions, shared);
  part.triangles.reserve(static_cast<size_t>(tri->NbTriangles()));
  for (Standard_Integer t = 1; t <= tri->NbTriangles(); ++t) {
    Standard_Integer a = 0, b = 0, c = 0;
    tri->Triangle(t).Get(a, b, c);
    if (reversed) std::swap(b, c);
    part.triangles.push_back(
        {static_cast<uint32_t>(a - 1), static_cast<uint32_t>(b - 1), static_cast<uint32_t>(c - 1)});
  }
  part.AddRegion(region);
  out.Append(part);
  no_normal.insert(no_normal.end(), missing.begin(), missing.end());
  return true;
}

// Reads and tessellates the file in this process (ReadCad's child).
TriangleMesh Tessellate(const std::string& path, const MeshReadOptions& options) {
  RouteMessagesToLog();
  TriangleMesh mesh;
  try {
    NameMap names;
    TopoDS_Shape shape = SewLooseFaces(ReadShape(path, names), names);
    TopTools_IndexedMapOfShape faces;
    TopExp::MapShapes(shape, TopAbs_FACE, faces);
    if (faces.IsEmpty()) {
      throw Error("the CAD file holds no faces (only curves, points or empty solids)", path,
                  "export the part as a solid or as surfaces");
    }
    // The name of the solid each face belongs to, where the file names it.
    std::unordered_map<const TopoDS_TShape*, std::string> solid_of_face;
    for (TopExp_Explorer solid(shape, TopAbs_SOLID); solid.More(); solid.Next()) {
      const auto it = names.find(solid.Current().TShape().get());
      if (it == names.end()) continue;
      for (TopExp_Explorer face(solid.Current(), TopAbs_FACE); face.More(); face.Next()) {
        solid_of_face.emplace(face.Current().TShape().get(), it->second);
      }
    }
    // The size is checked before tessellating: a part kilometres across
    // (a wrong unit in the file) would take billions of triangles first.
    Bnd_Box box;
    BRepBndLib::AddOptimal(shape, box, /*useTriangulation=*/Standard_False,
                           /*useShapeTolerance=*/Standard_False);
    const double extent_mm = box.IsVoid() ? 0.0 : std::sqrt(box.SquareExtent());
    if (extent_mm > options.check.max_extent_mm) {
      throw Error("the CAD part is " + std::to_string(extent_mm) + " mm across, more than " +
                      std::to_string(options.check.max_extent_mm) + " mm",
                  path,
                  "check the length unit the CAD program exported (the file's own unit is "
                  "converted to mm), or raise max_extent_mm");
    }
    BRepTools::Clean(shape);
    IMeshTools_Parameters params;
    params.Deflection = options.chord_deflection_mm;
    params.Angle = options.angular_deflection_deg * std::numbers::pi / 180.0;
    params.Relative = Standard_False;
    // The caller's threads already run samples in parallel.
    params.InParallel = Standard_False;
    const BRepMesh_IncrementalMesh mesher(shape, params);
    std::vector<uint8_t> no_normal;
    SharedNodes shared;
    int unmeshed = 0;
    for (Standard_Integer i = 1; i <= faces.Extent(); ++i) {
      const TopoDS_Face& face = TopoDS::Face(faces(i));
      const std::string index = "face_" + std::to_string(i - 1);
      std::string region = index;
      if (const auto named = names.find(face.TShape().get()); named != names.end()) {
        region = named->second;
      } else if (const auto solid = solid_of_face.find(face.TShape().get());
                 solid != solid_of_face.end()) {
        region = solid->second + "." + index;
      }
      if (!AppendFace(face, region, mesh, no_normal, shared)) ++unmeshed;
    }
    if (unmeshed > 0) {
      Note(true, path + ": " + std::to_string(unmeshed) + " of " + std::to_string(faces.Extent()) +
                     " faces could not be tessellated and are left out (the mesh has holes "
                     "there)");
    }
    if (mesh.triangles.empty()) {
      throw Error("no face of the CAD file could be tessellated", path,
                  "check the file in a CAD viewer (its faces may be broken), or try a larger "
                  "chord_deflection_mm");
    }
    // Singular points (a cone's apex, a sphere's pole) have no surface
    // normal; they take the mean of their triangles' normals.
    if (std::find(no_normal.begin(), no_normal.end(), 1) != no_normal.end()) {
      const std::vector<Vec3f> fallback = AngleWeightedNormals(mesh, mesh.positions, no_normal);
      for (size_t v = 0; v < no_normal.size(); ++v) {
        if (no_normal[v] != 0) mesh.normals[v] = fallback[v];
      }
    }
  } catch (const Standard_Failure& e) {
    throw Error(std::string("Open CASCADE failed on the CAD file: ") + e.GetMessageString(), path,
                "check the file in a CAD viewer and export it again (STEP AP214/AP242 or IGES "
                "5.3)");
  }
  return mesh;
}

}  // namespace

bool IsCadPath(const std::string& path) {
  const std::string ext = LowerExtension(path);
  return ext == ".step" || ext == ".stp" || ext == ".iges" || ext == ".igs";
}

TriangleMesh ReadCad(const std::string& path, const MeshReadOptions& options) {
  options.Check();
  if (options.units != Units::kMm) {
    throw Error("units given for a STEP/IGES file", path,
                "leave `units` out: STEP and IGES files carry their length unit, which is "
                "converted to mm");
  }
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec)) {
    throw Error("CAD file not found", path,
                "check the path (relative paths are from the working directory)");
  }
  // Open CASCADE 7.6's STEP reader crashes on some malformed files (the
  // cad fuzz target found a null handle dereferenced in
  // StepGeom_Vector::Orientation), so it runs in a child process.
  const std::string key = "cad|" + FileIdentity(path) + "|" +
                          std::to_string(options.chord_deflection_mm) + "|" +
                          std::to_string(options.angular_deflection_deg) + "|" +
                          std::to_string(options.check.max_extent_mm);
  TriangleMesh mesh = ReadInChildProcess(
      path, "Open CASCADE's reader",
      "the file is malformed, or holds an entity the reader mishandles: check it in a CAD "
      "viewer and export it again (STEP AP214/AP242 or IGES 5.3), or export an STL",
      key, [&] { return Tessellate(path, options); });
  Validate(mesh, path, options.check);
  FF_LOG(Debug) << "read " << path << ": " << mesh.num_vertices() << " vertices, "
                << mesh.num_triangles() << " triangles, " << mesh.region_names.size() << " regions";
  return mesh;
}

}  // namespace flawforge::geometry
