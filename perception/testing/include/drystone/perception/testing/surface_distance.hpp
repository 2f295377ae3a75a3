#pragma once
/// @file surface_distance.hpp
/// TEST SUPPORT ONLY: point-to-mesh distances (exact point-triangle distance to the faces whose
/// centroids are nearest) and mesh-to-mesh mean surface distance, for ground-truth comparisons.

#include "drystone/model/mesh.hpp"
#include "drystone/model/point_cloud.hpp"

#include <memory>

namespace drystone::perception::testing {

class SurfaceDistance {
 public:
  explicit SurfaceDistance(const model::TriangleMesh& mesh, int candidates = 16);
  ~SurfaceDistance();
  double distance(const model::Vector3& p) const;
  double mean_distance(const model::PointCloud& cloud) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

/// Symmetric mean surface distance: area-uniform samples on each mesh, distance to the other,
/// averaged over both directions (m).
double mean_surface_distance(const model::TriangleMesh& a, const model::TriangleMesh& b, std::size_t samples = 20000);

/// Closest point on triangle (a, b, c) to p (Ericson, Real-Time Collision Detection 5.1.5).
model::Vector3 closest_point_on_triangle(const model::Vector3& p, const model::Vector3& a, const model::Vector3& b,
                                         const model::Vector3& c);

}  // namespace drystone::perception::testing
