#pragma once
/// @file point_cloud.hpp
/// Point clouds of the shared model (single precision, metres, frame stated by the owner).
///
/// Storage is a contiguous array of 16-byte points laid out exactly like pcl::PointXYZ
/// (x, y, z, padding), so that (a) Eigen views over the coordinates are zero-copy and (b) the PCL
/// bridge (drystone/model/pcl_bridge.hpp, library drystone_model_pcl) converts with one memcpy of
/// the buffer instead of a per-point loop. PCL headers stay out of this file on purpose.

#include "drystone/model/geometry.hpp"

#include <Eigen/StdVector>

#include <vector>

namespace drystone::model {

struct alignas(16) CloudPoint {
  float x{0.f}, y{0.f}, z{0.f};
  float padding{1.f};  ///< PCL's data[3]; keep 1 so homogeneous transforms work

  CloudPoint() = default;
  CloudPoint(float px, float py, float pz) : x(px), y(py), z(pz) {}
  explicit CloudPoint(const Vector3& p)
      : x(static_cast<float>(p.x())), y(static_cast<float>(p.y())), z(static_cast<float>(p.z())) {}
  Vector3 as_vector() const { return {double(x), double(y), double(z)}; }
  bool finite() const;
};
static_assert(sizeof(CloudPoint) == 16);

class PointCloud {
 public:
  using Storage = std::vector<CloudPoint, Eigen::aligned_allocator<CloudPoint>>;
  /// Zero-copy view of the coordinates as a 3 x N float matrix (stride 4).
  using ConstCoordinates = Eigen::Map<const Eigen::Matrix<float, 3, Eigen::Dynamic>, 0, Eigen::OuterStride<4>>;

  PointCloud() = default;
  explicit PointCloud(std::span<const Vector3> points);

  std::size_t size() const { return points_.size(); }
  bool empty() const { return points_.empty(); }
  void reserve(std::size_t n) { points_.reserve(n); }
  void clear() { points_.clear(); }
  void push_back(const CloudPoint& p) { points_.push_back(p); }
  void push_back(const Vector3& p) { points_.emplace_back(p); }
  const CloudPoint& operator[](std::size_t i) const { return points_[i]; }
  CloudPoint& operator[](std::size_t i) { return points_[i]; }
  auto begin() const { return points_.begin(); }
  auto end() const { return points_.end(); }
  const Storage& points() const { return points_; }
  Storage& points() { return points_; }

  ConstCoordinates coordinates() const {
    return {reinterpret_cast<const float*>(points_.data()), 3, static_cast<Eigen::Index>(points_.size()),
            Eigen::OuterStride<4>(4)};
  }

  void append(const PointCloud& other) { points_.insert(points_.end(), other.begin(), other.end()); }
  void transform(const Transform& t);
  PointCloud transformed(const Transform& t) const;
  /// Drops points with a NaN or infinite coordinate; returns how many.
  std::size_t remove_non_finite();
  Aabb bounds() const;
  Vector3 centroid() const;  ///< precondition: not empty

 private:
  Storage points_;
};

}  // namespace drystone::model
