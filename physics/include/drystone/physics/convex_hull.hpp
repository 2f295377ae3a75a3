#pragma once
/// @file convex_hull.hpp
/// Convex hulls as collision shapes: vertices plus planar polygon faces (coplanar facets merged),
/// the form ODE's convex geometry and our contact-manifold clipping both need.
///
/// Units: metres. Frame: whatever frame the input points are given in (stones: canonical frame).
/// Thread-safety: free functions are reentrant (qhull's reentrant library); values are plain data.

#include "drystone/model/geometry.hpp"
#include "drystone/model/mesh.hpp"

#include <cstdint>
#include <span>
#include <vector>

namespace drystone::physics {

using model::Vector3;

/// One planar face of a hull: vertex indices counter-clockwise seen from outside, and its plane
/// `normal . x == offset` with `normal` the outward unit normal.
struct HullFace {
  std::vector<std::uint32_t> vertices;
  Vector3 normal{Vector3::UnitZ()};
  double offset{0.0};  ///< m
};

struct ConvexHull {
  std::vector<Vector3> vertices;  ///< hull vertices only (interior points dropped)
  std::vector<HullFace> faces;

  bool empty() const { return faces.empty(); }
  /// Hull with every vertex and plane mapped through `transform` (rigid).
  ConvexHull transformed(const model::Transform& transform) const;
  /// Largest distance of a vertex from `center`, m.
  double radius_about(const Vector3& center) const;
};

/// Convex hull of a point set (qhull, coplanar facets merged into polygons).
/// Throws std::invalid_argument when the points span no volume (fewer than 4 points, coplanar or
/// collinear input) or contain non-finite coordinates.
ConvexHull compute_convex_hull(std::span<const Vector3> points);

/// Hull of a mesh's vertices.
inline ConvexHull compute_convex_hull(const model::TriangleMesh& mesh) {
  return compute_convex_hull(mesh.vertices);
}

/// Axis-aligned box hull centred at the origin with the given half extents (m, all > 0;
/// DEMAND). Used for kinematic jaws and tests; no qhull involved.
ConvexHull make_box_hull(const Vector3& half_extents);

}  // namespace drystone::physics
