#pragma once
/// @file geometry.hpp
/// Basic geometric types. All lengths in metres, angles in radians; frames are right-handed with
/// z up. A Transform `a_T_b` maps coordinates expressed in frame b into frame a.

#include <Eigen/Core>
#include <Eigen/Geometry>

#include <limits>
#include <span>

namespace drystone::model {

using Vector3 = Eigen::Vector3d;
using Matrix3 = Eigen::Matrix3d;
using Transform = Eigen::Isometry3d;  ///< rigid transform (rotation + translation), no scale

/// Builds a rigid transform from a translation and roll/pitch/yaw (extrinsic x, y, z), rad.
Transform make_transform(const Vector3& translation, double roll, double pitch, double yaw);

/// Roll, pitch, yaw (extrinsic x-y-z, i.e. R = Rz(yaw) Ry(pitch) Rx(roll)), rad.
Vector3 roll_pitch_yaw(const Matrix3& rotation);

/// Angle of the rotation between two transforms, rad, in [0, pi].
double rotation_angle_between(const Transform& a, const Transform& b);

/// Axis-aligned box; empty when min > max on any axis (the default).
struct Aabb {
  Vector3 min{Vector3::Constant(std::numeric_limits<double>::infinity())};
  Vector3 max{Vector3::Constant(-std::numeric_limits<double>::infinity())};

  bool empty() const { return (min.array() > max.array()).any(); }
  void extend(const Vector3& point) {
    min = min.cwiseMin(point);
    max = max.cwiseMax(point);
  }
  void extend(const Aabb& other) {
    min = min.cwiseMin(other.min);
    max = max.cwiseMax(other.max);
  }
  Vector3 size() const { return empty() ? Vector3::Zero() : Vector3(max - min); }
  Vector3 center() const { return 0.5 * (min + max); }
  bool contains(const Vector3& p) const {
    return (p.array() >= min.array()).all() && (p.array() <= max.array()).all();
  }
  bool intersects(const Aabb& other) const {
    return !empty() && !other.empty() && (min.array() <= other.max.array()).all() &&
           (other.min.array() <= max.array()).all();
  }
};

/// Oriented box: a frame (`pose`: box frame -> parent frame) and half extents along its axes.
struct OrientedBox {
  Transform pose{Transform::Identity()};
  Vector3 half_extents{Vector3::Zero()};

  Vector3 extents() const { return 2.0 * half_extents; }
  /// Whether a point given in the parent frame lies inside (boundary included).
  bool contains(const Vector3& point) const;
  double volume() const { return 8.0 * half_extents.prod(); }
};

Aabb bounding_box(std::span<const Vector3> points);

/// Minimal-ish oriented box: axes from PCA of the points, extents tight along those axes.
OrientedBox oriented_bounding_box(std::span<const Vector3> points);

}  // namespace drystone::model
