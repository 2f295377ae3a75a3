#pragma once
/// @file wall_geometry.hpp
/// The target wall as the planner sees it: two outer face surfaces around a polyline centreline,
/// battered linearly from base to top width, with wall coordinates (u along the centreline, s
/// lateral, z up) and signed distances to the target volume.
///
/// Frame: site (ENU, z up), metres. Side 0 is the left face (seen walking the centreline from its
/// first point, the +s side), side 1 the right face. Outward normals point out of the wall.
/// Only parametric walls (model::WallSpec::Kind::kParametric, straight or polyline, so curved
/// walls too) are supported by the planner; a mesh target throws InputError at construction.

#include "drystone/model/site.hpp"
#include "drystone/model/terrain.hpp"

#include <vector>

namespace drystone::planner {

struct WallCoordinates {
  double u{0.0};  ///< arc length along the centreline, m (may be < 0 or > length beyond the ends)
  double s{0.0};  ///< signed horizontal offset from the centreline, + to the left, m
  double z{0.0};  ///< height, m (site z)
};

class WallGeometry {
 public:
  WallGeometry(const model::WallSpec& spec, const model::Heightfield& terrain);

  double length() const { return length_; }
  double base_z() const { return base_z_; }  ///< terrain height at the centreline's middle
  double top_z() const { return base_z_ + height_; }
  double height() const { return height_; }
  /// Half the wall width at height z (linear batter between base and top).
  double half_width(double z) const;

  WallCoordinates to_wall(const model::Vector3& p) const;
  /// Horizontal unit tangent of the centreline at arc length u.
  model::Vector3 tangent(double u) const;
  /// Horizontal unit normal pointing to the left of the centreline at u.
  model::Vector3 left_normal(double u) const;
  model::Vector3 centre(double u) const;  ///< centreline point at u (z = 0)
  /// The face surface point of `side` at (u, z).
  model::Vector3 face_point(int side, double u, double z) const;
  /// Outward unit normal of `side`'s face at (u, z) (tilted by the batter).
  model::Vector3 face_normal(int side, double u, double z) const;

  /// Signed distance outside the target volume: > 0 outside a face (by how much), <= 0 inside;
  /// beyond the wall ends the distance past the end plane counts as well.
  double outside_distance(const model::Vector3& p) const;
  /// Which face is nearer to p.
  int nearest_side(const model::Vector3& p) const;

 private:
  std::vector<Eigen::Vector2d> points_;
  std::vector<double> cumulative_;  // arc length at each point
  double length_{0.0};
  double base_z_{0.0};
  double height_{0.0};
  double base_width_{0.0};
  double top_width_{0.0};
};

}  // namespace drystone::planner
