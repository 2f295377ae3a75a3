#include "drystone/model/raycast.hpp"

#include "test_helpers.hpp"

#include <thread>

namespace drystone::model {
namespace {

TEST(RayCast, HitsABoxAtItsPoseWithTheOutwardNormal) {
  RayCaster caster;
  const auto box = testing::box_mesh(1.0, 1.0, 1.0, Vector3(-0.5, -0.5, -0.5));
  const GeometryId id = caster.add_mesh(box, make_transform(Vector3(5, 0, 0), 0, 0, 0));
  caster.commit();
  const RayHit hit = caster.cast({Vector3::Zero(), Vector3(2, 0, 0)});
  ASSERT_TRUE(hit.hit());
  EXPECT_EQ(hit.geometry, id);
  EXPECT_NEAR(hit.distance, 4.5, 1e-5);
  EXPECT_TRUE(hit.normal.isApprox(Vector3(-1, 0, 0), 1e-6));
  EXPECT_TRUE(hit.point.isApprox(Vector3(4.5, 0, 0), 1e-5));
  EXPECT_FALSE(caster.cast({Vector3::Zero(), Vector3(0, 1, 0)}).hit());
  EXPECT_FALSE(caster.cast({Vector3::Zero(), Vector3(1, 0, 0), 0.0, 4.0}).hit());  // beyond max
  EXPECT_TRUE(caster.occluded({Vector3::Zero(), Vector3(1, 0, 0)}));
}

TEST(RayCast, MovingDisablingAndRemovingMeshes) {
  RayCaster caster;
  const auto box = testing::box_mesh(1.0, 1.0, 1.0, Vector3(-0.5, -0.5, -0.5));
  const auto near_box = caster.add_mesh(box, make_transform(Vector3(3, 0, 0), 0, 0, 0));
  const auto far_box = caster.add_mesh(box, make_transform(Vector3(6, 0, 0), 0, 0, M_PI / 4));
  caster.commit();
  EXPECT_EQ(caster.cast({Vector3::Zero(), Vector3::UnitX()}).geometry, near_box);
  caster.set_enabled(near_box, false);
  caster.commit();
  const auto hit = caster.cast({Vector3::Zero(), Vector3::UnitX()});
  EXPECT_EQ(hit.geometry, far_box);
  EXPECT_NEAR(hit.distance, 6.0 - std::sqrt(0.5), 1e-5);  // rotated 45 deg: corner first
  caster.set_enabled(near_box, true);
  caster.set_pose(near_box, make_transform(Vector3(0, 3, 0), 0, 0, 0));
  caster.commit();
  EXPECT_EQ(caster.cast({Vector3::Zero(), Vector3::UnitY()}).geometry, near_box);
  caster.remove(far_box);
  caster.commit();
  EXPECT_FALSE(caster.cast({Vector3::Zero(), Vector3::UnitX()}).hit());
  EXPECT_EQ(caster.size(), 1u);
}

TEST(RayCast, ConcurrentQueriesAgree) {
  RayCaster caster;
  caster.add_mesh(testing::sphere_mesh(1.0, 32, 64), Transform::Identity());
  caster.commit();
  std::vector<Ray> rays;
  for (int i = 0; i < 2000; ++i) {
    const double a = 2 * M_PI * i / 2000.0;
    rays.push_back({Vector3(5 * std::cos(a), 5 * std::sin(a), 0.3), Vector3(-std::cos(a), -std::sin(a), 0)});
  }
  std::vector<RayHit> first(rays.size()), second(rays.size());
  std::thread worker([&] { caster.cast(rays, first); });
  caster.cast(rays, second);
  worker.join();
  for (std::size_t i = 0; i < rays.size(); ++i) {
    ASSERT_TRUE(first[i].hit());
    EXPECT_EQ(first[i].distance, second[i].distance);
    EXPECT_NEAR(first[i].point.norm(), 1.0, 0.01);
  }
}

}  // namespace
}  // namespace drystone::model
