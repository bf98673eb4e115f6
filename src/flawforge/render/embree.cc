#include "flawforge/render/embree.h"

#include <embree3/rtcore.h>

#include <cmath>
#include <cstddef>
#include <cstring>
#include <string>
#include <type_traits>
#include <utility>

#include "flawforge/util/error.h"
#include "flawforge/util/log.h"
#include "flawforge/util/thread_pool.h"

namespace flawforge::render {
namespace {

const char* ErrorName(RTCError code) {
  switch (code) {
    case RTC_ERROR_NONE:
      return "none";
    case RTC_ERROR_INVALID_ARGUMENT:
      return "invalid argument";
    case RTC_ERROR_INVALID_OPERATION:
      return "invalid operation";
    case RTC_ERROR_OUT_OF_MEMORY:
      return "out of memory";
    case RTC_ERROR_UNSUPPORTED_CPU:
      return "unsupported CPU";
    case RTC_ERROR_CANCELLED:
      return "cancelled";
    default:
      return "unknown error";
  }
}

// Embree calls this from whichever thread failed; it must not throw through C
// frames, so it only logs and records, and the wrapper that made the call throws.
void ErrorCallback(void* user, RTCError code, const char* message) {
  const std::string text =
      std::string("Embree ") + ErrorName(code) + ": " + (message != nullptr ? message : "");
  FF_LOG(Error) << text;
  if (user != nullptr) static_cast<const Device*>(user)->RecordError(text);
}

void FillRay(const Ray& in, RTCRay* out) {
  out->org_x = in.origin.x();
  out->org_y = in.origin.y();
  out->org_z = in.origin.z();
  out->dir_x = in.direction.x();
  out->dir_y = in.direction.y();
  out->dir_z = in.direction.z();
  out->tnear = in.t_near;
  out->tfar = in.t_far;
  out->time = 0.0f;
  out->mask = 0xFFFFFFFFu;
  out->id = 0;
  out->flags = 0;
}

void FillRayHit(const Ray& in, RTCRayHit* out) {
  FillRay(in, &out->ray);
  out->hit.geomID = RTC_INVALID_GEOMETRY_ID;
  out->hit.primID = RTC_INVALID_GEOMETRY_ID;
  out->hit.instID[0] = RTC_INVALID_GEOMETRY_ID;
}

// The unit normal of triangle `tri` from its counter-clockwise winding (not
// Embree's Ng, whose orientation convention differs from the mesh's),
// normalised in double for thin refined triangles.
Eigen::Vector3f FaceNormal(const std::vector<float>& vertices, const uint32_t* tri) {
  const auto vertex = [&](int k) {
    const float* p = &vertices[3 * static_cast<size_t>(tri[k])];
    return Eigen::Vector3d(p[0], p[1], p[2]);
  };
  const Eigen::Vector3d n = (vertex(1) - vertex(0)).cross(vertex(2) - vertex(0));
  const double len = n.norm();
  return len > 0.0 ? Eigen::Vector3f((n / len).cast<float>()) : Eigen::Vector3f::UnitZ();
}

// ∂p/∂u of triangle `t` from its UVs, or world x where there are none or
// they are degenerate.
Eigen::Vector3f UvTangent(const geometry::TriangleMesh& mesh, size_t t) {
  if (mesh.uvs.empty()) return Eigen::Vector3f::UnitX();
  const geometry::Triangle& tri = mesh.triangles[t];
  const Eigen::Vector3f e1 = mesh.positions[tri[1]] - mesh.positions[tri[0]];
  const Eigen::Vector3f e2 = mesh.positions[tri[2]] - mesh.positions[tri[0]];
  const Eigen::Vector2f d1 = mesh.uvs[tri[1]] - mesh.uvs[tri[0]];
  const Eigen::Vector2f d2 = mesh.uvs[tri[2]] - mesh.uvs[tri[0]];
  const float det = d1.x() * d2.y() - d1.y() * d2.x();
  if (!(std::abs(det) > 1e-20f)) return Eigen::Vector3f::UnitX();
  const Eigen::Vector3f dpdu = (d2.y() * e1 - d1.y() * e2) / det;
  return dpdu.squaredNorm() > 0.0f ? dpdu : Eigen::Vector3f::UnitX();
}

// A query context, flagged coherent for neighbouring rays.
RTCIntersectContext Context(bool coherent) {
  RTCIntersectContext context;
  rtcInitIntersectContext(&context);
  if (coherent) context.flags = RTC_INTERSECT_CONTEXT_FLAG_COHERENT;
  return context;
}

}  // namespace

void DeviceOptions::Check() const {
  FF_CHECK_OPTION(threads >= 0, "threads", "use 0 (all hardware threads) or a positive count");
  FF_CHECK_OPTION(verbose >= 0 && verbose <= 3, "verbose", "use an Embree verbosity in 0..3");
}

Device::Device(const DeviceOptions& options) {
  options.Check();
  threads_ = options.threads > 0 ? options.threads : HardwareThreads();
  // set_affinity=0: the machine is shared, pinning threads would fight the other processes.
  const std::string config = "threads=" + std::to_string(threads_) +
                             ",verbose=" + std::to_string(options.verbose) + ",set_affinity=0";
  device_ = rtcNewDevice(config.c_str());
  if (device_ == nullptr) {
    throw Error("Embree could not create a device (" +
                    std::string(ErrorName(rtcGetDeviceError(nullptr))) + ")",
                "config \"" + config + "\"",
                "check that the CPU supports SSE2 and that libembree3 is installed");
  }
  rtcSetDeviceErrorFunction(device_, ErrorCallback, this);
}

Device::~Device() {
  if (device_ != nullptr) rtcReleaseDevice(device_);
}

void Device::RecordError(const std::string& message) const {
  std::lock_guard<std::mutex> lock(mu_);
  if (last_error_.empty()) last_error_ = message;
}

void Device::ThrowIfError(const std::string& what) const {
  const RTCError code = rtcGetDeviceError(device_);
  std::string message;
  {
    std::lock_guard<std::mutex> lock(mu_);
    message.swap(last_error_);
  }
  if (code == RTC_ERROR_NONE && message.empty()) return;
  if (message.empty()) message = std::string("Embree ") + ErrorName(code);
  throw Error(what + " failed: " + message, "ray tracing (Embree)",
              code == RTC_ERROR_OUT_OF_MEMORY ? "use a coarser mesh or less refinement"
                                              : "report this with the recipe that caused it");
}

Scene::Scene(const Device& device) : device_(&device) {
  scene_ = rtcNewScene(device.handle());
  device.ThrowIfError("creating a scene");
  // Robust traversal: thin refined triangles must not leak rays through shared edges.
  rtcSetSceneFlags(scene_, RTC_SCENE_FLAG_ROBUST);
  rtcSetSceneBuildQuality(scene_, RTC_BUILD_QUALITY_HIGH);
}

Scene::~Scene() {
  if (scene_ != nullptr) rtcReleaseScene(scene_);
}

uint32_t Scene::AddMesh(geometry::TriangleMesh mesh, const std::string& where) {
  FF_CHECK_MSG(!committed_, "AddMesh after Commit");
  if (mesh.positions.empty() || mesh.triangles.empty()) {
    throw Error("the mesh to render is empty (" + std::to_string(mesh.num_vertices()) +
                    " vertices, " + std::to_string(mesh.num_triangles()) + " triangles)",
                where, "check the part's parameters or the mesh file");
  }
  MeshEntry entry;
  entry.vertices.resize(3 * mesh.num_vertices() + 1, 0.0f);
  for (size_t i = 0; i < mesh.num_vertices(); ++i) {
    const Eigen::Vector3f& p = mesh.positions[i];
    if (!p.allFinite()) {
      throw Error("vertex " + std::to_string(i) + " of the mesh to render is not finite", where,
                  "check the mesh file or the placement for NaN/inf values");
    }
    for (int k = 0; k < 3; ++k) entry.vertices[3 * i + k] = p[k];
  }
  entry.indices.resize(3 * mesh.num_triangles() + 1, 0u);
  entry.face_normals.resize(mesh.num_triangles());
  for (size_t t = 0; t < mesh.num_triangles(); ++t) {
    for (int k = 0; k < 3; ++k) {
      const uint32_t index = mesh.triangles[t][k];
      if (index >= mesh.num_vertices()) {
        throw Error("triangle " + std::to_string(t) + " refers to vertex " + std::to_string(index) +
                        " of " + std::to_string(mesh.num_vertices()),
                    where, "the mesh is corrupt; re-export it");
      }
      entry.indices[3 * t + k] = index;
    }
    entry.face_normals[t] = FaceNormal(entry.vertices, &entry.indices[3 * t]);
  }
  entry.tangents.resize(mesh.num_triangles());
  for (size_t t = 0; t < mesh.num_triangles(); ++t) entry.tangents[t] = UvTangent(mesh, t);

  RTCGeometry geom = rtcNewGeometry(device_->handle(), RTC_GEOMETRY_TYPE_TRIANGLE);
  device_->ThrowIfError("creating a triangle geometry");
  rtcSetSharedGeometryBuffer(geom, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3,
                             entry.vertices.data(), 0, 3 * sizeof(float), mesh.num_vertices());
  rtcSetSharedGeometryBuffer(geom, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3, entry.indices.data(),
                             0, 3 * sizeof(uint32_t), mesh.num_triangles());
  rtcCommitGeometry(geom);
  const uint32_t id = rtcAttachGeometry(scene_, geom);
  // The scene holds its own reference; ours is no longer needed.
  rtcReleaseGeometry(geom);
  device_->ThrowIfError("adding a mesh to the scene");
  FF_CHECK(id == meshes_.size());

  const geometry::Bounds b = geometry::ComputeBounds(mesh);
  if (meshes_.empty()) {
    bounds_ = b;
  } else {
    bounds_.lo = bounds_.lo.cwiseMin(b.lo);
    bounds_.hi = bounds_.hi.cwiseMax(b.hi);
  }
  entry.mesh = std::make_unique<geometry::TriangleMesh>(std::move(mesh));
  meshes_.push_back(std::move(entry));
  return id;
}

void Scene::Commit() {
  rtcCommitScene(scene_);
  device_->ThrowIfError("building the ray-tracing acceleration structure");
  committed_ = true;
}

Hit Scene::MakeHit(uint32_t geom_id, uint32_t prim_id, float u, float v, float t) const {
  Hit hit;
  if (geom_id == RTC_INVALID_GEOMETRY_ID) return hit;
  hit.valid = true;
  hit.mesh_id = geom_id;
  hit.triangle = prim_id;
  hit.u = u;
  hit.v = v;
  hit.t = t;
  hit.geometric_normal = meshes_[geom_id].face_normals[prim_id];
  return hit;
}

Hit Scene::Intersect(const Ray& ray) const {
  FF_CHECK_MSG(committed_, "Intersect before Commit");
  RTCIntersectContext context = Context(/*coherent=*/false);
  RTCRayHit rh;
  FillRayHit(ray, &rh);
  rtcIntersect1(scene_, &context, &rh);
  return MakeHit(rh.hit.geomID, rh.hit.primID, rh.hit.u, rh.hit.v, rh.ray.tfar);
}

void Scene::IntersectMany(const std::vector<Ray>& rays, std::vector<Hit>* hits) const {
  FF_CHECK_MSG(committed_, "IntersectMany before Commit");
  std::vector<RTCRayHit> rh(rays.size());
  for (size_t i = 0; i < rays.size(); ++i) FillRayHit(rays[i], &rh[i]);
  RTCIntersectContext context = Context(/*coherent=*/true);
  if (!rh.empty()) {
    rtcIntersect1M(scene_, &context, rh.data(), static_cast<unsigned int>(rh.size()),
                   sizeof(RTCRayHit));
  }
  hits->resize(rays.size());
  for (size_t i = 0; i < rays.size(); ++i) {
    (*hits)[i] =
        MakeHit(rh[i].hit.geomID, rh[i].hit.primID, rh[i].hit.u, rh[i].hit.v, rh[i].ray.tfar);
  }
}

namespace {

// RayPacket<kN> is RTCRayHitN byte for byte (its rays RTCRayN), so Embree
// reads and writes it in place.
template <int kN, typename EmbreeRayHit>
constexpr bool SameLayout() {
  using P = RayPacket<kN>;
  using EmbreeRay = decltype(EmbreeRayHit::ray);
  using EmbreeHit = decltype(EmbreeRayHit::hit);
  constexpr size_t hit = offsetof(EmbreeRayHit, hit);
  return sizeof(P::org_x) == sizeof(EmbreeRay::org_x) && offsetof(P, org_x) == 0 &&
         offsetof(P, org_y) == offsetof(EmbreeRay, org_y) &&
         offsetof(P, org_z) == offsetof(EmbreeRay, org_z) &&
         offsetof(P, t_near) == offsetof(EmbreeRay, tnear) &&
         offsetof(P, dir_x) == offsetof(EmbreeRay, dir_x) &&
         offsetof(P, dir_y) == offsetof(EmbreeRay, dir_y) &&
         offsetof(P, dir_z) == offsetof(EmbreeRay, dir_z) &&
         offsetof(P, time) == offsetof(EmbreeRay, time) &&
         offsetof(P, t_far) == offsetof(EmbreeRay, tfar) &&
         offsetof(P, mask) == offsetof(EmbreeRay, mask) &&
         offsetof(P, id) == offsetof(EmbreeRay, id) &&
         offsetof(P, flags) == offsetof(EmbreeRay, flags) && offsetof(EmbreeRayHit, ray) == 0 &&
         offsetof(P, ng_x) == hit + offsetof(EmbreeHit, Ng_x) &&
         offsetof(P, ng_y) == hit + offsetof(EmbreeHit, Ng_y) &&
         offsetof(P, ng_z) == hit + offsetof(EmbreeHit, Ng_z) &&
         offsetof(P, u) == hit + offsetof(EmbreeHit, u) &&
         offsetof(P, v) == hit + offsetof(EmbreeHit, v) &&
         offsetof(P, prim_id) == hit + offsetof(EmbreeHit, primID) &&
         offsetof(P, geom_id) == hit + offsetof(EmbreeHit, geomID) &&
         offsetof(P, inst_id) == hit + offsetof(EmbreeHit, instID) &&
         sizeof(EmbreeHit::instID) == sizeof(P::inst_id) &&
         offsetof(P, valid) >= sizeof(EmbreeRayHit);
}
static_assert(SameLayout<8, RTCRayHit8>() && SameLayout<16, RTCRayHit16>());

}  // namespace

template <int kN>
void Scene::IntersectPacket(RayPacket<kN>* rays, Hit* hits, bool coherent) const {
  static_assert(kN == 8 || kN == 16);
  FF_CHECK_MSG(committed_, "IntersectPacket before Commit");
  RTCIntersectContext context = Context(coherent);
  // In place: the packet is RTCRayHitN (its hits reset by RayPacket::Set).
  if constexpr (kN == 8) {
    rtcIntersect8(rays->valid, scene_, &context, reinterpret_cast<RTCRayHit8*>(rays));
  } else {
    rtcIntersect16(rays->valid, scene_, &context, reinterpret_cast<RTCRayHit16*>(rays));
  }
  for (int i = 0; i < kN; ++i) {
    hits[i] = rays->valid[i] != 0 ? MakeHit(rays->geom_id[i], rays->prim_id[i], rays->u[i],
                                            rays->v[i], rays->t_far[i])
                                  : Hit();
  }
}

template <int kN>
void Scene::OccludedPacket(RayPacket<kN>* rays, bool* occluded, bool coherent) const {
  static_assert(kN == 8 || kN == 16);
  FF_CHECK_MSG(committed_, "OccludedPacket before Commit");
  RTCIntersectContext context = Context(coherent);
  if constexpr (kN == 8) {
    rtcOccluded8(rays->valid, scene_, &context, reinterpret_cast<RTCRay8*>(rays));
  } else {
    rtcOccluded16(rays->valid, scene_, &context, reinterpret_cast<RTCRay16*>(rays));
  }
  // Embree marks an occluded ray by setting tfar to -inf.
  for (int i = 0; i < kN; ++i) {
    occluded[i] = rays->valid[i] != 0 && rays->t_far[i] < 0.0f && std::isinf(rays->t_far[i]);
  }
}

template void Scene::IntersectPacket<8>(RayPacket<8>*, Hit*, bool) const;
template void Scene::IntersectPacket<16>(RayPacket<16>*, Hit*, bool) const;
template void Scene::OccludedPacket<8>(RayPacket<8>*, bool*, bool) const;
template void Scene::OccludedPacket<16>(RayPacket<16>*, bool*, bool) const;

bool Scene::Occluded(const Ray& ray) const {
  FF_CHECK_MSG(committed_, "Occluded before Commit");
  RTCIntersectContext context = Context(/*coherent=*/false);
  RTCRay r;
  FillRay(ray, &r);
  rtcOccluded1(scene_, &context, &r);
  // Embree marks an occluded ray by setting tfar to -inf.
  return r.tfar < 0.0f && std::isinf(r.tfar);
}

}  // namespace flawforge::render
