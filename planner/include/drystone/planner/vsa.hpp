#pragma once
/// @file vsa.hpp
/// Variational shape approximation (Cohen-Steiner, Alliez, Desbrun 2004) with the L2,1 metric:
/// partitions a mesh's triangles into regions of similar normal ("faces" of a stone), as the
/// paper's planner does to find stone faces and edges (paper 3.3 "Stone attributes").
///
/// Iterative: starts from one region and adds a region (seeded at the worst-fitting triangle of
/// the worst region) until every region's normal deviation is within the bound or the region
/// budget is spent; each step runs Lloyd iterations (flood-fill partition + proxy refit). Small
/// regions left at the end (rounded arrises between two faces) are merged into the neighbour
/// with the closest normal, so that the real faces of the stone become adjacent.

#include "drystone/model/mesh.hpp"

#include <vector>

namespace drystone::planner {

struct VsaSettings {
  int max_regions{25};
  int iterations_per_step{10};
  /// Stop once every triangle is within this angle of its region's proxy normal (rad).
  double max_normal_deviation_rad{25.0 * M_PI / 180.0};
  /// Regions below this share of the surface area are merged into a neighbour at the end.
  double min_region_area_share{0.025};
};

struct VsaRegion {
  model::Vector3 normal{model::Vector3::Zero()};    ///< area-weighted unit proxy normal
  model::Vector3 centroid{model::Vector3::Zero()};  ///< area-weighted centroid of its triangles
  double area{0.0};                                 ///< m^2
  double max_deviation_rad{0.0};
  std::size_t face_count{0};
};

struct VsaResult {
  std::vector<int> face_region;    ///< region index of every mesh triangle
  std::vector<VsaRegion> regions;  ///< dense indices 0..n-1
  int steps{0};                    ///< regions added (Lloyd rounds run = steps * iterations)
};

/// Precondition (DEMAND): the mesh has faces and valid indices. Deterministic.
VsaResult variational_shape_approximation(const model::TriangleMesh& mesh, const VsaSettings& settings = {});

/// Triangle adjacency through shared edges: for each triangle, up to 3 neighbours (-1 if none).
std::vector<std::array<int, 3>> triangle_adjacency(const model::TriangleMesh& mesh);

}  // namespace drystone::planner
