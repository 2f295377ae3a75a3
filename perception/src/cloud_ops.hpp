#pragma once
// Internal helpers shared by the perception sources. No PCL here; see pcl_ops.hpp for those.
#include "drystone/model/mesh.hpp"
#include "drystone/model/point_cloud.hpp"

#include <cstdint>
#include <random>
#include <vector>

namespace drystone::perception::detail {

/// Voxel grid downsampling: one point (the mean) per occupied voxel; deterministic order.
model::PointCloud voxel_downsample(const model::PointCloud& cloud, double voxel_m);

/// 64-bit key of the voxel holding p (21 bits per axis, +-1e6 voxels around the origin).
std::uint64_t voxel_key(const Eigen::Vector3d& p, double voxel_m);

struct SurfaceSamples {
  std::vector<model::Vector3> points;
  std::vector<model::Vector3> normals;
};
/// Area-uniform random samples on the faces (seeded), with the face normals.
SurfaceSamples sample_surface(const model::TriangleMesh& mesh, std::size_t count, std::uint64_t seed);

/// Largest distance of a vertex from the origin of the mesh's frame.
double mesh_radius(const model::TriangleMesh& mesh);

}  // namespace drystone::perception::detail

namespace drystone::perception::detail {

/// A plane n . x + d = 0 with unit normal pointing up (n.z > 0).
struct Plane {
  Eigen::Vector3d normal{Eigen::Vector3d::UnitZ()};
  double d{0.0};
  double signed_distance(const Eigen::Vector3d& p) const { return normal.dot(p) + d; }
  /// Height of the plane at (x, y).
  double height_at(double x, double y) const { return -(normal.x() * x + normal.y() * y + d) / normal.z(); }
};

}  // namespace drystone::perception::detail
