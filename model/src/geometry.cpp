#include "drystone/model/geometry.hpp"

#include <Eigen/Eigenvalues>

#include <algorithm>
#include <cmath>

namespace drystone::model {

Transform make_transform(const Vector3& translation, double roll, double pitch, double yaw) {
  Transform t = Transform::Identity();
  t.linear() = (Eigen::AngleAxisd(yaw, Vector3::UnitZ()) * Eigen::AngleAxisd(pitch, Vector3::UnitY()) *
                Eigen::AngleAxisd(roll, Vector3::UnitX()))
                   .toRotationMatrix();
  t.translation() = translation;
  return t;
}

Vector3 roll_pitch_yaw(const Matrix3& r) {
  // R = Rz(yaw) Ry(pitch) Rx(roll); clamp guards asin against rounding just outside [-1, 1].
  const double pitch = std::asin(std::clamp(-r(2, 0), -1.0, 1.0));
  const double roll = std::atan2(r(2, 1), r(2, 2));
  const double yaw = std::atan2(r(1, 0), r(0, 0));
  return {roll, pitch, yaw};
}

double rotation_angle_between(const Transform& a, const Transform& b) {
  const Eigen::AngleAxisd delta(a.linear().transpose() * b.linear());
  return std::abs(delta.angle());
}

bool OrientedBox::contains(const Vector3& point) const {
  const Vector3 local = pose.inverse() * point;
  return (local.cwiseAbs().array() <= half_extents.array() + 1e-12).all();
}

Aabb bounding_box(std::span<const Vector3> points) {
  Aabb box;
  for (const auto& p : points) box.extend(p);
  return box;
}

OrientedBox oriented_bounding_box(std::span<const Vector3> points) {
  OrientedBox box;
  if (points.empty()) return box;
  Vector3 mean = Vector3::Zero();
  for (const auto& p : points) mean += p;
  mean /= static_cast<double>(points.size());
  Matrix3 covariance = Matrix3::Zero();
  for (const auto& p : points) covariance += (p - mean) * (p - mean).transpose();
  Eigen::SelfAdjointEigenSolver<Matrix3> solver(covariance);
  // Eigen sorts eigenvalues ascending; put the largest spread on x.
  Matrix3 axes;
  axes.col(0) = solver.eigenvectors().col(2);
  axes.col(1) = solver.eigenvectors().col(1);
  axes.col(2) = axes.col(0).cross(axes.col(1));
  Vector3 lo = Vector3::Constant(std::numeric_limits<double>::infinity());
  Vector3 hi = -lo;
  for (const auto& p : points) {
    const Vector3 local = axes.transpose() * (p - mean);
    lo = lo.cwiseMin(local);
    hi = hi.cwiseMax(local);
  }
  box.pose.linear() = axes;
  box.pose.translation() = mean + axes * (0.5 * (lo + hi));
  box.half_extents = 0.5 * (hi - lo);
  return box;
}

}  // namespace drystone::model
