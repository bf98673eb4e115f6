// The one boundary between flawforge and Embree 3: RAII owners of the
// device, the scene and its triangle geometry, and the ray queries the render
// core needs. Nothing outside embree.cc includes <embree3/rtcore.h> or calls
// rtc*; everything else works with the plain types declared here.
//
// Barycentrics follow Embree: a hit at (u, v) of triangle (a, b, c) lies at
// (1 - u - v) a + u b + v c.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <limits>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "flawforge/geometry/mesh.h"

// Embree's opaque handles, declared here so that callers need not include rtcore.h.
struct RTCDeviceTy;
struct RTCSceneTy;

namespace flawforge::render {

// How the Embree device is set up.
struct DeviceOptions {
  // Threads Embree may use to build the BVH; 0 means HardwareThreads(). Always
  // passed to Embree explicitly, so that it never grabs every core of a shared machine.
  int threads = 0;
  // Embree's own verbosity (0: silent; its messages still reach our log).
  int verbose = 0;
  void Check() const;
};

// An Embree device (RTCDevice). Its error callback writes to the flawforge log
// and remembers the message, so that the call that failed can throw a
// flawforge::Error carrying it.
class Device {
 public:
  // Creates the device with "threads=N,verbose=V"; throws flawforge::Error if
  // Embree refuses (e.g. an unsupported CPU).
  explicit Device(const DeviceOptions& options = {});
  ~Device();
  Device(const Device&) = delete;
  Device& operator=(const Device&) = delete;

  // The raw handle, for embree.cc only.
  RTCDeviceTy* handle() const { return device_; }
  // Threads passed to Embree.
  int threads() const { return threads_; }
  // Throws flawforge::Error naming `what` if Embree reported an error since
  // the last call (clears it).
  void ThrowIfError(const std::string& what) const;
  // Records an error Embree reported (called from its error callback).
  void RecordError(const std::string& message) const;

 private:
  RTCDeviceTy* device_ = nullptr;
  int threads_ = 1;
  mutable std::mutex mu_;
  mutable std::string last_error_;
};

// A ray: origin (mm), unit direction, and the interval [t_near, t_far] (mm).
struct Ray {
  Eigen::Vector3f origin = Eigen::Vector3f::Zero();
  Eigen::Vector3f direction = -Eigen::Vector3f::UnitZ();
  float t_near = 0.0f;
  float t_far = std::numeric_limits<float>::infinity();
};

// kN rays and their hits in the layout of Embree's RTCRayHitN (structure of
// arrays; the rays alone are its RTCRayN), filled in place by the caller for
// the packet queries of Scene; lanes whose valid[i] is 0 are not traced.
// time, mask, id and flags keep the values set here (Embree does not change
// them), so a packet reused for many queries sets them once. Set() also
// resets the lane's hit, as rtcIntersectN needs: set lanes well before the
// query (a block ahead), since a 64-byte load of fields just written lane
// by lane misses store forwarding.
template <int kN>
struct alignas(64) RayPacket {
  static constexpr int kLanes = kN;
  RayPacket() {
    for (int i = 0; i < kN; ++i) {
      time[i] = 0.0f;
      mask[i] = 0xFFFFFFFFu;
      id[i] = 0;
      flags[i] = 0;
      valid[i] = 0;
      geom_id[i] = prim_id[i] = inst_id[i] = 0xFFFFFFFFu;  // RTC_INVALID_GEOMETRY_ID
    }
  }
  float org_x[kN], org_y[kN], org_z[kN], t_near[kN];
  float dir_x[kN], dir_y[kN], dir_z[kN], time[kN];
  float t_far[kN];
  uint32_t mask[kN], id[kN], flags[kN];
  // The hit (IntersectPacket): unnormalised geometric normal, barycentrics,
  // triangle, mesh and instance ids.
  float ng_x[kN], ng_y[kN], ng_z[kN], u[kN], v[kN];
  uint32_t prim_id[kN], geom_id[kN], inst_id[kN];
  // -1: trace this lane; 0: skip it.
  alignas(64) int32_t valid[kN];

  void Set(int i, const Ray& ray) {
    org_x[i] = ray.origin.x();
    org_y[i] = ray.origin.y();
    org_z[i] = ray.origin.z();
    dir_x[i] = ray.direction.x();
    dir_y[i] = ray.direction.y();
    dir_z[i] = ray.direction.z();
    t_near[i] = ray.t_near;
    t_far[i] = ray.t_far;
    geom_id[i] = prim_id[i] = inst_id[i] = 0xFFFFFFFFu;
    valid[i] = -1;
  }
};

// The closest hit along a ray.
struct Hit {
  // Whether anything was hit (the other fields are meaningful only then).
  bool valid = false;
  // Index of the mesh in the scene (order of AddMesh).
  uint32_t mesh_id = 0;
  // Triangle index in that mesh.
  uint32_t triangle = 0;
  // Embree barycentrics: weights of the triangle's b and c vertices.
  float u = 0.0f, v = 0.0f;
  // Distance along the ray, mm (the direction is unit).
  float t = 0.0f;
  // Unit geometric normal, world frame, from the mesh's counter-clockwise
  // winding: it points out of the material whichever side the ray came from.
  Eigen::Vector3f geometric_normal = Eigen::Vector3f::UnitZ();
};

// An Embree scene of triangle meshes. Meshes are copied into padded buffers
// owned here (Embree reads 16 bytes past the last vertex) and kept, so that
// shading can interpolate their attributes after a hit.
class Scene {
 public:
  // `device` must outlive the scene.
  explicit Scene(const Device& device);
  ~Scene();
  Scene(const Scene&) = delete;
  Scene& operator=(const Scene&) = delete;

  // Adds a mesh; returns its mesh_id. Throws flawforge::Error (naming `where`)
  // for an empty mesh, non-finite positions or out-of-range indices. Call
  // Commit() before tracing.
  uint32_t AddMesh(geometry::TriangleMesh mesh, const std::string& where = "part");
  // Builds the BVH. Required after the last AddMesh.
  void Commit();

  // The closest hit along `ray` (hit.valid false if none).
  Hit Intersect(const Ray& ray) const;
  // Closest hits for many rays at once (Embree's stream API, faster for the
  // coherent rays of a camera pass); `hits` is resized to rays.size().
  void IntersectMany(const std::vector<Ray>& rays, std::vector<Hit>* hits) const;
  // Whether anything blocks `ray` within its interval (shadow rays).
  bool Occluded(const Ray& ray) const;
  // The same two queries for one packet (kN = 8 or 16: rtcIntersectN /
  // rtcOccludedN), with no copy of the rays: hits[i] and occluded[i] for the
  // valid lanes (others: an invalid hit, not occluded). `coherent`: the rays
  // are neighbours (a camera row, or the parallel shadow rays of one
  // directional light), so Embree traces them together. The packet's t_far is
  // overwritten (Embree's result).
  template <int kN>
  void IntersectPacket(RayPacket<kN>* rays, Hit* hits, bool coherent) const;
  template <int kN>
  void OccludedPacket(RayPacket<kN>* rays, bool* occluded, bool coherent) const;

  // The mesh `mesh_id` as added.
  const geometry::TriangleMesh& mesh(uint32_t mesh_id) const { return *meshes_[mesh_id].mesh; }
  // The shading tangent of a triangle, computed once: ∂p/∂u from its UVs
  // (unnormalised), or world x where the mesh has no UVs or they are degenerate.
  const Eigen::Vector3f& tangent(uint32_t mesh_id, uint32_t triangle) const {
    return meshes_[mesh_id].tangents[triangle];
  }
  // Number of meshes.
  size_t num_meshes() const { return meshes_.size(); }
  // Bounds of all meshes (zero box if empty).
  geometry::Bounds bounds() const { return bounds_; }

 private:
  struct MeshEntry {
    std::unique_ptr<geometry::TriangleMesh> mesh;
    // xyz per vertex plus one float of padding for Embree's SSE loads.
    std::vector<float> vertices;
    std::vector<uint32_t> indices;
    // Unit geometric normal per triangle (Hit::geometric_normal), computed once.
    std::vector<Eigen::Vector3f> face_normals;
    // tangent() per triangle.
    std::vector<Eigen::Vector3f> tangents;
  };
  Hit MakeHit(uint32_t geom_id, uint32_t prim_id, float u, float v, float t) const;

  const Device* device_;
  RTCSceneTy* scene_ = nullptr;
  std::vector<MeshEntry> meshes_;
  geometry::Bounds bounds_;
  bool committed_ = false;
};

}  // namespace flawforge::render
