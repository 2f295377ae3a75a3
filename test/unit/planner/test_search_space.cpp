#include "drystone/planner/search_space.hpp"

#include "planner_test_helpers.hpp"

#include <gtest/gtest.h>

namespace drystone::planner {
namespace {

using model::Vector3;

TEST(SearchSpace, RimOfFlatTerrainUnderAStraightWallIsTheTwoFaceLines) {
  const auto terrain = testing::flat_terrain();
  const WallGeometry wall(testing::straight_wall(), terrain);
  const SurfaceMap surface(wall, terrain, {}, 0.05, 0.5);
  const auto space = build_search_space(wall, surface, {}, 0.18);
  ASSERT_FALSE(space.rim.empty());
  for (const auto& r : space.rim) {
    EXPECT_NEAR(r.position.z(), 0.0, 1e-9);
    EXPECT_NEAR(r.position.y(), r.side == 0 ? 0.5 : -0.5, 1e-9);  // left face at +y
    EXPECT_NEAR(r.tangent.x(), 1.0, 1e-9);
    EXPECT_EQ(r.support, kTerrainSupport);
  }
  // Keypoints only at the wall ends (2 per face), so candidates only near the ends.
  std::size_t keypoints = 0;
  for (const auto& r : space.rim) keypoints += r.keypoint ? 1 : 0;
  EXPECT_EQ(keypoints, 4u);
  for (auto i : space.candidates)
    EXPECT_TRUE(space.rim[i].u <= 0.46 || space.rim[i].u >= 4.0 - 0.46);
  EXPECT_EQ(space.candidate_descriptors.size(), space.candidates.size());
}

TEST(SearchSpace, KeypointsAppearAtAPlacedStonesEnds) {
  const auto terrain = testing::flat_terrain();
  const WallGeometry wall(testing::straight_wall(), terrain);
  // A 0.8 m long box against the left face, from x = 1.6 to 2.4.
  const auto stone = model::make_stone("box", testing::centred_box(0.8, 0.4, 0.3));
  model::Transform pose = model::Transform::Identity();
  pose.linear() = stone.canonical_T_source.linear().transpose();  // back to the box's own axes
  pose.translation() = Vector3(2.0, 0.3, 0.15);
  const physics::PlacedStone placed{&stone, pose};
  const SurfaceMap surface(wall, terrain, std::span(&placed, 1), 0.05, 0.5);
  const auto space = build_search_space(wall, surface, {}, 0.18);
  std::vector<double> left_keys;
  for (const auto& r : space.rim)
    if (r.side == 0 && r.keypoint) left_keys.push_back(r.u);
  // Ends of the wall plus the two stone ends (each marked on both sides of the change).
  ASSERT_GE(left_keys.size(), 4u);
  auto near = [&](double u) {
    return std::any_of(left_keys.begin(), left_keys.end(),
                       [&](double k) { return std::abs(k - u) <= 0.06; });
  };
  EXPECT_TRUE(near(1.6));
  EXPECT_TRUE(near(2.4));
  // The rim runs over the stone's top between its ends.
  for (const auto& r : space.rim) {
    if (r.side == 0 && r.u > 1.7 && r.u < 2.3) {
      EXPECT_NEAR(r.position.z(), 0.3, 0.02);
    }
  }
}

TEST(SearchSpace, ClosingBridgesANarrowJointAndKeepsAWideGap) {
  const auto terrain = testing::flat_terrain();
  const WallGeometry wall(testing::straight_wall(), terrain);
  // Three 0.6 m boxes against the left face: a 0.2 m joint between the first two (no stone goes
  // down into it) and a 0.8 m gap before the third (a stone fits).
  const auto stone = model::make_stone("box", testing::centred_box(0.6, 0.4, 0.3));
  std::vector<physics::PlacedStone> placed;
  for (double x : {0.5, 1.3, 2.7}) {
    model::Transform pose = model::Transform::Identity();
    pose.linear() = stone.canonical_T_source.linear().transpose();
    pose.translation() = Vector3(x, 0.3, 0.15);
    placed.push_back({&stone, pose});
  }
  const SurfaceMap surface(wall, terrain, placed, 0.05, 0.5);
  const SurfaceMap closed = surface.closed(0.15);
  EXPECT_NEAR(surface.height_at(0.9, 0.3), 0.0, 1e-6);  // the joint, before closing
  EXPECT_NEAR(closed.height_at(0.9, 0.3), 0.3, 0.01);   // bridged
  EXPECT_NEAR(closed.height_at(2.0, 0.3), 0.0, 1e-6);   // the wide gap stays open
  EXPECT_NEAR(closed.height_at(0.5, 0.3), 0.3, 0.01);   // stone tops unchanged
  EXPECT_NEAR(closed.height_at(0.5, -0.3), 0.0, 1e-6);  // open ground unchanged
  // Closing never lowers the surface.
  for (int j = 0; j < surface.rows(); ++j)
    for (int i = 0; i < surface.columns(); ++i)
      EXPECT_GE(closed.height(i, j), surface.height(i, j) - 1e-12);
  // Candidates on the closed surface: the lowest rim points of the left face are in the wide gap
  // and at the wall end, none in the bridged joint.
  SearchSpaceSettings settings;
  const auto space = build_search_space(wall, closed, settings, 0.18);
  for (auto i : space.candidates) {
    const auto& r = space.rim[i];
    if (r.side == 0) {
      EXPECT_FALSE(r.u > 0.85 && r.u < 0.95) << "candidate in the bridged joint at u=" << r.u;
    }
  }
}

TEST(SearchSpace, TheRimBridgesASliverAtTheWallEndAndKeepsAWideEndGap) {
  const auto terrain = testing::flat_terrain();
  const WallGeometry wall(testing::straight_wall(), terrain);
  const auto stone = model::make_stone("box", testing::centred_box(0.6, 0.4, 0.3));
  // A 0.6 m box against the left face whose end stops `gap` short of the wall's start (x = 0).
  auto left_rim_at_the_start = [&](double gap) {
    model::Transform pose = model::Transform::Identity();
    pose.linear() = stone.canonical_T_source.linear().transpose();
    pose.translation() = Vector3(gap + 0.3, 0.3, 0.15);
    const physics::PlacedStone placed{&stone, pose};
    const SurfaceMap surface(wall, terrain, std::span(&placed, 1), 0.05, 0.5);
    const auto space = build_search_space(wall, surface.closed(0.15), {}, 0.18);
    std::vector<double> heights;  // u = 0, 0.05, 0.10
    for (const auto& r : space.rim)
      if (r.side == 0 && r.u < 0.11) heights.push_back(r.position.z());
    return heights;
  };
  // 4 cm short: no stone fills that sliver, and the next course sits on the box; the rim rides
  // on it up to the end, so the sliver is not the wall's lowest place.
  for (double z : left_rim_at_the_start(0.04)) EXPECT_NEAR(z, 0.3, 0.02);
  // 30 cm short: a stone fits in there, and the rim stays on the ground.
  for (double z : left_rim_at_the_start(0.30)) EXPECT_NEAR(z, 0.0, 1e-6);
}

TEST(SearchSpace, ABandBaseQuantileKeepsOneHoleFromHoldingTheBandDown) {
  const auto terrain = testing::flat_terrain();
  const WallGeometry wall(testing::straight_wall(), terrain);
  // A first course of 0.5 m boxes, 0.3 m high, along both faces of the 4 m wall, but for one hole
  // on the left face from x = 2.0 to 2.5.
  const auto stone = model::make_stone("box", testing::centred_box(0.5, 0.4, 0.3));
  std::vector<physics::PlacedStone> placed;
  for (double y : {0.3, -0.3})
    for (double x = 0.25; x < 4.0; x += 0.5) {
      if (y > 0.0 && std::abs(x - 2.25) < 0.01) continue;  // the hole
      model::Transform pose = model::Transform::Identity();
      pose.linear() = stone.canonical_T_source.linear().transpose();
      pose.translation() = Vector3(x, y, 0.15);
      placed.push_back({&stone, pose});
    }
  const SurfaceMap surface(wall, terrain, placed, 0.05, 0.5);
  SearchSpaceSettings settings;
  // The paper's band (quantile 0): it starts at the hole's floor, and every candidate is in the
  // hole, 25 cm below the course's top.
  const auto lowest = build_search_space(wall, surface, settings, 0.18);
  EXPECT_NEAR(lowest.band_base_z, 0.0, 1e-6);
  ASSERT_FALSE(lowest.candidates.empty());
  for (auto i : lowest.candidates) EXPECT_LT(lowest.rim[i].position.z(), 0.25);
  // Quantile 0.2: the band starts on the course, so the next course's places are candidates as
  // well as the hole.
  settings.band_base_quantile = 0.2;
  const auto course = build_search_space(wall, surface, settings, 0.18);
  EXPECT_NEAR(course.band_base_z, 0.3, 0.02);
  EXPECT_NEAR(course.lowest_rim_z, 0.0, 1e-6);
  bool in_the_hole = false, on_the_course = false;
  for (auto i : course.candidates) {
    const auto& r = course.rim[i];
    in_the_hole = in_the_hole || (r.side == 0 && r.position.z() < 0.05);
    on_the_course = on_the_course || r.position.z() > 0.25;
  }
  EXPECT_TRUE(in_the_hole);
  EXPECT_TRUE(on_the_course);
}

TEST(WallGeometry, OutsideDistanceAndBatter) {
  const auto terrain = testing::flat_terrain();
  auto spec = testing::straight_wall();
  spec.top_width_m = 0.6;
  const WallGeometry wall(spec, terrain);
  EXPECT_NEAR(wall.half_width(0.0), 0.5, 1e-12);
  EXPECT_NEAR(wall.half_width(2.0), 0.3, 1e-12);
  EXPECT_NEAR(wall.outside_distance(Vector3(2, 0.6, 0.0)), 0.1, 1e-9);
  EXPECT_NEAR(wall.outside_distance(Vector3(2, 0.0, 1.0)), -0.4, 1e-9);
  EXPECT_NEAR(wall.outside_distance(Vector3(4.3, 0.0, 1.0)), 0.3, 1e-9);  // past the end
  const Vector3 n = wall.face_normal(0, 1.0, 1.0);
  EXPECT_GT(n.y(), 0.9);
  EXPECT_GT(n.z(), 0.0);  // the face leans back, so its normal tilts up
}

TEST(WallGeometry, MeshTargetIsRefusedClearly) {
  auto spec = testing::straight_wall();
  spec.kind = model::WallSpec::Kind::kMesh;
  EXPECT_THROW(WallGeometry(spec, testing::flat_terrain()), InputError);
}

}  // namespace
}  // namespace drystone::planner
