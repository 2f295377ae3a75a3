#pragma once
/// @file self_filter.hpp
/// Removal of the machine's own points (arm links, grapple, held stone) from a cloud, given the
/// machine's collision geometry as convex polytopes in the cloud's frame.
///
/// This is the interface the machine model feeds: at the scan's time, each link's collision hull
/// placed by forward kinematics (site frame for the scene map, grapple frame for the in-grapple
/// cloud). Pure geometry, no PCL; thread-safe (no shared state).

#include "drystone/model/geometry.hpp"
#include "drystone/model/machine_model.hpp"
#include "drystone/model/mesh.hpp"
#include "drystone/model/point_cloud.hpp"

#include <span>
#include <vector>

namespace drystone::perception {

/// A convex polytope as the intersection of half-spaces n . x + d <= 0 (n unit, pointing out).
struct ConvexPolytope {
  std::vector<Eigen::Vector4d> planes;  ///< (n.x, n.y, n.z, d)

  /// The box (pose: box -> frame, half extents in m) as 6 planes.
  static ConvexPolytope from_box(const model::OrientedBox& box);
  /// The face planes of a closed, convex, outward-oriented mesh placed by `frame_T_mesh`
  /// (coplanar faces are merged). For a non-convex mesh this is NOT its hull: use a box instead.
  static ConvexPolytope from_convex_mesh(const model::TriangleMesh& mesh,
                                         const model::Transform& frame_T_mesh = model::Transform::Identity());

  /// The hull of a vertex set (e.g. model::ConvexPolytope of the machine model: boxes, prisms),
  /// by brute force over vertex triples: meant for the machine's small solids (<= ~40 vertices).
  static ConvexPolytope from_vertices(std::span<const model::Vector3> vertices);

  /// Whether p lies inside the polytope grown by `margin_m` (plane offset; boundary included).
  bool contains(const model::Vector3& p, double margin_m = 0.0) const;
  ConvexPolytope transformed(const model::Transform& t) const;
};

/// The machine's self geometry for the scene map's self filter: every link collision solid of the
/// machine model (arm, grapple, jaws) posed for joints q and jaw opening, in the site frame.
/// `include_undercarriage` false leaves out base and cabin (returns near the sensors are dropped
/// by MapParams::min_range_m anyway).
std::vector<ConvexPolytope> machine_self_geometry(const model::MachineModel& machine, const model::JointVector& q,
                                                  double opening, const model::Transform& site_T_base,
                                                  bool include_undercarriage = true);

/// Removes, in place, every point inside any polytope grown by `margin_m`. Returns how many.
std::size_t remove_points_inside(model::PointCloud& cloud, std::span<const ConvexPolytope> shapes,
                                 double margin_m);

/// Drops NaN/Inf points in place and returns how many (shared first step of every entry point).
std::size_t drop_non_finite(model::PointCloud& cloud);

}  // namespace drystone::perception
