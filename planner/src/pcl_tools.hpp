#pragma once
// Private: the planner's few uses of PCL (FPFH, point-to-plane ICP), behind plain types so that
// PCL headers are compiled in one translation unit only.

#include "drystone/model/geometry.hpp"
#include "drystone/planner/stone_attributes.hpp"

#include <vector>

namespace drystone::planner::detail {

/// FPFH at each query point, over the given surface (points with normals). Query points need not
/// be part of the surface. A query with too few neighbours gets an all-zero signature.
std::vector<Fpfh> compute_fpfh(const std::vector<model::Vector3>& surface_points,
                               const std::vector<model::Vector3>& surface_normals,
                               const std::vector<model::Vector3>& query_points, double radius_m);

struct IcpOutcome {
  model::Transform target_T_source{model::Transform::Identity()};
  double fitness_m2{0.0};        ///< mean squared distance of corresponded points
  double inlier_fraction{0.0};   ///< share of source points with a correspondence
  bool converged{false};
};

/// ICP (point-to-point, SVD) of source points (already at their initial pose in the target frame) onto
/// target points with normals. Returns the correction to apply on the left of the initial pose.
IcpOutcome point_to_plane_icp(const std::vector<model::Vector3>& source_points,
                              const std::vector<model::Vector3>& source_normals,
                              const std::vector<model::Vector3>& target_points,
                              const std::vector<model::Vector3>& target_normals,
                              double max_correspondence_m, int max_iterations);

}  // namespace drystone::planner::detail
