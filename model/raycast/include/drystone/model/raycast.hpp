#pragma once
/// @file raycast.hpp
/// Ray casting against triangle meshes (Embree 3 underneath): the simulated LiDARs, the planner's
/// search-space surface and scoring rays, and test scanners all use this one caster.
///
/// A RayCaster holds meshes, each placed in the scene by a rigid transform (scene_T_mesh) that can
/// change between queries (arm links, a held stone). Units: metres; directions need not be unit
/// length (they are normalised), distances are along the normalised direction.
///
/// Thread-safety: add/remove/set_pose/set_enabled/commit are NOT thread-safe and must not overlap
/// queries. After commit(), cast() may be called from any number of threads at once.

#include "drystone/model/mesh.hpp"

#include <cstdint>
#include <limits>
#include <memory>
#include <span>

namespace drystone::model {

using GeometryId = std::int32_t;
inline constexpr GeometryId kNoGeometry = -1;

struct Ray {
  Vector3 origin{Vector3::Zero()};
  Vector3 direction{Vector3::UnitZ()};
  double min_distance{0.0};
  double max_distance{std::numeric_limits<double>::infinity()};
};

struct RayHit {
  GeometryId geometry{kNoGeometry};  ///< kNoGeometry when the ray hit nothing
  std::int32_t face{-1};             ///< triangle index within that mesh
  double distance{std::numeric_limits<double>::infinity()};
  Vector3 point{Vector3::Zero()};    ///< scene frame
  Vector3 normal{Vector3::Zero()};   ///< geometric unit normal of the hit face, scene frame
  bool hit() const { return geometry != kNoGeometry; }
};

class RayCaster {
 public:
  RayCaster();
  ~RayCaster();
  RayCaster(const RayCaster&) = delete;
  RayCaster& operator=(const RayCaster&) = delete;
  RayCaster(RayCaster&&) noexcept;
  RayCaster& operator=(RayCaster&&) noexcept;

  /// Adds a mesh (copied) at a pose. Returns its id (dense, from 0, never reused).
  GeometryId add_mesh(const TriangleMesh& mesh, const Transform& scene_T_mesh = Transform::Identity());
  void set_pose(GeometryId id, const Transform& scene_T_mesh);
  Transform pose(GeometryId id) const;
  /// A disabled mesh is ignored by queries (e.g. a stone being carried, filtered from a scan).
  void set_enabled(GeometryId id, bool enabled);
  void remove(GeometryId id);
  /// Makes pending changes visible to queries. Cheap when only poses changed.
  void commit();

  /// Closest hit along the ray, or a RayHit with hit() == false. Precondition: committed.
  RayHit cast(const Ray& ray) const;
  /// Casts many rays; hits.size() must equal rays.size().
  void cast(std::span<const Ray> rays, std::span<RayHit> hits) const;
  /// Whether anything lies on the ray within its distance range (cheaper than cast).
  bool occluded(const Ray& ray) const;

  std::size_t size() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace drystone::model
