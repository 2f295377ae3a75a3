// Embree 3 backs the ray caster: it is packaged in Debian, fast on CPUs, and (unlike Open3D's
// RaycastingScene on this machine) returns correct hits. Each mesh lives in its own Embree scene,
// instanced into a top-level scene, so moving a mesh only updates an instance transform.
#include "drystone/model/raycast.hpp"

#include "drystone/model/assert.hpp"

#include <embree3/rtcore.h>

#include <cstring>
#include <stdexcept>
#include <string>
#include <vector>

namespace drystone::model {

struct RayCaster::Impl {
  struct Entry {
    RTCScene scene{nullptr};
    unsigned instance_id{RTC_INVALID_GEOMETRY_ID};
    Transform pose{Transform::Identity()};
    bool enabled{true};
    bool removed{false};
  };
  RTCDevice device{nullptr};
  RTCScene top{nullptr};
  std::vector<Entry> entries;
  std::vector<GeometryId> instance_to_geometry;
  bool dirty{true};

  Impl() {
    // One thread: the callers parallelise queries themselves; Embree's own TBB pool would
    // oversubscribe the two cores.
    device = rtcNewDevice("threads=1");
    if (!device) throw std::runtime_error("Embree: cannot create device (error " + std::to_string(rtcGetDeviceError(nullptr)) + ")");
    top = rtcNewScene(device);
    rtcSetSceneFlags(top, RTC_SCENE_FLAG_DYNAMIC | RTC_SCENE_FLAG_ROBUST);
  }
  ~Impl() {
    for (auto& e : entries)
      if (e.scene) rtcReleaseScene(e.scene);
    if (top) rtcReleaseScene(top);
    if (device) rtcReleaseDevice(device);
  }

  const Entry& entry(GeometryId id) const {
    DRYSTONE_DEMAND(id >= 0 && static_cast<std::size_t>(id) < entries.size() && !entries[id].removed,
                    "unknown ray caster geometry id");
    return entries[id];
  }
  Entry& entry(GeometryId id) { return const_cast<Entry&>(static_cast<const Impl*>(this)->entry(id)); }

  static void set_instance_transform(RTCGeometry instance, const Transform& pose) {
    float m[12];  // column-major 3x4
    for (int c = 0; c < 4; ++c)
      for (int r = 0; r < 3; ++r) m[c * 3 + r] = static_cast<float>(pose.matrix()(r, c));
    rtcSetGeometryTransform(instance, 0, RTC_FORMAT_FLOAT3X4_COLUMN_MAJOR, m);
  }
};

RayCaster::RayCaster() : impl_(std::make_unique<Impl>()) {}
RayCaster::~RayCaster() = default;
RayCaster::RayCaster(RayCaster&&) noexcept = default;
RayCaster& RayCaster::operator=(RayCaster&&) noexcept = default;

GeometryId RayCaster::add_mesh(const TriangleMesh& mesh, const Transform& pose) {
  auto& im = *impl_;
  RTCScene scene = rtcNewScene(im.device);
  // Robust (watertight) traversal: without it rays through a shared edge can slip between the
  // two triangles, and a LiDAR would see through a closed stone.
  rtcSetSceneFlags(scene, RTC_SCENE_FLAG_ROBUST);
  RTCGeometry geometry = rtcNewGeometry(im.device, RTC_GEOMETRY_TYPE_TRIANGLE);
  // Embree reads vertex buffers 16 bytes at a time: rtcSetNewGeometryBuffer pads as needed.
  auto* vertices = static_cast<float*>(rtcSetNewGeometryBuffer(geometry, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3,
                                                                3 * sizeof(float), mesh.vertices.size()));
  for (std::size_t i = 0; i < mesh.vertices.size(); ++i)
    for (int k = 0; k < 3; ++k) vertices[3 * i + k] = static_cast<float>(mesh.vertices[i][k]);
  auto* indices = static_cast<unsigned*>(rtcSetNewGeometryBuffer(geometry, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3,
                                                                  3 * sizeof(unsigned), mesh.faces.size()));
  for (std::size_t f = 0; f < mesh.faces.size(); ++f)
    for (int k = 0; k < 3; ++k) indices[3 * f + k] = static_cast<unsigned>(mesh.faces[f][k]);
  rtcCommitGeometry(geometry);
  rtcAttachGeometry(scene, geometry);
  rtcReleaseGeometry(geometry);
  rtcCommitScene(scene);

  RTCGeometry instance = rtcNewGeometry(im.device, RTC_GEOMETRY_TYPE_INSTANCE);
  rtcSetGeometryInstancedScene(instance, scene);
  rtcSetGeometryTimeStepCount(instance, 1);
  Impl::set_instance_transform(instance, pose);
  rtcCommitGeometry(instance);
  const unsigned instance_id = rtcAttachGeometry(im.top, instance);
  rtcReleaseGeometry(instance);

  const auto id = static_cast<GeometryId>(im.entries.size());
  im.entries.push_back({scene, instance_id, pose, true, false});
  if (im.instance_to_geometry.size() <= instance_id) im.instance_to_geometry.resize(instance_id + 1, kNoGeometry);
  im.instance_to_geometry[instance_id] = id;
  im.dirty = true;
  return id;
}

void RayCaster::set_pose(GeometryId id, const Transform& pose) {
  auto& e = impl_->entry(id);
  e.pose = pose;
  RTCGeometry instance = rtcGetGeometry(impl_->top, e.instance_id);
  Impl::set_instance_transform(instance, pose);
  rtcCommitGeometry(instance);
  impl_->dirty = true;
}

Transform RayCaster::pose(GeometryId id) const { return impl_->entry(id).pose; }

void RayCaster::set_enabled(GeometryId id, bool enabled) {
  auto& e = impl_->entry(id);
  if (e.enabled == enabled) return;
  e.enabled = enabled;
  RTCGeometry instance = rtcGetGeometry(impl_->top, e.instance_id);
  if (enabled) rtcEnableGeometry(instance);
  else rtcDisableGeometry(instance);
  impl_->dirty = true;
}

void RayCaster::remove(GeometryId id) {
  auto& e = impl_->entry(id);
  rtcDetachGeometry(impl_->top, e.instance_id);
  impl_->instance_to_geometry[e.instance_id] = kNoGeometry;
  rtcReleaseScene(e.scene);
  e.scene = nullptr;
  e.removed = true;
  impl_->dirty = true;
}

void RayCaster::commit() {
  if (!impl_->dirty) return;
  rtcCommitScene(impl_->top);
  impl_->dirty = false;
}

std::size_t RayCaster::size() const {
  std::size_t n = 0;
  for (const auto& e : impl_->entries) n += e.removed ? 0 : 1;
  return n;
}

namespace {

RTCRayHit make_ray(const Ray& ray, Vector3& unit_direction) {
  unit_direction = ray.direction.normalized();
  RTCRayHit rh;
  std::memset(&rh, 0, sizeof rh);
  rh.ray.org_x = static_cast<float>(ray.origin.x());
  rh.ray.org_y = static_cast<float>(ray.origin.y());
  rh.ray.org_z = static_cast<float>(ray.origin.z());
  rh.ray.dir_x = static_cast<float>(unit_direction.x());
  rh.ray.dir_y = static_cast<float>(unit_direction.y());
  rh.ray.dir_z = static_cast<float>(unit_direction.z());
  rh.ray.tnear = static_cast<float>(ray.min_distance);
  rh.ray.tfar = std::isfinite(ray.max_distance) ? static_cast<float>(ray.max_distance) : std::numeric_limits<float>::infinity();
  rh.ray.mask = 0xFFFFFFFFu;
  rh.ray.flags = 0;
  rh.hit.geomID = RTC_INVALID_GEOMETRY_ID;
  rh.hit.instID[0] = RTC_INVALID_GEOMETRY_ID;
  return rh;
}

}  // namespace

RayHit RayCaster::cast(const Ray& ray) const {
  DRYSTONE_DEMAND(!impl_->dirty, "RayCaster::cast before commit()");
  Vector3 direction;
  RTCRayHit rh = make_ray(ray, direction);
  RTCIntersectContext context;
  rtcInitIntersectContext(&context);
  rtcIntersect1(impl_->top, &context, &rh);
  RayHit hit;
  if (rh.hit.geomID == RTC_INVALID_GEOMETRY_ID) return hit;
  const unsigned instance = rh.hit.instID[0];
  if (instance >= impl_->instance_to_geometry.size()) return hit;
  hit.geometry = impl_->instance_to_geometry[instance];
  hit.face = static_cast<std::int32_t>(rh.hit.primID);
  hit.distance = rh.ray.tfar;
  hit.point = ray.origin + hit.distance * direction;
  // Ng is in the instanced (mesh) frame and not normalised.
  const Vector3 local_normal(rh.hit.Ng_x, rh.hit.Ng_y, rh.hit.Ng_z);
  hit.normal = (impl_->entries[hit.geometry].pose.linear() * local_normal).normalized();
  return hit;
}

void RayCaster::cast(std::span<const Ray> rays, std::span<RayHit> hits) const {
  DRYSTONE_DEMAND(rays.size() == hits.size(), "ray and hit spans differ in size");
  for (std::size_t i = 0; i < rays.size(); ++i) hits[i] = cast(rays[i]);
}

bool RayCaster::occluded(const Ray& ray) const {
  DRYSTONE_DEMAND(!impl_->dirty, "RayCaster::occluded before commit()");
  Vector3 direction;
  RTCRayHit rh = make_ray(ray, direction);
  RTCIntersectContext context;
  rtcInitIntersectContext(&context);
  rtcOccluded1(impl_->top, &context, &rh.ray);
  return rh.ray.tfar < 0.0f;  // Embree sets tfar = -inf on occlusion
}

}  // namespace drystone::model
