#include "drystone/model/point_cloud.hpp"

#include "drystone/model/assert.hpp"

#include <algorithm>
#include <cmath>

namespace drystone::model {

bool CloudPoint::finite() const { return std::isfinite(x) && std::isfinite(y) && std::isfinite(z); }

PointCloud::PointCloud(std::span<const Vector3> points) {
  points_.reserve(points.size());
  for (const auto& p : points) points_.emplace_back(p);
}

void PointCloud::transform(const Transform& t) {
  const Eigen::Matrix3f r = t.linear().cast<float>();
  const Eigen::Vector3f d = t.translation().cast<float>();
  for (auto& p : points_) {
    const Eigen::Vector3f q = r * Eigen::Vector3f(p.x, p.y, p.z) + d;
    p.x = q.x();
    p.y = q.y();
    p.z = q.z();
  }
}

PointCloud PointCloud::transformed(const Transform& t) const {
  PointCloud copy = *this;
  copy.transform(t);
  return copy;
}

std::size_t PointCloud::remove_non_finite() {
  const auto before = points_.size();
  points_.erase(std::remove_if(points_.begin(), points_.end(), [](const CloudPoint& p) { return !p.finite(); }),
                points_.end());
  return before - points_.size();
}

Aabb PointCloud::bounds() const {
  Aabb box;
  for (const auto& p : points_) box.extend(p.as_vector());
  return box;
}

Vector3 PointCloud::centroid() const {
  DRYSTONE_DEMAND(!points_.empty(), "centroid of an empty cloud");
  Vector3 sum = Vector3::Zero();
  for (const auto& p : points_) sum += p.as_vector();
  return sum / static_cast<double>(points_.size());
}

}  // namespace drystone::model
