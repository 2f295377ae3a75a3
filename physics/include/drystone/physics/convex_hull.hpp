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

/// Simplified hull for collision: the hull of the points' support points in the 10*4^level+2
/// directions of a subdivided icosahedron (level 2: 162, level 3: 642). Contained in the exact
/// hull; for a smooth boulder of radius R the gap is about R * (1 - cos(half the direction
/// spacing)), e.g. ~4 mm (level 2) and ~1 mm (level 3) for R = 0.6 m. Level 0 returns the
/// exact hull. Generated boulders have ~1000-vertex exact hulls: simplifying makes contacts several
/// times cheaper. Throws like compute_convex_hull; DEMAND 0 <= level <= 5.
ConvexHull compute_simplified_hull(std::span<const Vector3> points, int level);

/// Hull of a mesh's vertices.
inline ConvexHull compute_convex_hull(const model::TriangleMesh& mesh) {
  return compute_convex_hull(mesh.vertices);
}

/// Axis-aligned box hull centred at the origin with the given half extents (m, all > 0;
/// DEMAND). Used for kinematic jaws and tests; no qhull involved.
ConvexHull make_box_hull(const Vector3& half_extents);

}  // namespace drystone::physics
