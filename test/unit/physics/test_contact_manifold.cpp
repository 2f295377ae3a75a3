#include "contact_manifold.hpp"

#include <gtest/gtest.h>

namespace drystone::physics::detail {
namespace {

model::Transform translated(double x, double y, double z) {
  model::Transform t = model::Transform::Identity();
  t.translation() = Vector3(x, y, z);
  return t;
}

TEST(ContactManifold, BoxOnBoxGivesTheFourCornersOfTheOverlap) {
  const ConvexHull lower = make_box_hull(Vector3(1.0, 1.0, 0.5));
  const ConvexHull upper = make_box_hull(Vector3(0.4, 0.3, 0.2));
  // Upper box sinks 1 mm into the lower one.
  Vector3 normal = Vector3::UnitZ();
  std::vector<ManifoldPoint> points;
  ASSERT_TRUE(clip_convex_manifold(upper, translated(0.1, 0, 0.5 + 0.2 - 0.001), lower,
                                   translated(0, 0, 0), normal, 8, 0.94, points));
  ASSERT_EQ(points.size(), 4u);
  EXPECT_NEAR(normal.z(), 1.0, 1e-12);
  for (const ManifoldPoint& p : points) {
    EXPECT_NEAR(p.depth, 0.001, 1e-9);
    EXPECT_NEAR(std::abs(p.position.x() - 0.1), 0.4, 1e-9);
    EXPECT_NEAR(std::abs(p.position.y()), 0.3, 1e-9);
  }
}

TEST(ContactManifold, OverhangIsClippedToTheSupportingFace) {
  const ConvexHull lower = make_box_hull(Vector3(0.5, 0.5, 0.5));
  const ConvexHull upper = make_box_hull(Vector3(0.5, 0.5, 0.2));
  Vector3 normal = Vector3::UnitZ();
  std::vector<ManifoldPoint> points;
  ASSERT_TRUE(clip_convex_manifold(upper, translated(0.7, 0, 0.5 + 0.2 - 0.002), lower,
                                   translated(0, 0, 0), normal, 8, 0.94, points));
  ASSERT_EQ(points.size(), 4u);
  for (const ManifoldPoint& p : points) {
    EXPECT_GE(p.position.x(), 0.2 - 1e-9);  // upper box spans x in [0.2, 1.2]
    EXPECT_LE(p.position.x(), 0.5 + 1e-9);  // lower box ends at 0.5
  }
}

TEST(ContactManifold, MisalignedNormalFallsBack) {
  const ConvexHull a = make_box_hull(Vector3(0.5, 0.5, 0.5));
  Vector3 normal = Vector3(1, 1, 1).normalized();  // corner direction: no face within 20 deg
  std::vector<ManifoldPoint> points;
  EXPECT_FALSE(clip_convex_manifold(a, translated(0.9, 0.9, 0.9), a, translated(0, 0, 0), normal, 8,
                                    0.94, points));
  EXPECT_TRUE(points.empty());
}

TEST(ContactManifold, ReductionKeepsTheDeepestAndSpreadsTheRest) {
  std::vector<ManifoldPoint> points;
  for (int i = 0; i < 10; ++i) points.push_back({Vector3(0.1 * i, 0, 0), i == 4 ? 0.01 : 0.001});
  reduce_points(points, 3);
  ASSERT_EQ(points.size(), 3u);
  EXPECT_DOUBLE_EQ(points[0].position.x(), 0.4);
  EXPECT_NEAR(points[1].position.x(), 0.9, 1e-12);
  EXPECT_NEAR(points[2].position.x(), 0.0, 1e-12);
}

}  // namespace
}  // namespace drystone::physics::detail
