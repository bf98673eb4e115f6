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

// What the reading says along the way. The reading runs in a child process
// (ReadCad), where the log must not be used: another thread of the parent
// may have held the log's mutex at the fork. The child keeps the lines and
// sends them back with its result; the parent logs them.
struct Notes {
  bool in_child = false;
  std::vector<std::pair<bool, std::string>> lines;  // (warning, text)
};

Notes& ReadingNotes() {
  static Notes notes;
  return notes;
}

void Note(bool warning, const std::string& text) {
  Notes& notes = ReadingNotes();
  if (notes.in_child) {
    notes.lines.emplace_back(warning, text);
  } else if (warning) {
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

// ----------------------------------------------------------------- the child
//
// Open CASCADE's readers crash on some malformed files (the fuzzer found a
// null handle dereferenced inside StepGeom_Vector::Orientation for a STEP
// file with one number changed). So each file is read and tessellated in a
// child process: a crash there is an error naming the file here, and the
// reader's process-wide state cannot leak from one file into the next. The
// child sends back its notes and either the mesh or the flawforge::Error.

void PutBytes(std::string& out, const void* data, size_t n) {
  out.append(static_cast<const char*>(data), n);
}

void PutSize(std::string& out, uint64_t n) { PutBytes(out, &n, sizeof(n)); }

void PutString(std::string& out, const std::string& s) {
  PutSize(out, s.size());
  out += s;
}

template <typename T>
void PutVector(std::string& out, const std::vector<T>& v) {
  static_assert(std::is_trivially_copyable_v<T>);
  PutSize(out, v.size());
  PutBytes(out, v.data(), v.size() * sizeof(T));
}

// Eigen's fixed-size vectors, coordinate by coordinate.
template <int N>
void PutPoints(std::string& out, const std::vector<Eigen::Matrix<float, N, 1>>& v) {
  PutSize(out, v.size());
  for (const auto& p : v) PutBytes(out, p.data(), N * sizeof(float));
}

// Reads what PutBytes wrote; a short message is the child's failure.
class Reader {
 public:
  explicit Reader(const std::string& bytes) : bytes_(bytes) {}
  void Get(void* data, size_t n) {
    if (n > bytes_.size() - at_) throw InternalError("the CAD reader's reply is cut short");
    std::memcpy(data, bytes_.data() + at_, n);
    at_ += n;
  }
  uint64_t Size() {
    uint64_t n = 0;
    Get(&n, sizeof(n));
    return n;
  }
  std::string String() {
    const uint64_t n = Size();
    if (n > bytes_.size() - at_) throw InternalError("the CAD reader's reply is cut short");
    std::string s = bytes_.substr(at_, n);
    at_ += n;
    return s;
  }
  template <int N>
  std::vector<Eigen::Matrix<float, N, 1>> Points() {
    const uint64_t n = Size();
    if (n > (bytes_.size() - at_) / (N * sizeof(float))) {
      throw InternalError("the CAD reader's reply is cut short");
    }
    std::vector<Eigen::Matrix<float, N, 1>> v(n);
    for (auto& p : v) Get(p.data(), N * sizeof(float));
    return v;
  }
  template <typename T>
  std::vector<T> Vector() {
    const uint64_t n = Size();
    if (n > (bytes_.size() - at_) / sizeof(T)) {
      throw InternalError("the CAD reader's reply is cut short");
    }
    std::vector<T> v(n);
    Get(v.data(), n * sizeof(T));
    return v;
  }

 private:
  const std::string& bytes_;
  size_t at_ = 0;
};

[[noreturn]] void RunChild(int fd, const std::string& path, const MeshReadOptions& options) {
  ReadingNotes().in_child = true;
  std::string out;
  try {
    const TriangleMesh mesh = Tessellate(path, options);
    out += '\x00';
    PutPoints(out, mesh.positions);
    PutPoints(out, mesh.normals);
    PutPoints(out, mesh.uvs);
    PutVector(out, mesh.triangles);
    PutVector(out, mesh.region);
    PutSize(out, mesh.region_names.size());
    for (const std::string& name : mesh.region_names) PutString(out, name);
  } catch (const Error& e) {
    out.assign(1, '\x01');
    PutString(out, e.what_text());
    PutString(out, e.where());
    PutString(out, e.fix());
  } catch (const std::exception& e) {
    out.assign(1, '\x02');
    PutString(out, e.what());
  }
  const Notes& notes = ReadingNotes();
  PutSize(out, notes.lines.size());
  for (const auto& [warning, text] : notes.lines) {
    out += warning ? '\x01' : '\x00';
    PutString(out, text);
  }
  for (size_t at = 0; at < out.size();) {
    const ssize_t n = ::write(fd, out.data() + at, out.size() - at);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) ::_exit(3);
    at += static_cast<size_t>(n);
  }
  ::_exit(0);
}

// How long the child may take: a large assembly tessellates in minutes; a
// child that sends nothing for this long is stuck, and is killed.
constexpr int kChildSilenceLimitS = 1800;

TriangleMesh TessellateInChild(const std::string& path, const MeshReadOptions& options) {
  int fds[2];
  if (::pipe(fds) != 0) {
    throw Error(std::string("cannot start the CAD reader: ") + std::strerror(errno), path,
                "free system resources (open files, processes) and try again");
  }
  const pid_t pid = ::fork();
  if (pid < 0) {
    const int err = errno;
    ::close(fds[0]);
    ::close(fds[1]);
    throw Error(std::string("cannot start the CAD reader: ") + std::strerror(err), path,
                "free memory or processes and try again");
  }
  if (pid == 0) {
    ::close(fds[0]);
    RunChild(fds[1], path, options);
  }
  ::close(fds[1]);
  std::string reply;
  bool stuck = false;
  char buf[1 << 16];
  for (;;) {
    pollfd p{fds[0], POLLIN, 0};
    const int ready = ::poll(&p, 1, kChildSilenceLimitS * 1000);
    if (ready < 0 && errno == EINTR) continue;
    if (ready <= 0) {
      stuck = true;
      break;
    }
    const ssize_t n = ::read(fds[0], buf, sizeof(buf));
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) break;
    reply.append(buf, static_cast<size_t>(n));
  }
  ::close(fds[0]);
  if (stuck) ::kill(pid, SIGKILL);
  int status = 0;
  while (::waitpid(pid, &status, 0) < 0 && errno == EINTR) {
  }
  if (stuck) {
    throw Error("the CAD reader sent nothing for " + std::to_string(kChildSilenceLimitS) +
                    " s and was stopped",
                path, "check the file in a CAD viewer; simplify or split a very large assembly");
  }
  if (WIFSIGNALED(status) || reply.empty()) {
    const std::string how = WIFSIGNALED(status)
                                ? std::string("crashed (") + strsignal(WTERMSIG(status)) + ")"
                                : "ended without a result";
    throw Error("Open CASCADE's reader " + how + " on this CAD file", path,
                "the file is malformed, or holds an entity the reader mishandles: check it in a "
                "CAD viewer and export it again (STEP AP214/AP242 or IGES 5.3), or export an STL");
  }
  Reader in(reply);
  char kind = 0;
  in.Get(&kind, 1);
  TriangleMesh mesh;
  std::string what, where, fix;
  if (kind == 0) {
    mesh.positions = in.Points<3>();
    mesh.normals = in.Points<3>();
    mesh.uvs = in.Points<2>();
    mesh.triangles = in.Vector<Triangle>();
    mesh.region = in.Vector<int32_t>();
    const uint64_t regions = in.Size();
    for (uint64_t i = 0; i < regions; ++i) mesh.region_names.push_back(in.String());
  } else if (kind == 1) {
    what = in.String();
    where = in.String();
    fix = in.String();
  } else {
    what = in.String();
  }
  const uint64_t lines = in.Size();
  for (uint64_t i = 0; i < lines; ++i) {
    char warning = 0;
    in.Get(&warning, 1);
    const std::string text = in.String();
    if (warning != 0) {
      FF_LOG(Warning) << text;
    } else {
      FF_LOG(Debug) << text;
    }
  }
  if (kind == 1) throw Error(what, where, fix);
  if (kind != 0) throw InternalError("the CAD reader failed: " + what);
  return mesh;
}

// Meshes read in this process, by file (path, size, time) and reading
// options: a scene builds its part once per sample, and a CAD file is read
// and tessellated once.
struct CacheKey {
  std::string path;
  uintmax_t bytes = 0;
  int64_t mtime_ns = 0;
  double chord = 0, angle = 0, max_extent = 0;
  auto Tie() const { return std::tie(path, bytes, mtime_ns, chord, angle, max_extent); }
  bool operator<(const CacheKey& o) const { return Tie() < o.Tie(); }
};

std::mutex& CacheMutex() {
  static std::mutex m;
  return m;
}

std::map<CacheKey, std::shared_ptr<const TriangleMesh>>& Cache() {
  static std::map<CacheKey, std::shared_ptr<const TriangleMesh>> cache;
  return cache;
}

// Files kept at once; a run reads one or a few.
constexpr size_t kCachedFiles = 8;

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
  CacheKey key;
  key.path = std::filesystem::absolute(path, ec).lexically_normal().string();
  key.bytes = std::filesystem::file_size(path, ec);
  key.mtime_ns = std::chrono::duration_cast<std::chrono::nanoseconds>(
                     std::filesystem::last_write_time(path, ec).time_since_epoch())
                     .count();
  key.chord = options.chord_deflection_mm;
  key.angle = options.angular_deflection_deg;
  key.max_extent = options.check.max_extent_mm;
  std::shared_ptr<const TriangleMesh> cached;
  {
    // One reader at a time (and the others then take its mesh).
    const std::lock_guard<std::mutex> lock(CacheMutex());
    auto& cache = Cache();
    if (const auto it = cache.find(key); it != cache.end()) {
      cached = it->second;
    } else {
      cached = std::make_shared<const TriangleMesh>(TessellateInChild(path, options));
      if (cache.size() >= kCachedFiles) cache.clear();
      cache.emplace(key, cached);
    }
  }
  TriangleMesh mesh = *cached;
  Validate(mesh, path, options.check);
  FF_LOG(Debug) << "read " << path << ": " << mesh.num_vertices() << " vertices, "
                << mesh.num_triangles() << " triangles, " << mesh.region_names.size() << " regions";
  return mesh;
}

}  // namespace flawforge::geometry
