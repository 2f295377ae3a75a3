#pragma once
/// @file stone.hpp
/// A stone of the inventory: an id, a closed mesh and its mass properties.
///
/// Frames: `mesh` is stored in the stone's canonical frame (centroid at the origin, principal axes
/// of the vertex PCA along x, y, z, ordered by decreasing vertex variance, so x is the long axis
/// and z the short one). `canonical_T_source`
/// records how the source mesh (as loaded or reconstructed) maps into that frame. A stone's pose in
/// the site is `site_T_stone`, mapping canonical coordinates into the site frame.

#include "drystone/model/mesh.hpp"

#include <string>

namespace drystone::model {

inline constexpr double kGneissDensity_kg_m3 = 2700.0;

/// Mass properties of a homogeneous solid, by exact polyhedral integration (divergence theorem,
/// as in Eberly's "Polyhedral Mass Properties"; equivalent to the method the paper cites).
struct MassProperties {
  double volume{0.0};                       ///< m^3
  double mass{0.0};                         ///< kg
  Vector3 center_of_mass{Vector3::Zero()};  ///< m, in the mesh's frame
  Matrix3 inertia{Matrix3::Zero()};         ///< kg m^2, about the centre of mass, mesh axes
};

/// Computes mass properties of a closed, outward-oriented mesh. Precondition (DEMAND): volume > 0.
MassProperties compute_mass_properties(const TriangleMesh& mesh, double density_kg_m3);

/// Principal axes by PCA of the vertex positions (paper 3.3): columns are unit axes sorted by
/// decreasing variance; the matrix is a proper rotation (det = +1).
Matrix3 principal_axes_pca(std::span<const Vector3> points, const Vector3& center);

struct Stone {
  std::string id;
  TriangleMesh mesh;  ///< canonical frame, closed, outward oriented
  double density_kg_m3{kGneissDensity_kg_m3};
  MassProperties mass_properties;        ///< in the canonical frame (centre of mass ~ origin)
  Transform canonical_T_source{Transform::Identity()};

  Vector3 extents() const { return mesh.bounds().size(); }  ///< m, along canonical x, y, z
  double mass() const { return mass_properties.mass; }
};

/// Builds a stone from any closed mesh: cleans it (clean_stone_mesh), moves it to its canonical
/// frame, computes mass properties. Throws std::invalid_argument (naming `id`) when the cleaned mesh
/// is not a closed, consistently oriented solid with positive volume.
Stone make_stone(std::string id, TriangleMesh mesh, double density_kg_m3 = kGneissDensity_kg_m3);

}  // namespace drystone::model
