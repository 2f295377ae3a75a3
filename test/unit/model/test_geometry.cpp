#include "drystone/model/geometry.hpp"

#include <gtest/gtest.h>

#include <random>
#include <vector>

namespace drystone::model {
namespace {

TEST(Geometry, RollPitchYawRoundTrip) {
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> angle(-1.4, 1.4);
  for (int i = 0; i < 100; ++i) {
    const Vector3 rpy(angle(rng), angle(rng), 2 * angle(rng));
    const auto t = make_transform(Vector3::Zero(), rpy.x(), rpy.y(), rpy.z());
    EXPECT_TRUE(roll_pitch_yaw(t.linear()).isApprox(rpy, 1e-9));
  }
}

TEST(Geometry, OrientedBoundingBoxOfRotatedBoxPoints) {
  const auto pose = make_transform(Vector3(1, 2, 3), 0.2, 0.1, 0.9);
  std::vector<Vector3> points;
  for (int i = 0; i < 8; ++i) points.push_back(pose * Vector3((i & 1) ? 2.0 : -2.0, (i & 2) ? 0.5 : -0.5, (i & 4) ? 0.25 : -0.25));
  const auto box = oriented_bounding_box(points);
  EXPECT_NEAR(box.half_extents.x(), 2.0, 1e-9);
  EXPECT_NEAR(box.half_extents.y(), 0.5, 1e-9);
  EXPECT_NEAR(box.half_extents.z(), 0.25, 1e-9);
  EXPECT_TRUE(box.pose.translation().isApprox(Vector3(1, 2, 3), 1e-9));
  for (const auto& p : points) EXPECT_TRUE(box.contains(p));
  EXPECT_FALSE(box.contains(Vector3(1, 2, 3) + pose.linear() * Vector3(0, 0, 0.3)));
}

TEST(Geometry, AabbBasics) {
  Aabb box;
  EXPECT_TRUE(box.empty());
  box.extend(Vector3(0, 0, 0));
  box.extend(Vector3(1, 2, 3));
  EXPECT_TRUE(box.size().isApprox(Vector3(1, 2, 3)));
  Aabb other;
  other.extend(Vector3(0.5, 0.5, 0.5));
  other.extend(Vector3(4, 4, 4));
  EXPECT_TRUE(box.intersects(other));
}

}  // namespace
}  // namespace drystone::model
