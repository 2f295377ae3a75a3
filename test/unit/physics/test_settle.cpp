#include "physics_test_helpers.hpp"

#include "drystone/physics/settle.hpp"

#include <gtest/gtest.h>

namespace drystone::physics {
namespace {

using test::at;
using test::box_stone;
using test::flat_terrain;
using test::lowest_z;

TEST(SettleScene, StoneLyingOnAFaceIsStable) {
  const SettleScene scene(flat_terrain(), {});
  const model::Stone box = box_stone("c", Vector3(1.0, 0.7, 0.5));
  SettleParameters params;
  params.drop_height_m = 0.02;
  const SettleResult r = scene.validate(box, at(0.5, 0.5, 0.25, 0, 0, 0.3), params);
  EXPECT_EQ(r.status, SettleStatus::kStable) << to_string(r.status);
  EXPECT_TRUE(r.came_to_rest);
  EXPECT_LT(r.time_to_rest_s, 1.5);
  EXPECT_LT(r.candidate_translation_m, 0.01);
  EXPECT_LT(r.candidate_rotation_rad, 0.01);
}

TEST(SettleScene, StoneBalancedOnAnEdgeIsRejected) {
  const SettleScene scene(flat_terrain(), {});
  const model::Stone box = box_stone("c", Vector3(0.8, 0.8, 0.8));
  Transform pose = at(0, 0, 0, 0, 0.25 * M_PI + 4.0 * M_PI / 180.0);
  pose.translation().z() = -lowest_z(box.mesh, pose) + 0.001;
  const SettleResult r = scene.validate(box, pose);
  EXPECT_NE(r.status, SettleStatus::kStable);
  EXPECT_EQ(r.status, SettleStatus::kMovedTooFar) << to_string(r.status);
  EXPECT_GT(r.candidate_rotation_rad, 0.15);
}

TEST(SettleScene, StoneStackedOnAPlacedStoneIsStableAndDisturbsNothing) {
  const model::Stone base = box_stone("base", Vector3(1.2, 0.9, 0.5));
  const std::vector<PlacedStone> placed = {{&base, at(0, 0, 0.25)}};
  const SettleScene scene(flat_terrain(), placed);
  const model::Stone top = box_stone("top", Vector3(0.8, 0.6, 0.4));
  const SettleResult r = scene.validate(top, at(0.05, 0.0, 0.5 + 0.2 + 0.001));
  EXPECT_EQ(r.status, SettleStatus::kStable) << to_string(r.status);
  EXPECT_EQ(r.dynamic_neighbours, 1u);
  EXPECT_LT(r.max_placed_translation_m, 0.005);
}

TEST(SettleScene, AStoneHeldFixedStaysWhereItIsAndCarriesTheCandidate) {
  // A base stone measured 10 cm above the ground (the model cannot hold it up there): dynamic, it
  // falls and counts as disturbed; held fixed, it stays, carries the candidate, and is not
  // measured.
  const model::Stone base = box_stone("base", Vector3(1.2, 0.9, 0.5));
  const model::Stone top = box_stone("top", Vector3(0.8, 0.6, 0.4));
  const Transform on_top = at(0.05, 0.0, 0.1 + 0.5 + 0.2 + 0.001);
  const std::vector<PlacedStone> loose = {{&base, at(0, 0, 0.35)}};
  const SettleResult falls = SettleScene(flat_terrain(), loose).validate(top, on_top);
  EXPECT_EQ(falls.status, SettleStatus::kDisturbedPlaced) << to_string(falls.status);
  const std::vector<PlacedStone> held = {{&base, at(0, 0, 0.35), true}};
  const SettleResult r = SettleScene(flat_terrain(), held).validate(top, on_top);
  EXPECT_EQ(r.status, SettleStatus::kStable) << to_string(r.status);
  EXPECT_EQ(r.dynamic_neighbours, 0u);
  EXPECT_EQ(r.static_neighbours, 1u);
  EXPECT_EQ(r.max_placed_translation_m, 0.0);
}

TEST(SettleScene, CandidatePushingAPlacedStoneOffItsPerchIsDisturbing) {
  // A tall slab standing on its end next to where a heavy stone is dropped edge-first onto it.
  const model::Stone slab = box_stone("slab", Vector3(0.25, 1.0, 1.4));
  const std::vector<PlacedStone> placed = {{&slab, at(0, 0, 0.7 + 0.0005)}};
  const SettleScene scene(flat_terrain(), placed);
  const model::Stone heavy = box_stone("heavy", Vector3(1.0, 0.8, 0.8));
  // Leaning on the slab's top edge: it pushes the slab over.
  Transform pose = at(0.62, 0, 0, 0, 0.5);
  pose.translation().z() = 1.2;
  SettleParameters params;
  params.stop_early = false;
  const SettleResult r = scene.validate(heavy, pose, params);
  EXPECT_EQ(r.status, SettleStatus::kDisturbedPlaced) << to_string(r.status);
  EXPECT_EQ(r.most_disturbed_id, "slab");
  EXPECT_GT(r.max_placed_translation_m, 0.02);
}

TEST(SettleScene, FarStonesAreLeftOutOrFixed) {
  const model::Stone b = box_stone("b", Vector3(0.5, 0.5, 0.5));
  const std::vector<PlacedStone> placed = {
      {&b, at(0.0, 0.0, 0.25)}, {&b, at(2.0, 0.0, 0.25)}, {&b, at(4.5, 0.0, 0.25)}};
  const SettleScene scene(flat_terrain(), placed);
  SettleParameters params;
  params.dynamic_radius_m = 0.5;
  params.static_margin_m = 1.0;
  const SettleResult r = scene.validate(b, at(0.6, 0.0, 0.26), params);
  EXPECT_EQ(r.dynamic_neighbours, 1u);
  EXPECT_EQ(r.static_neighbours, 1u);
  EXPECT_EQ(r.status, SettleStatus::kStable) << to_string(r.status);
}

TEST(SettleScene, StoneOffTheTerrainEdgeFallsOff) {
  const SettleScene scene(flat_terrain(2.0), {});
  const model::Stone b = box_stone("b", Vector3(0.5, 0.5, 0.5));
  const SettleResult r = scene.validate(b, at(4.0, 0.0, 0.3));
  EXPECT_EQ(r.status, SettleStatus::kFellOffTerrain) << to_string(r.status);
}

TEST(SettleScene, DegenerateCandidateThrowsNamingIt) {
  const SettleScene scene(flat_terrain(), {});
  model::Stone flat = box_stone("pancake", Vector3(0.5, 0.5, 0.5));
  for (auto& v : flat.mesh.vertices) v.z() = 0.0;
  try {
    (void)scene.validate(flat, at(0, 0, 0.3));
    FAIL() << "expected std::invalid_argument";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("pancake"), std::string::npos);
  }
}

}  // namespace
}  // namespace drystone::physics
