#pragma once
/// @file stone_attributes.hpp
/// Per-stone attributes the geometric planner needs (paper 3.3 "Stone attributes"), computed once
/// per inventory stone and cached: VSA faces, the face-adjacency graph, stone edges (between
/// adjacent faces: midpoint, direction, the two face normals), FPFH descriptors at the edge
/// midpoints, surface samples with normals (for ICP and ray sampling), the convex hull (for ODE)
/// and a ray caster over the stone mesh.
///
/// Frame: everything is in the stone's canonical frame (model::Stone::mesh).
/// Thread-safety: a computed StoneAttributes is immutable; its ray caster may be queried from
/// several threads at once.

#include "drystone/model/raycast.hpp"
#include "drystone/model/stone.hpp"
#include "drystone/physics/convex_hull.hpp"
#include "drystone/planner/vsa.hpp"

#include <array>
#include <memory>
#include <vector>

namespace drystone::planner {

/// FPFH signature (Rusu et al. 2009): 3 x 11 bins, as pcl::FPFHSignature33.
using Fpfh = std::array<float, 33>;

struct AttributeSettings {
  VsaSettings vsa{};
  /// An edge is a boundary between two adjacent VSA faces whose normals differ by at least this.
  double min_edge_dihedral_rad{30.0 * M_PI / 180.0};
  double min_edge_length_m{0.08};
  /// Spacing of the surface samples (area-uniform, seeded by the stone id).
  double sample_spacing_m{0.04};
  /// FPFH support radius; the same radius must be used for rim points.
  double fpfh_radius_m{0.18};
  /// Collision hull detail for ODE (physics::compute_simplified_hull level).
  int hull_level{3};
};

struct StoneEdge {
  int region_a{-1}, region_b{-1};
  model::Vector3 midpoint{model::Vector3::Zero()};   ///< on the shared boundary
  model::Vector3 direction{model::Vector3::UnitX()};  ///< unit, along the boundary
  model::Vector3 normal_a{model::Vector3::Zero()};    ///< outward unit normal of face a
  model::Vector3 normal_b{model::Vector3::Zero()};
  double length_m{0.0};                               ///< boundary length
  double dihedral_rad{0.0};                           ///< angle between the two normals
};

struct StoneAttributes {
  const model::Stone* stone{nullptr};
  VsaResult faces;
  std::vector<std::vector<int>> face_adjacency;  ///< region -> adjacent regions (sorted)
  std::vector<StoneEdge> edges;
  std::vector<Fpfh> edge_descriptors;  ///< one per edge
  std::vector<model::Vector3> samples;  ///< surface samples, canonical frame
  std::vector<model::Vector3> sample_normals;
  physics::ConvexHull hull;
  std::shared_ptr<model::RayCaster> caster;  ///< the stone mesh at identity (canonical frame)
};

/// Computes all attributes of a stone. Deterministic for the stone's id and mesh.
/// Precondition (DEMAND): the stone mesh is a valid solid.
StoneAttributes compute_stone_attributes(const model::Stone& stone, const AttributeSettings& settings = {});

/// Area-uniform seeded samples of a mesh surface with the normals of the sampled triangles.
void sample_surface(const model::TriangleMesh& mesh, double spacing_m, std::uint64_t seed,
                    std::vector<model::Vector3>& points, std::vector<model::Vector3>& normals);

}  // namespace drystone::planner
