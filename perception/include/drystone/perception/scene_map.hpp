#pragma once
/// @file scene_map.hpp
/// The scene map (paper 3.2, "LiDAR-based scene mapping"): scans accumulated in the site frame,
/// each registered to the map built so far by point-to-plane ICP, starting from the machine's pose
/// estimate (the prior) composed with the correction found for the previous scan, so that zero-mean
/// pose noise and slow drift are both absorbed. Stored as a voxel grid whose cells keep the mean of
/// the points that fell into them (noise averages down as scans accumulate).
///
/// Frames: every cloud given to and returned from SceneMap is in the site frame (ENU, m). A scan is
/// the returns of all LiDARs taken at one machine pose, transformed to the site frame with the
/// prior pose. Self geometry (arm, grapple, held stone) is given as convex polytopes in the site
/// frame at the prior pose.
///
/// Thread-safety: not thread-safe; one owner inserts and reads. cloud() returns a copy.
/// Errors: runtime outcomes are MapStatus values with an operator-facing message; never throws on
/// bad scans (empty, NaN, too few points).

#include "drystone/model/point_cloud.hpp"
#include "drystone/perception/params.hpp"
#include "drystone/perception/self_filter.hpp"

#include <memory>
#include <span>
#include <string>

namespace drystone::perception {

enum class MapStatus {
  kInitialised,           ///< first scan: it defines the map (prior pose trusted)
  kRegistered,            ///< ICP correction accepted and applied
  kPriorOnly,             ///< registration disabled; accumulated at the prior pose
  kRegistrationRejected,  ///< ICP failed its gates (overlap, step size): accumulated at the prior
                          ///< composed with the previous correction
  kEmptyScan,             ///< nothing usable in the scan (empty or every point invalid/filtered)
  kTooFewPoints,          ///< fewer than MapParams::min_scan_points usable returns; not inserted
};
const char* to_string(MapStatus status);

struct MapUpdate {
  MapStatus status{MapStatus::kEmptyScan};
  /// site_T_site correction applied to the scan (identity for the first scan). The corrected
  /// machine pose is correction * prior.
  model::Transform correction{model::Transform::Identity()};
  double overlap_fraction{0.0};  ///< fraction of scan points with a map point within inlier distance
  double rmse_m{0.0};            ///< RMS distance of those inliers after registration
  std::size_t input_points{0};
  std::size_t dropped_non_finite{0};
  std::size_t dropped_range{0};
  std::size_t dropped_self{0};
  std::size_t inserted_points{0};
  std::string message;  ///< operator-facing summary
  bool inserted() const { return status != MapStatus::kEmptyScan && status != MapStatus::kTooFewPoints; }
};

class SceneMap {
 public:
  explicit SceneMap(MapParams params = {});
  ~SceneMap();
  SceneMap(SceneMap&&) noexcept;
  SceneMap& operator=(SceneMap&&) noexcept;

  /// Registers and inserts one scan. `scan_site`: returns in the site frame at the prior pose;
  /// `scan_origin_site`: the sensors' position (for the range gate; m, site frame, prior);
  /// `self_geometry`: machine geometry to remove (site frame, prior pose).
  MapUpdate insert(const model::PointCloud& scan_site, const model::Vector3& scan_origin_site,
                   std::span<const ConvexPolytope> self_geometry = {});

  /// The map: one point per occupied voxel (the mean of its returns), site frame.
  model::PointCloud cloud() const;
  std::size_t size() const;
  bool empty() const { return size() == 0; }
  /// The correction of the last accepted registration (used as the next scan's initial guess).
  model::Transform last_correction() const;
  /// Forgets the voxels inside `region` (e.g. where a stone was picked up) or everything.
  void erase(const model::Aabb& region);
  void clear();
  const MapParams& params() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace drystone::perception
