#pragma once
// Internal: contact manifolds between two posed convex hulls, by clipping the incident face
// against the reference face (no ODE types here, so it is unit-testable on its own).

#include "drystone/physics/convex_hull.hpp"

#include <vector>

namespace drystone::physics::detail {

struct ManifoldPoint {
  Vector3 position{Vector3::Zero()};  // site frame, midway between the two surfaces
  double depth{0.0};                  // >= 0
};

// Builds up to `max_points` contact points for hulls a and b (given in their own frames, posed by
// site_T_a / site_T_b) touching along `normal_b_to_a` (unit, site frame; e.g. libccd's MPR
// normal). Returns false, leaving `points` empty, when no face of either hull is aligned with the
// normal within `min_alignment` (cosine) - edge-edge and vertex-vertex contacts - or when clipping
// leaves nothing; the caller then keeps the single MPR point. On success `normal_b_to_a` is
// replaced by the reference face's normal (exact for face contacts).
bool clip_convex_manifold(const ConvexHull& a, const model::Transform& site_T_a,
                          const ConvexHull& b, const model::Transform& site_T_b,
                          Vector3& normal_b_to_a, int max_points, double min_alignment,
                          std::vector<ManifoldPoint>& points);

// Keeps at most `max_points` points: the deepest first, then repeatedly the point farthest from
// those kept (a spread-out support polygon). Deterministic; keeps input order among ties.
void reduce_points(std::vector<ManifoldPoint>& points, int max_points);

}  // namespace drystone::physics::detail
