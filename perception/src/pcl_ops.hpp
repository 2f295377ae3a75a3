#pragma once
// Internal PCL helpers (implemented in detection.cpp). Include only from PCL translation units.
#include "cloud_ops.hpp"

#include <pcl/point_cloud.h>
#include <pcl/point_types.h>

#include <optional>
#include <vector>

namespace drystone::perception::detail {

using PclCloud = pcl::PointCloud<pcl::PointXYZ>;

/// RANSAC plane within `max_tilt_rad` of horizontal over the given indices (all when empty), then
/// least-squares refined on its inliers. Deterministic (PCL's fixed-seed sampler).
std::optional<Plane> fit_ground_plane(const PclCloud::ConstPtr& cloud, const std::vector<int>& indices,
                                      double threshold_m, double max_tilt_rad, int iterations,
                                      std::vector<int>* inliers = nullptr);

/// Removes the points within `margin_m` of any of `surface` (PCL kd-tree on the surface points).
void drop_points_near(std::vector<Eigen::Vector3d>& points,
                      const std::vector<Eigen::Vector3d>& surface, double margin_m);

/// Euclidean clusters (indices into cloud), largest first.
std::vector<std::vector<int>> euclidean_clusters(const PclCloud::ConstPtr& cloud, double tolerance_m,
                                                 std::size_t min_points, std::size_t max_points);

}  // namespace drystone::perception::detail
