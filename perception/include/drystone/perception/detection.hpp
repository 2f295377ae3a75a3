#pragma once
/// @file detection.hpp
/// Stone detection on the scene map (paper 3.2): the ground is segmented by RANSAC planes fitted
/// per tile of the site xy plane (so sloped and rough terrain work), the rest is split by Euclidean
/// clustering, and every cluster that stands high enough above the ground is one loosely placed
/// stone. Detections are then associated with the inventory's prior poses (greedy on a cost of xy
/// distance and size difference, gated).
///
/// Frames: site (ENU, m). Thread-safe (pure function of its inputs). Never throws on bad clouds:
/// empty, NaN/Inf or too-small inputs are reported by DetectionStatus with a message.

#include "drystone/model/point_cloud.hpp"
#include "drystone/perception/params.hpp"
#include "drystone/perception/refinement.hpp"

#include <optional>
#include <span>
#include <string>
#include <vector>

namespace drystone::perception {

enum class DetectionStatus {
  kOk,            ///< ran; detections (possibly none) are valid
  kEmptyInput,    ///< no finite point in the map / region
  kTooFewPoints,  ///< too few points to fit any ground plane
  kNoGround,      ///< no tile produced a ground plane (e.g. only stone tops in view)
};
const char* to_string(DetectionStatus status);

/// What the inventory believes about a stone (for association).
struct InventoryPrior {
  std::string id;
  model::Transform site_T_stone{model::Transform::Identity()};  ///< canonical -> site
  model::Vector3 extents_m{model::Vector3::Zero()};              ///< canonical x, y, z extents
};

struct Detection {
  model::PointCloud points;  ///< the cluster, site frame
  model::Vector3 centroid{model::Vector3::Zero()};  ///< of the points (biased towards the sensors)
  /// Box with z along site z: yaw from the xy PCA of the points, xy extents tight, z from the local
  /// ground up to the highest point (what a grasp planner wants of a stone lying on the ground).
  model::OrientedBox box;
  double height_above_ground_m{0.0};
  double ground_z_m{0.0};               ///< local ground height under the centroid
  std::optional<std::string> stone_id;  ///< associated inventory stone, if any
  double association_cost{0.0};
};

struct DetectionResult {
  DetectionStatus status{DetectionStatus::kEmptyInput};
  std::vector<Detection> detections;
  std::vector<std::string> unmatched_stones;  ///< inventory priors no detection was associated with
  std::size_t input_points{0};
  std::size_t dropped_non_finite{0};
  std::size_t ground_points{0};
  std::size_t object_points{0};
  std::size_t rejected_clusters{0};  ///< too small, too low or too large
  std::string message;
};

/// Detects stones in a map cloud (site frame). `inventory` may be empty (no association).
DetectionResult detect_stones(const model::PointCloud& map_site, std::span<const InventoryPrior> inventory,
                              const DetectionParams& params = {});

/// The objects of a map cloud (site frame) that none of the `known` stones explains: every point
/// within `explained_margin_m` of a known stone's surface (at its pose) is removed, and the rest
/// goes through detect_stones (ground by tile, clusters standing above it; no association).
/// E.g. a stone the wall rescan lost: it is somewhere, and what no stone explains is where.
/// `known` stones must outlive the call; DEMAND every one has a stone.
DetectionResult detect_unexplained_objects(const model::PointCloud& map_site,
                                           std::span<const KnownStonePose> known,
                                           double explained_margin_m,
                                           const DetectionParams& params = {});

/// Association alone (used by detect_stones): fills stone_id/association_cost, returns the ids of
/// priors left unmatched. Greedy by increasing cost; one detection per stone and vice versa.
std::vector<std::string> associate_detections(std::vector<Detection>& detections,
                                              std::span<const InventoryPrior> inventory,
                                              const DetectionParams& params);

}  // namespace drystone::perception
