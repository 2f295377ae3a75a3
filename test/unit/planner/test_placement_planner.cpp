#include "drystone/planner/placement_planner.hpp"

#include "drystone/model/stone_generator.hpp"
#include "planner_test_helpers.hpp"

#include <gtest/gtest.h>

namespace drystone::planner {
namespace {

using model::Vector3;

// `count` generated stones of 300-500 kg (seed 1) and their attributes; the stones outlive the
// attributes that point at them.
struct SmallInventory {
  std::vector<model::Stone> stones;
  std::vector<StoneAttributes> attributes;
  explicit SmallInventory(std::size_t count) {
    model::StoneGeneratorSettings generator;
    generator.count = count;
    generator.mass_min_kg = 300;
    generator.mass_max_kg = 500;
    stones = model::generate_stones(generator);
    for (const auto& s : stones) attributes.push_back(compute_stone_attributes(s));
  }
};

// The count of a stage in PlanResult::stage_counts (0 when absent).
std::size_t stage_count(const PlanResult& result, const std::string& stage) {
  for (const auto& [name, n] : result.stage_counts)
    if (name == stage) return n;
  return 0;
}

// The stone's extent across the test wall (site y) at `pose`: (lowest, highest), m.
std::pair<double, double> y_extent(const StoneAttributes& a, const model::Transform& pose) {
  double y_min = 1e300, y_max = -1e300;
  for (const auto& v : a.hull.vertices) {
    const Vector3 p = pose * v;
    y_min = std::min(y_min, p.y()), y_max = std::max(y_max, p.y());
  }
  return {y_min, y_max};
}

// "name=count ..." of a result's rejections, for failure messages.
std::string rejections_text(const PlanResult& result) {
  std::string text;
  for (const auto& [name, count] : result.rejections)
    text += name + "=" + std::to_string(count) + " ";
  return text;
}

// The best placement of `result` as a stone of the wall (settled pose).
physics::PlacedStone best_as_placed(const std::vector<StoneAttributes>& attributes,
                                    const PlanResult& result) {
  return {attributes[result.ranked.front().stone_index].stone,
          result.ranked.front().settled_site_T_stone};
}

// Stones 0 .. count-1 but the one `result` placed.
std::vector<std::size_t> all_but_best(std::size_t count, const PlanResult& result) {
  std::vector<std::size_t> rest;
  for (std::size_t i = 0; i < count; ++i)
    if (i != result.ranked.front().stone_index) rest.push_back(i);
  return rest;
}

// Three small stones on the 1 m test wall, the first of them planned on the empty site: the
// wall the as-built reconciliation tests measure variants of. Not copyable (the planners and
// attributes hold references into it).
struct FirstStoneOnTheWall {
  model::Heightfield terrain = testing::flat_terrain();
  WallGeometry wall{testing::straight_wall(), terrain};
  SmallInventory inventory{3};
  PlanResult first;
  FirstStoneOnTheWall() {
    PlannerSettings settings;
    settings.threads = 2;
    first = PlacementPlanner(wall, terrain, settings).plan(inventory.attributes, {{0, 1, 2}}, {});
  }
  FirstStoneOnTheWall(const FirstStoneOnTheWall&) = delete;
  FirstStoneOnTheWall& operator=(const FirstStoneOnTheWall&) = delete;
  // The two stones left planned on `placed`.
  PlanResult plan(const PlannerSettings& settings,
                  std::span<const physics::PlacedStone> placed) const {
    return PlacementPlanner(wall, terrain, settings)
        .plan(inventory.attributes, all_but_best(3, first), placed);
  }
  physics::PlacedStone first_stone() const { return best_as_placed(inventory.attributes, first); }
};

// One box-shaped stone on the 1 m test wall, planned with course poses only (no descriptor
// matches: the box lies square to the wall). The attributes point at `stone`: not copyable.
struct OneBoxOnTheWall {
  model::Heightfield terrain = testing::flat_terrain();
  WallGeometry wall{testing::straight_wall(), terrain};
  model::Stone stone;
  std::vector<StoneAttributes> attributes;
  PlannerSettings settings;
  OneBoxOnTheWall(const std::string& id, double x_m, double y_m, double z_m)
      : stone(model::make_stone(id, testing::subdivide(testing::centred_box(x_m, y_m, z_m), 3))),
        attributes{compute_stone_attributes(stone)} {
    settings.threads = 2;
    settings.knn = 0;
  }
  OneBoxOnTheWall(const OneBoxOnTheWall&) = delete;
  OneBoxOnTheWall& operator=(const OneBoxOnTheWall&) = delete;
  PlanResult plan() const {
    const std::vector<std::size_t> available = {0};
    return PlacementPlanner(wall, terrain, settings).plan(attributes, available, {});
  }
  // The placed stone's extent across the wall (y_extent of the best placement).
  std::pair<double, double> across(const PlanResult& result) const {
    return y_extent(attributes[0], result.ranked.front().site_T_stone);
  }
};

TEST(PlacementPlanner, EmptyInventoryIsAStatus) {
  const auto terrain = testing::flat_terrain();
  const WallGeometry wall(testing::straight_wall(), terrain);
  const PlacementPlanner planner(wall, terrain);
  const auto result = planner.plan({}, {}, {});
  EXPECT_EQ(result.status, PlanStatus::kInventoryEmpty);
  EXPECT_FALSE(result.reason.empty());
}

TEST(PlacementPlanner, FirstStoneGoesToAWallEndInsideTheFacesAndIsStable) {
  const auto terrain = testing::flat_terrain();
  const WallGeometry wall(testing::straight_wall(), terrain);
  const SmallInventory inventory(4);
  const auto& attributes = inventory.attributes;
  std::vector<std::size_t> available = {0, 1, 2, 3};
  PlannerSettings settings;
  settings.threads = 2;
  const PlacementPlanner planner(wall, terrain, settings);
  const auto result = planner.plan(attributes, available, {});
  ASSERT_EQ(result.status, PlanStatus::kPlaced) << result.reason;
  const auto& best = result.ranked.front();
  // Within the target faces (plus tolerance), on the ground, near an end of the wall.
  for (const auto& v : attributes[best.stone_index].hull.vertices) {
    const Vector3 p = best.settled_site_T_stone * v;
    EXPECT_LE(std::abs(p.y()) - 0.5, settings.max_protrusion_m + 0.03);
    EXPECT_GT(p.z(), -0.03);
  }
  const double x = best.settled_site_T_stone.translation().x();
  EXPECT_TRUE(x < 1.5 || x > 2.5) << x;
  EXPECT_EQ(best.metrics.settle, physics::SettleStatus::kStable);
  // Ranked by score, and the stage counts shrink stage after stage.
  for (std::size_t i = 1; i < result.ranked.size(); ++i)
    EXPECT_LE(result.ranked[i - 1].metrics.score, result.ranked[i].metrics.score);
  std::size_t poses = 0, heuristics = 0;
  for (const auto& [name, count] : result.stage_counts) {
    if (name == "poses") poses = count;
    if (name == "heuristics") heuristics = count;
  }
  EXPECT_GT(poses, heuristics);
  // Same inputs, same answer (threads do not change it).
  PlannerSettings one_thread = settings;
  one_thread.threads = 1;
  const auto again = PlacementPlanner(wall, terrain, one_thread).plan(attributes, available, {});
  ASSERT_EQ(again.status, PlanStatus::kPlaced);
  EXPECT_EQ(again.ranked.front().stone_id, best.stone_id);
  EXPECT_TRUE(again.ranked.front().settled_site_T_stone.isApprox(best.settled_site_T_stone, 1e-9));
}

TEST(PlacementPlanner, APlaceThatFailedOnTheMachineIsNotProposedAgain) {
  // The held stone met an obstacle at its first placement: planned again for that stone alone,
  // avoiding where it failed, it goes at least avoid_radius_m away (or the status says none).
  const auto terrain = testing::flat_terrain();
  const WallGeometry wall(testing::straight_wall(), terrain);
  const SmallInventory inventory(1);
  PlannerSettings settings;
  settings.threads = 2;
  const PlacementPlanner planner(wall, terrain, settings);
  const std::vector<std::size_t> held = {0};
  const auto first = planner.plan(inventory.attributes, held, {});
  ASSERT_EQ(first.status, PlanStatus::kPlaced) << first.reason;
  const Vector3 failed = first.ranked.front().site_T_stone.translation();
  const std::vector<Vector3> avoid = {failed};
  const auto again = planner.plan(inventory.attributes, held, {}, avoid);
  EXPECT_GT(again.rejections.count("avoided") ? again.rejections.at("avoided") : 0U, 0U);
  ASSERT_EQ(again.status, PlanStatus::kPlaced) << again.reason;  // the wall has other places
  for (const auto& p : again.ranked)
    EXPECT_GE((p.site_T_stone.translation() - failed).norm(), settings.avoid_radius_m - 0.1)
        << "ICP may move a pose a little after the check";
  EXPECT_GE((again.ranked.front().site_T_stone.translation() - failed).norm(),
            settings.avoid_radius_m);
}

TEST(PlacementPlanner, APlaceThatFailedForOneStoneIsAvoidedForThatStoneOnly) {
  // No grasp of the chosen stone worked at its placement: planned again, that stone is not
  // proposed there, while the other stone still may be.
  const auto terrain = testing::flat_terrain();
  const WallGeometry wall(testing::straight_wall(), terrain);
  const SmallInventory inventory(2);
  PlannerSettings settings;
  settings.threads = 2;
  const PlacementPlanner planner(wall, terrain, settings);
  const std::vector<std::size_t> both = {0, 1};
  const auto first = planner.plan(inventory.attributes, both, {});
  ASSERT_EQ(first.status, PlanStatus::kPlaced) << first.reason;
  const std::size_t stone = first.ranked.front().stone_index;
  const Vector3 failed = first.ranked.front().site_T_stone.translation();
  const std::vector<StoneAvoid> avoid = {{stone, failed}};
  const auto again = planner.plan(inventory.attributes, both, {}, {}, avoid);
  EXPECT_GT(again.rejections.count("avoided") ? again.rejections.at("avoided") : 0U, 0U);
  ASSERT_EQ(again.status, PlanStatus::kPlaced) << again.reason;
  for (const auto& p : again.ranked)
    if (p.stone_index == stone) {
      EXPECT_GE((p.site_T_stone.translation() - failed).norm(), settings.avoid_radius_m - 0.1)
          << "ICP may move a pose a little after the check";
    }
  const auto& best = again.ranked.front();
  EXPECT_TRUE(best.stone_index != stone ||
              (best.site_T_stone.translation() - failed).norm() >= settings.avoid_radius_m);
}

TEST(PlacementPlanner, CoursePosesLayABlockFlatWithItsFaceOnTheTargetFace) {
  // Course poses only (no descriptor matches): a 0.8 x 0.45 x 0.3 block on empty ground.
  OneBoxOnTheWall box("block", 0.8, 0.45, 0.3);
  const auto result = box.plan();
  ASSERT_EQ(result.status, PlanStatus::kPlaced) << result.reason;
  std::size_t course = 0, matches = 1;
  for (const auto& [name, count] : result.stage_counts) {
    if (name == "course_poses") course = count;
    if (name == "matches") matches = count;
  }
  EXPECT_EQ(matches, 0u);
  EXPECT_GT(course, 0u);
  const auto& pose = result.ranked.front().settled_site_T_stone;
  // Square to the wall: each box axis along a site axis (within 5 degrees).
  for (int k = 0; k < 3; ++k)
    EXPECT_GT(pose.linear().col(k).cwiseAbs().maxCoeff(), std::cos(5.0 * M_PI / 180.0)) << k;
  // On the ground, and flush with one face: its outermost point within 4 cm of it.
  double lowest = 1e300, outermost = -1e300;
  for (const auto& v : box.attributes[0].hull.vertices) {
    const Vector3 p = pose * v;
    lowest = std::min(lowest, p.z());
    outermost = std::max(outermost, std::abs(p.y()));
  }
  EXPECT_NEAR(lowest, 0.0, 0.03);
  EXPECT_NEAR(outermost, 0.5, 0.04);
  // Its length lies along the wall or into it, never up: the bed is a large face.
  EXPECT_LT(std::abs(pose.linear().col(0).z()), 0.1);
}

TEST(PlacementPlanner, AStoneALittleNarrowerThanTheWallIsCentredAsAThroughStone) {
  // A 0.87 m cube on the 1 m wall: whichever way it lies, against a face it leaves 12-13 cm
  // before the other one, too narrow for a face stone, too wide for a through stone (8 cm).
  // Centred, it is within 7 cm of both faces.
  OneBoxOnTheWall box("cube", 0.87, 0.87, 0.87);
  const auto refused = box.plan();
  EXPECT_NE(refused.status, PlanStatus::kPlaced);
  EXPECT_GT(refused.rejections.count("blocks_opposite_face"), 0u);
  box.settings.centre_through_stones = true;
  const auto centred = box.plan();
  ASSERT_EQ(centred.status, PlanStatus::kPlaced) << centred.reason;
  const auto [y_min, y_max] = box.across(centred);
  EXPECT_LE(0.5 - y_max, box.settings.through_stone_tolerance_m + 0.01);  // left face
  EXPECT_LE(y_min + 0.5, box.settings.through_stone_tolerance_m + 0.01);  // right face
  EXPECT_GE(0.5 - y_max, -0.01);
  EXPECT_GE(y_min + 0.5, -0.01);
}

TEST(PlacementPlanner, AWiderCentredGapTakesAStoneThatLeaves22CmBeforeTheOtherFace) {
  // A 0.78 m cube on the 1 m wall leaves 22 cm before the other face: refused centred within
  // the 8 cm tolerance, placed as a through stone within 12 cm of both faces with
  // centred_through_max_gap_m 0.12.
  OneBoxOnTheWall box("cube", 0.78, 0.78, 0.78);
  box.settings.centre_through_stones = true;
  const auto refused = box.plan();
  EXPECT_NE(refused.status, PlanStatus::kPlaced);
  box.settings.centred_through_max_gap_m = 0.12;
  const auto centred = box.plan();
  ASSERT_EQ(centred.status, PlanStatus::kPlaced)
      << centred.reason << "; rejected: " << rejections_text(centred);
  const auto [y_min, y_max] = box.across(centred);
  EXPECT_LE(0.5 - y_max, 0.12 + 0.01);
  EXPECT_LE(y_min + 0.5, 0.12 + 0.01);
  EXPECT_GE(0.5 - y_max, 0.05);  // centred, not against one face
  EXPECT_GE(y_min + 0.5, 0.05);
}

TEST(PlacementPlanner, AThroughStoneLongerThanTheWallIsThickStandsEquallyProudOfBothFaces) {
  // A 1.06 x 0.8 x 0.8 m block on the 1 m wall: along the wall it leaves 20 cm before the other
  // face (a slot no stone fills); across it, pushed onto one face, it would stick out of the
  // other by 5 cm, beyond the 4 cm tolerance. Balanced, it stands 3 cm proud of both faces.
  OneBoxOnTheWall box("block", 1.06, 0.8, 0.8);
  const auto refused = box.plan();
  EXPECT_NE(refused.status, PlanStatus::kPlaced);
  EXPECT_GT(refused.rejections.count("blocks_opposite_face"), 0u);
  box.settings.balance_long_through_stones = true;
  const auto balanced = box.plan();
  ASSERT_EQ(balanced.status, PlanStatus::kPlaced)
      << balanced.reason << "; rejected: " << rejections_text(balanced);
  const auto [y_min, y_max] = box.across(balanced);
  EXPECT_NEAR(y_max - 0.5, 0.03, 0.015);   // proud of the left face
  EXPECT_NEAR(-0.5 - y_min, 0.03, 0.015);  // and of the right one
}

TEST(PlacementPlanner, AStepStuckOnTheSlotRuleIsPlannedAgainWithoutIt) {
  // The 0.87 m cube leaves 12-13 cm before the other face whichever way it lies: refused by
  // the slot rule, and placed against one face when the stuck step is planned without it.
  OneBoxOnTheWall box("cube", 0.87, 0.87, 0.87);
  const auto refused = box.plan();
  EXPECT_NE(refused.status, PlanStatus::kPlaced);
  EXPECT_GT(refused.rejections.count("blocks_opposite_face"), 0u);
  box.settings.relax_slot_rule_when_stuck = true;
  const auto relaxed = box.plan();
  ASSERT_EQ(relaxed.status, PlanStatus::kPlaced) << relaxed.reason;
  EXPECT_EQ(stage_count(relaxed, "relaxed_slot_rule"), 1u);
  const auto [y_min, y_max] = box.across(relaxed);
  // Against one face, the slot on the other.
  EXPECT_LE(std::min(0.5 - y_max, y_min + 0.5), 0.03);
  EXPECT_GE(std::max(0.5 - y_max, y_min + 0.5), 0.10);
}

TEST(PlacementPlanner, ThePushOntoTheFaceMeasuresTheNearFaceWithPushByNearFace) {
  // A 1.01 m long block across the 1 m wall, set 1 cm inside its own face, sticks 2-3 cm out
  // of the other (its collision hull is a little larger than the box). Pushed by the larger of
  // the two protrusions it moves further out of the other face, beyond the 4 cm tolerance;
  // pushed by its own face's, it stays.
  OneBoxOnTheWall box("block", 1.01, 0.8, 0.8);
  const auto refused = box.plan();
  EXPECT_NE(refused.status, PlanStatus::kPlaced);
  EXPECT_GT(refused.rejections.count("protrusion"), 0u);
  box.settings.push_by_near_face = true;
  const auto placed = box.plan();
  ASSERT_EQ(placed.status, PlanStatus::kPlaced)
      << placed.reason << "; rejected: " << rejections_text(placed);
  const auto [y_min, y_max] = box.across(placed);
  // One face 1 cm inside, the other proud within the tolerance: a through stone.
  EXPECT_NEAR(std::min(y_max - 0.5, -0.5 - y_min), -0.01, 0.01);
  EXPECT_GT(std::max(y_max - 0.5, -0.5 - y_min), 0.0);
  EXPECT_LE(std::max(y_max - 0.5, -0.5 - y_min), box.settings.max_protrusion_m + 0.005);
}

TEST(PlacementPlanner, AStepStuckOnTheJointRulesIsPlannedAgainWithoutThem) {
  // Joints must be closed or 10 m wide: no stone on the 4 m wall leaves both of its openings
  // so, every pose fails the joint rule. With relax_joint_rules_when_stuck the step is planned
  // again without the rule and places the stone, and says so.
  const auto terrain = testing::flat_terrain();
  const WallGeometry wall(testing::straight_wall(), terrain);
  const SmallInventory inventory(1);
  const std::vector<std::size_t> available = {0};
  PlannerSettings settings;
  settings.threads = 2;
  settings.min_joint_slot_m = 10.0;
  const auto stuck =
      PlacementPlanner(wall, terrain, settings).plan(inventory.attributes, available, {});
  EXPECT_NE(stuck.status, PlanStatus::kPlaced);
  EXPECT_GT(stuck.rejections.count("joint_gap"), 0U);
  settings.relax_joint_rules_when_stuck = true;
  const auto relaxed =
      PlacementPlanner(wall, terrain, settings).plan(inventory.attributes, available, {});
  ASSERT_EQ(relaxed.status, PlanStatus::kPlaced) << relaxed.reason;
  EXPECT_EQ(stage_count(relaxed, "relaxed_joint_rules"), 1U);
  EXPECT_EQ(relaxed.rejections.count("joint_gap"), 0U);
}

TEST(PlacementPlanner, AStoneThickerThanTheWallIsRejectedWithAStatus) {
  // 1.6 x 1.4 x 1.2 m on the 1 m wall: no orientation fits between the faces.
  const auto terrain = testing::flat_terrain();
  const WallGeometry wall(testing::straight_wall(), terrain);
  const auto stone =
      model::make_stone("boulder", testing::subdivide(testing::centred_box(1.6, 1.4, 1.2), 3));
  const std::vector<StoneAttributes> attributes = {compute_stone_attributes(stone)};
  const std::vector<std::size_t> available = {0};
  PlannerSettings settings;
  settings.threads = 2;
  const auto result = PlacementPlanner(wall, terrain, settings).plan(attributes, available, {});
  EXPECT_TRUE(result.status == PlanStatus::kAllRejected ||
              result.status == PlanStatus::kNoCandidate)
      << to_string(result.status);
  EXPECT_TRUE(result.ranked.empty());
  EXPECT_FALSE(result.reason.empty());
}

TEST(PlacementPlanner, WhenEveryCandidateFailsThePhysicsTheNextRoundsAreTried) {
  const auto terrain = testing::flat_terrain();
  const WallGeometry wall(testing::straight_wall(), terrain);
  const SmallInventory inventory(3);
  const auto& attributes = inventory.attributes;
  const std::vector<std::size_t> available = {0, 1, 2};
  PlannerSettings settings;
  settings.threads = 2;
  settings.max_icp_candidates = 2;
  settings.max_physics_candidates = 1;
  settings.reseat_in_physics = false;
  // No candidate can come to rest this close to its planned pose: every round fails.
  settings.settle.max_candidate_translation_m = 1e-7;
  settings.physics_rounds = 1;
  const auto one = PlacementPlanner(wall, terrain, settings).plan(attributes, available, {});
  EXPECT_EQ(one.status, PlanStatus::kAllUnstable) << one.reason;
  EXPECT_EQ(stage_count(one, "physics_rounds"), 1u);
  EXPECT_EQ(stage_count(one, "physics_input"), 1u);
  EXPECT_EQ(stage_count(one, "preranked"), 2u);
  settings.physics_rounds = 3;
  const auto three = PlacementPlanner(wall, terrain, settings).plan(attributes, available, {});
  EXPECT_EQ(three.status, PlanStatus::kAllUnstable) << three.reason;
  EXPECT_EQ(stage_count(three, "physics_rounds"), 3u);
  EXPECT_EQ(stage_count(three, "preranked"), 6u);  // a new chunk refined in every round
  // Each round simulates the best candidate not simulated yet (near-duplicates of one already
  // simulated are skipped, so a round may find none).
  const std::size_t simulated = stage_count(three, "physics_input");
  EXPECT_GE(simulated, 2u);
  EXPECT_LE(simulated, 3u);
  std::size_t failed = 0;
  for (const auto& [name, n] : three.rejections)
    if (name.rfind("physics_", 0) == 0) failed += n;
  EXPECT_EQ(failed, simulated);
}

TEST(PlacementPlanner,
     TheWholeWallCheckRejectsACandidateThatMovesTheWallButNotForAStoneFallingAnyway) {
  const auto terrain = testing::flat_terrain();
  const WallGeometry wall(testing::straight_wall(), terrain);
  const SmallInventory inventory(3);
  const auto& attributes = inventory.attributes;
  PlannerSettings settings;
  settings.threads = 2;
  settings.whole_wall_check_s = 3.0;
  const auto first = PlacementPlanner(wall, terrain, settings).plan(attributes, {{0, 1, 2}}, {});
  ASSERT_EQ(first.status, PlanStatus::kPlaced) << first.reason;
  // The wall so far: the first stone, and a cube standing on its edge 2 m outside the wall,
  // which falls whatever the planner does.
  const auto cube =
      model::make_stone("cube", testing::subdivide(testing::centred_box(0.4, 0.4, 0.4), 3));
  model::Transform on_edge = model::Transform::Identity();
  on_edge.linear() = Eigen::AngleAxisd(40.0 * M_PI / 180.0, Vector3::UnitX()).toRotationMatrix();
  on_edge.translation() = Vector3(2.0, 2.5, 0.4 * std::sqrt(0.5) + 0.01);
  const std::vector<physics::PlacedStone> placed = {
      best_as_placed(attributes, first), {&cube, on_edge * cube.canonical_T_source.inverse()}};
  const auto rest = all_but_best(3, first);
  // The falling cube is no reason to reject a candidate.
  const auto second = PlacementPlanner(wall, terrain, settings).plan(attributes, rest, placed);
  ASSERT_EQ(second.status, PlanStatus::kPlaced) << second.reason;
  EXPECT_GE(stage_count(second, "whole_wall_checked"), 1u);
  // With no movement allowed at all, every candidate moves the wall (by a hair).
  settings.whole_wall_max_translation_m = 0.0;
  const auto strict = PlacementPlanner(wall, terrain, settings).plan(attributes, rest, placed);
  EXPECT_EQ(strict.status, PlanStatus::kAllUnstable);
  EXPECT_NE(strict.reason.find("whole-wall"), std::string::npos) << strict.reason;
  EXPECT_GE(strict.rejections.count("whole_wall_moved"), 1u);
  // A round whose stable candidates all move the wall is not the end: the next rounds try.
  EXPECT_GE(stage_count(strict, "physics_rounds"), 2u);
  EXPECT_GT(stage_count(strict, "whole_wall_checked"), stage_count(second, "whole_wall_checked"));
}

TEST(PlacementPlanner, TheWholeWallCheckRefusesACandidateStillMovingAtItsEnd) {
  const auto terrain = testing::flat_terrain();
  const WallGeometry wall(testing::straight_wall(), terrain);
  const SmallInventory inventory(3);
  const auto& attributes = inventory.attributes;
  PlannerSettings settings;
  settings.threads = 2;
  settings.whole_wall_check_s = 1.0;
  const auto first = PlacementPlanner(wall, terrain, settings).plan(attributes, {{0, 1, 2}}, {});
  ASSERT_EQ(first.status, PlanStatus::kPlaced) << first.reason;
  const std::vector<physics::PlacedStone> placed = {best_as_placed(attributes, first)};
  const auto rest = all_but_best(3, first);
  // At 5 mm over the check's last 0.5 s the settled candidates are at rest ...
  settings.whole_wall_max_late_translation_m = 0.005;
  const auto at_rest = PlacementPlanner(wall, terrain, settings).plan(attributes, rest, placed);
  ASSERT_EQ(at_rest.status, PlanStatus::kPlaced) << at_rest.reason;
  EXPECT_EQ(at_rest.rejections.count("whole_wall_still_moving"), 0u);
  // ... but over a check as short as the window, before a body at rest is put to sleep, every
  // one still moves by a hair, and at no movement allowed the plan says so.
  settings.whole_wall_check_s = 0.05;
  settings.whole_wall_late_window_s = 0.05;
  settings.whole_wall_max_late_translation_m = 1e-12;
  const auto strict = PlacementPlanner(wall, terrain, settings).plan(attributes, rest, placed);
  EXPECT_EQ(strict.status, PlanStatus::kAllUnstable);
  EXPECT_GE(strict.rejections.count("whole_wall_still_moving"), 1u);
  EXPECT_EQ(strict.rejections.count("whole_wall_moved"), 0u);
  EXPECT_NE(strict.reason.find("still moved at its end"), std::string::npos) << strict.reason;
  // A stuck step is planned once more on a wider search when asked to, and says so.
  EXPECT_EQ(strict.reason.find("without more matches and seats"), std::string::npos);
  settings.stuck_search_factor = 2;
  const auto wider = PlacementPlanner(wall, terrain, settings).plan(attributes, rest, placed);
  EXPECT_EQ(wider.status, PlanStatus::kAllUnstable);
  EXPECT_NE(wider.reason.find("without more matches and seats"), std::string::npos) << wider.reason;
}

TEST(PlacementPlanner, AMeasuredAsBuiltPoseThatFloatsIsSettledBeforeTheCandidatesAreJudged) {
  // The controller's as-built poses are measured (ICP of a reconstructed mesh) and can float a
  // few centimetres above what carries them. Without the reconciliation, that stone drops in
  // every validation world near it and each such candidate "disturbs" it.
  const FirstStoneOnTheWall w;
  ASSERT_EQ(w.first.status, PlanStatus::kPlaced) << w.first.reason;
  PlannerSettings settings;
  settings.threads = 2;
  auto floating = w.first_stone();
  floating.site_T_stone.translation().z() += 0.05;
  const std::vector<physics::PlacedStone> placed = {floating};

  settings.reconcile_as_built_s = 0.0;
  const auto raw = w.plan(settings, placed);
  EXPECT_GE(raw.rejections.count("physics_disturbed_placed"), 1u);
  EXPECT_EQ(stage_count(raw, "reconcile_mm"), 0u);

  settings.reconcile_as_built_s = 2.0;
  const auto reconciled = w.plan(settings, placed);
  ASSERT_EQ(reconciled.status, PlanStatus::kPlaced) << reconciled.reason;
  EXPECT_EQ(reconciled.rejections.count("physics_disturbed_placed"), 0u);
  // It dropped the 5 cm it floated, give or take its settling on the ground.
  EXPECT_NEAR(static_cast<double>(stage_count(reconciled, "reconcile_mm")), 50.0, 10.0);
  // Beyond reconcile_hold_beyond_m (3 cm) it is held fixed where it was measured instead: never
  // "disturbed" either.
  EXPECT_EQ(stage_count(reconciled, "reconcile_held"), 1u);
  settings.reconcile_hold_beyond_m = 0.08;
  const auto settled = w.plan(settings, placed);
  ASSERT_EQ(settled.status, PlanStatus::kPlaced) << settled.reason;
  EXPECT_EQ(stage_count(settled, "reconcile_held"), 0u);
  EXPECT_EQ(settled.rejections.count("physics_disturbed_placed"), 0u);
}

TEST(PlacementPlanner, AStoneStillMovingAfterTheReconciliationIsHeldFixedNotBlamedOnTheCandidates) {
  // A reconciliation too short for a stone to come to rest (here 0.05 s for one measured 10 cm
  // above its bed: it has dropped about a centimetre, within reconcile_hold_beyond_m) leaves it
  // on its way down, and it would fall as far in every validation world near it.
  const FirstStoneOnTheWall w;
  ASSERT_EQ(w.first.status, PlanStatus::kPlaced) << w.first.reason;
  PlannerSettings settings;
  settings.threads = 2;
  auto floating = w.first_stone();
  floating.site_T_stone.translation().z() += 0.10;
  const std::vector<physics::PlacedStone> placed = {floating};

  settings.reconcile_as_built_s = 0.05;
  const auto blamed = w.plan(settings, placed);
  EXPECT_EQ(stage_count(blamed, "reconcile_held"), 0u);
  EXPECT_GE(blamed.rejections.count("physics_disturbed_placed"), 1u);

  settings.reconcile_hold_still_moving_m = 0.02;
  const auto held = w.plan(settings, placed);
  ASSERT_EQ(held.status, PlanStatus::kPlaced) << held.reason;
  EXPECT_EQ(stage_count(held, "reconcile_held"), 1u);
  EXPECT_EQ(stage_count(held, "reconcile_held_moving"), 1u);
  EXPECT_EQ(held.rejections.count("physics_disturbed_placed"), 0u);

  // A stone at rest where it was placed is not held.
  const std::vector<physics::PlacedStone> resting = {w.first_stone()};
  const auto at_rest = w.plan(settings, resting);
  ASSERT_EQ(at_rest.status, PlanStatus::kPlaced) << at_rest.reason;
  EXPECT_EQ(stage_count(at_rest, "reconcile_held"), 0u);
  EXPECT_EQ(stage_count(at_rest, "reconcile_held_moving"), 0u);
}

TEST(PlacementPlanner, AStoneHeldFixedInTheReconciliationHasItsNeighboursSettledAgainstIt) {
  // A cube measured 10 cm above the ground and 5 cm into the wall's first stone: in the
  // reconciliation the two push each other apart and the cube drops, so it is held at its
  // measured pose. Back there it overlaps the first stone again, which was settled as if the
  // cube had gone: in every validation world near it the held cube would push it out
  // ("disturbed"), unless the first stone settles again against the held cube.
  const FirstStoneOnTheWall w;
  ASSERT_EQ(w.first.status, PlanStatus::kPlaced) << w.first.reason;
  PlannerSettings settings;
  settings.threads = 2;
  const physics::PlacedStone neighbour = w.first_stone();
  const model::Aabb beside = neighbour.stone->mesh.transformed(neighbour.site_T_stone).bounds();
  const auto cube =
      model::make_stone("cube", testing::subdivide(testing::centred_box(0.4, 0.4, 0.4), 3));
  const model::Transform floating = model::make_transform(
      Vector3(beside.max.x() - 0.05 + 0.2, beside.center().y(), 0.2 + 0.10), 0.0, 0.0, 0.0);
  const std::vector<physics::PlacedStone> placed = {
      neighbour, {&cube, floating * cube.canonical_T_source.inverse()}};

  settings.reconcile_resettle_after_hold = false;
  const auto pushed = w.plan(settings, placed);
  EXPECT_EQ(stage_count(pushed, "reconcile_held"), 1u);
  EXPECT_GE(pushed.rejections.count("physics_disturbed_placed"), 1u);

  settings.reconcile_resettle_after_hold = true;
  const auto resettled = w.plan(settings, placed);
  ASSERT_EQ(resettled.status, PlanStatus::kPlaced) << resettled.reason;
  EXPECT_EQ(resettled.rejections.count("physics_disturbed_placed"), 0u);
  // Pushed 5 cm from its measured pose by the held cube, the first stone is held there too.
  EXPECT_EQ(stage_count(resettled, "reconcile_held"), 2u);
}

TEST(PlacementPlanner, AJointNarrowerThanEveryStoneLeftDoesNotHoldTheBandAtItsBottom) {
  // A first course of two 0.4 m high blocks across the 1 m test wall, with a 0.4 m joint
  // between them down to the ground. The one stone left is 0.6 m in its smallest extent: it
  // cannot go down into the joint. With the fixed closing radius (0.15 m) the joint's bottom is
  // the lowest rim point and the band base; closed over at 0.9 of the slimmest stone, the band
  // starts on the course.
  const auto terrain = testing::flat_terrain();
  const WallGeometry wall(testing::straight_wall(), terrain);
  const auto block =
      model::make_stone("block", testing::subdivide(testing::centred_box(1.8, 1.0, 0.4), 3));
  const std::vector<physics::PlacedStone> course = {
      {&block,
       model::make_transform(Vector3(0.9, 0.0, 0.2), 0, 0, 0) * block.canonical_T_source.inverse()},
      {&block, model::make_transform(Vector3(3.1, 0.0, 0.2), 0, 0, 0) *
                   block.canonical_T_source.inverse()}};
  const auto stone =
      model::make_stone("stone", testing::subdivide(testing::centred_box(0.8, 0.7, 0.6), 3));
  const std::vector<StoneAttributes> attributes = {compute_stone_attributes(stone)};
  const std::vector<std::size_t> available = {0};
  PlannerSettings settings;
  settings.threads = 2;
  settings.knn = 0;
  const auto fixed = PlacementPlanner(wall, terrain, settings).plan(attributes, available, course);
  EXPECT_EQ(stage_count(fixed, "lowest_rim_cm"), 0u);
  EXPECT_EQ(stage_count(fixed, "band_base_cm"), 0u);
  EXPECT_NEAR(static_cast<double>(stage_count(fixed, "lowest_rim_at_cm")), 200.0, 25.0);

  settings.gap_closing_inventory_fraction = 0.9;
  const auto closed = PlacementPlanner(wall, terrain, settings).plan(attributes, available, course);
  EXPECT_NEAR(static_cast<double>(stage_count(closed, "band_base_cm")), 40.0, 2.0);
  EXPECT_NEAR(static_cast<double>(stage_count(closed, "lowest_rim_cm")), 40.0, 2.0);
  ASSERT_EQ(closed.status, PlanStatus::kPlaced)
      << closed.reason << "; rejected: " << rejections_text(closed);
  // On the course, not wedged into the joint.
  EXPECT_GT(closed.ranked.front().settled_site_T_stone.translation().z(), 0.6);

  // At half the stone's extent the radius is the fixed one again, and the joint stays open.
  settings.gap_closing_inventory_fraction = 0.5;
  const auto open = PlacementPlanner(wall, terrain, settings).plan(attributes, available, course);
  EXPECT_EQ(stage_count(open, "band_base_cm"), 0u);
}

TEST(PlacementPlanner, TheRobustnessCheckRejectsACandidateThatFailsFromAShiftedOrTiltedStart) {
  const auto terrain = testing::flat_terrain();
  const WallGeometry wall(testing::straight_wall(), terrain);
  const SmallInventory inventory(3);
  const auto& attributes = inventory.attributes;
  PlannerSettings settings;
  settings.threads = 2;
  settings.robust_offset_m = 0.015;
  // A stone on flat ground comes to rest from a start 1.5 cm off and 2 cm up.
  const auto first = PlacementPlanner(wall, terrain, settings).plan(attributes, {{0, 1, 2}}, {});
  ASSERT_EQ(first.status, PlanStatus::kPlaced) << first.reason;
  EXPECT_EQ(stage_count(first, "robust_checked"), 1u);
  EXPECT_EQ(first.rejections.count("robustness_failed"), 0u);
  // Tilted by 2 deg about the site's x and y axes, it settles back onto its face; tipped over by
  // 60 deg it falls over, from every tilted start: the one candidate is fragile, placed all the
  // same (nothing robust turned up), and the rejection names the tilt.
  settings.robust_tilt_rad = 2.0 * M_PI / 180.0;
  const auto tilted = PlacementPlanner(wall, terrain, settings).plan(attributes, {{0, 1, 2}}, {});
  ASSERT_EQ(tilted.status, PlanStatus::kPlaced) << tilted.reason;
  EXPECT_EQ(stage_count(tilted, "robust"), 1u);
  EXPECT_EQ(tilted.rejections.count("robustness_failed_tilted"), 0u);
  settings.robust_tilt_rad = 60.0 * M_PI / 180.0;
  const auto tipped = PlacementPlanner(wall, terrain, settings).plan(attributes, {{0, 1, 2}}, {});
  ASSERT_EQ(tipped.status, PlanStatus::kPlaced) << tipped.reason;
  EXPECT_EQ(stage_count(tipped, "robust"), 0u);
  EXPECT_GE(tipped.rejections.at("robustness_failed_tilted"), 1u);
  EXPECT_EQ(tipped.rejections.count("robustness_failed"), 0u);
  // Its 4 shifted starts came to rest and its 4 tilted ones did not: a share of 0.5, enough for
  // a fragile placement at robust_min_stable_share 0.5, not at 0.75 (nothing is placed).
  settings.robust_min_stable_share = 0.5;
  const auto half = PlacementPlanner(wall, terrain, settings).plan(attributes, {{0, 1, 2}}, {});
  EXPECT_EQ(half.status, PlanStatus::kPlaced) << half.reason;
  settings.robust_min_stable_share = 0.75;
  const auto refused = PlacementPlanner(wall, terrain, settings).plan(attributes, {{0, 1, 2}}, {});
  EXPECT_EQ(refused.status, PlanStatus::kAllUnstable);
  EXPECT_GE(refused.rejections.count("robustness_share_too_low"), 1u);
  EXPECT_NE(refused.reason.find("fewer than 75 %"), std::string::npos) << refused.reason;
  settings.robust_min_stable_share = 0.0;
  settings.robust_tilt_rad = 0.0;
  // Shifted by 0.6 m, a start beside the first stone lies inside it: the stones fly apart, so
  // the candidate next to it fails and a later one is taken (or none).
  const std::vector<physics::PlacedStone> placed = {best_as_placed(attributes, first)};
  const auto rest = all_but_best(3, first);
  settings.robust_offset_m = 0.6;
  const auto far = PlacementPlanner(wall, terrain, settings).plan(attributes, rest, placed);
  EXPECT_GE(far.rejections.count("robustness_failed"), 1u);
  // Robust or not, a stable placement is returned (the best stable one when none is robust) ...
  ASSERT_EQ(far.status, PlanStatus::kPlaced) << far.reason;
  // ... unless a robust one is required.
  settings.robust_required = true;
  const auto required = PlacementPlanner(wall, terrain, settings).plan(attributes, rest, placed);
  if (stage_count(far, "robust") == 0) {
    EXPECT_EQ(required.status, PlanStatus::kAllUnstable);
    EXPECT_NE(required.reason.find("a little off its pose"), std::string::npos) << required.reason;
  } else {
    ASSERT_EQ(required.status, PlanStatus::kPlaced);
    EXPECT_EQ(required.ranked.front().stone_id, far.ranked.front().stone_id);
  }
}

// --- the heuristics and the scoring on hand-built poses (PlacementPlanner::check_pose) -----------
// A straight wall along +x from 0 to 4 m, 1 m thick (left face at y = +0.5), on flat ground.
class PoseChecks : public ::testing::Test {
 protected:
  model::Heightfield terrain = testing::flat_terrain();
  WallGeometry wall{testing::straight_wall(), terrain};
  PlacementPlanner planner{wall, terrain};

  // Attributes of a stone made from `mesh` (source frame), kept alive for the placed-stone list.
  std::size_t add(const std::string& id, const model::TriangleMesh& mesh) {
    stones_.push_back(
        std::make_unique<model::Stone>(model::make_stone(id, testing::subdivide(mesh, 3))));
    attributes_.push_back(compute_stone_attributes(*stones_.back()));
    return attributes_.size() - 1;
  }
  // site_T_canonical for a stone whose source frame is put at `site_T_source`.
  model::Transform pose(std::size_t stone, const model::Transform& site_T_source) const {
    return site_T_source * stones_[stone]->canonical_T_source.inverse();
  }
  static model::Transform at(double x, double y, double z) {
    model::Transform t = model::Transform::Identity();
    t.translation() = Vector3(x, y, z);
    return t;
  }
  physics::PlacedStone placed(std::size_t stone, const model::Transform& site_T_source) const {
    return {stones_[stone].get(), pose(stone, site_T_source)};
  }
  PoseCheck check(std::size_t stone, const model::Transform& site_T_source,
                  std::vector<physics::PlacedStone> placed_stones = {}) const {
    return planner.check_pose(attributes_, stone, pose(stone, site_T_source), placed_stones);
  }

  std::vector<std::unique_ptr<model::Stone>> stones_;
  std::vector<StoneAttributes> attributes_;
};

TEST_F(PoseChecks, ABlockOnTheGroundAgainstTheFacePasses) {
  // 0.6 long, 0.45 deep, 0.3 high, its outer face 1 cm inside the left face.
  const auto block = add("block", testing::centred_box(0.6, 0.45, 0.3));
  const auto result = check(block, at(1.0, 0.265, 0.15));
  EXPECT_EQ(result.verdict, "pass");
  EXPECT_EQ(result.rim.side, 0);
  EXPECT_LE(result.protrusion_m, 0.0);
  EXPECT_NEAR(result.metrics.under_gap_m, 0.0, 0.01);
}

TEST_F(PoseChecks, AFaceStoneLeavingAnUnfillableSlotFailsAndAThroughStonePasses) {
  // 0.8 deep against the left face of the 1 m wall: 0.2 m is left before the right face, too
  // narrow for another face stone.
  const auto deep = add("deep", testing::centred_box(0.6, 0.8, 0.3));
  EXPECT_EQ(check(deep, at(1.0, 0.09, 0.15)).verdict, "blocks_opposite_face");
  // 0.95 deep: it reaches to within 4 cm of the right face, a through stone.
  const auto through = add("through", testing::centred_box(0.6, 0.95, 0.3));
  EXPECT_EQ(check(through, at(1.0, 0.015, 0.15)).verdict, "pass");
}

TEST_F(PoseChecks, ASlotTheOtherFacesStoneAlreadyFillsIsNoSlot) {
  // The 0.8 deep stone of the test above, now closing against a stone that already stands on
  // the right face in that slot (0.18 deep, y -0.49 to -0.31, as high as it): it passes.
  const auto deep = add("deep", testing::centred_box(0.6, 0.8, 0.3));
  const auto opposite = add("opposite", testing::centred_box(0.6, 0.18, 0.3));
  PlannerSettings settings;
  settings.fill_filled_slots = true;
  const PlacementPlanner filling(wall, terrain, settings);
  auto check = [&](std::size_t stone, const model::Transform& site_T_source,
                   const std::vector<physics::PlacedStone>& placed_stones) {
    return filling.check_pose(attributes_, stone, pose(stone, site_T_source), placed_stones);
  };
  const std::vector<physics::PlacedStone> wall_so_far = {placed(opposite, at(1.0, -0.40, 0.15))};
  EXPECT_EQ(check(deep, at(1.0, 0.095, 0.15), wall_so_far).verdict, "pass");
  // The opposite stone 1 m further along leaves the slot open: it fails again.
  const std::vector<physics::PlacedStone> elsewhere = {placed(opposite, at(2.0, -0.40, 0.15))};
  EXPECT_EQ(check(deep, at(1.0, 0.095, 0.15), elsewhere).verdict, "blocks_opposite_face");
}

TEST_F(PoseChecks, AStoneMoreThanHalfAboveTheWallsTopIsOutsideTheWall) {
  // The test wall is 2 m high. A block on a 1.9 m pier against the left face: its centre is
  // at 2.05 m, above the top; on a 1.8 m pier at 1.95 m, below it.
  const auto block = add("block", testing::centred_box(0.6, 0.45, 0.3));
  const auto pier = add("pier", testing::centred_box(0.6, 0.45, 1.9));
  const auto lower = add("lower", testing::centred_box(0.6, 0.45, 1.8));
  EXPECT_EQ(check(block, at(1.0, 0.265, 2.05), {placed(pier, at(1.0, 0.265, 0.95))}).verdict,
            "above_top");
  EXPECT_NE(check(block, at(1.0, 0.265, 1.95), {placed(lower, at(1.0, 0.265, 0.9))}).verdict,
            "above_top");
}

TEST_F(PoseChecks, ASlabStandingOnEdgeFailsTheRatio) {
  // 0.2 deep and 0.8 high: the centroid is 0.1 m from the rim point and 0.4 m above it.
  const auto slab = add("slab", testing::centred_box(0.6, 0.2, 0.8));
  EXPECT_EQ(check(slab, at(1.0, 0.39, 0.4)).verdict, "ratio");
}

TEST_F(PoseChecks, ABlockOutsideTheFaceFailsTheProtrusion) {
  const auto block = add("block", testing::centred_box(0.6, 0.45, 0.3));
  const auto result = check(block, at(1.0, 0.375, 0.15));  // 10 cm out of the left face
  EXPECT_EQ(result.verdict, "protrusion");
  EXPECT_NEAR(result.protrusion_m, 0.10, 0.01);
}

TEST_F(PoseChecks, ABlockSunkIntoTheGroundFailsThePenetration) {
  const auto block = add("block", testing::centred_box(0.6, 0.45, 0.3));
  const auto result = check(block, at(1.0, 0.265, 0.05));  // 10 cm into the ground
  EXPECT_EQ(result.verdict, "penetration");
  EXPECT_NEAR(result.penetration_m, 0.10, 0.02);
}

TEST_F(PoseChecks, ABlockOverhangingTheStoneBelowFailsTheSupport) {
  const auto lower = add("lower", testing::centred_box(0.6, 0.45, 0.3));
  const auto upper = add("upper", testing::centred_box(0.6, 0.45, 0.3));
  const std::vector<physics::PlacedStone> wall_so_far = {placed(lower, at(1.3, 0.265, 0.15))};
  // On the lower block (x 1.0-1.6) but centred at x = 1.75: only 0.15 m of it rests on the block.
  EXPECT_EQ(check(upper, at(1.75, 0.265, 0.45), wall_so_far).verdict, "support");
  // Centred on it, it passes.
  EXPECT_EQ(check(upper, at(1.3, 0.265, 0.45), wall_so_far).verdict, "pass");
}

TEST_F(PoseChecks, ATopSlopingAt50DegreesFailsTheTopNormal) {
  // A flat-bottomed block whose top rises into the wall (towards -y) at 50 degrees: its top
  // faces out of the wall and n_g . n = cos 50 < 0.7.
  auto mesh = testing::centred_box(0.6, 0.45, 0.2);
  for (auto& v : mesh.vertices)
    if (v.z() > 0.0) v.z() += std::tan(50.0 * M_PI / 180.0) * (0.225 - v.y());
  const auto wedge = add("wedge", mesh);
  const auto result = check(wedge, at(1.0, 0.265, 0.1));
  EXPECT_EQ(result.verdict, "top_normal");
}

// The joint rules' rig: a 0.6 x 0.45 x 0.3 m block on the ground at x 0.4-1.0 against the left
// face, and a candidate block of the same size; verdict(planner, x, y) checks the candidate
// centred at (x, y) on the ground with `planner`'s settings.
class JointChecks : public PoseChecks {
 protected:
  std::size_t neighbour = add("neighbour", testing::centred_box(0.6, 0.45, 0.3));
  std::size_t candidate = add("candidate", testing::centred_box(0.6, 0.45, 0.3));
  std::vector<physics::PlacedStone> wall_so_far = {placed(neighbour, at(0.7, 0.265, 0.15))};
  std::string verdict(const PlacementPlanner& with, double x, double y = 0.265) const {
    return with.check_pose(attributes_, candidate, pose(candidate, at(x, y, 0.15)), wall_so_far)
        .verdict;
  }
};

TEST_F(JointChecks, AJointTooNarrowForAnotherStoneFailsAndASnugOrWideOnePasses) {
  PlannerSettings settings;
  settings.min_joint_slot_m = 0.45;
  const PlacementPlanner joints{wall, terrain, settings};
  EXPECT_EQ(verdict(joints, 1.35), "pass");       // 5 cm joint: snug
  EXPECT_EQ(verdict(joints, 1.50), "joint_gap");  // 0.2 m: no stone fits there
  EXPECT_EQ(verdict(joints, 1.90), "pass");       // 0.6 m: room for another stone
  EXPECT_EQ(verdict(joints, 3.55), "joint_gap");  // 0.15 m short of the wall end
  // With the rule off (the default) the narrow joint passes.
  EXPECT_EQ(verdict(planner, 1.50), "pass");
}

TEST_F(JointChecks, TheSnugRuleWantsAFaceStoneClosedAgainstANeighbourOrTheWallEnd) {
  PlannerSettings settings;
  settings.snug_joint_max_m = 0.15;
  const PlacementPlanner snug{wall, terrain, settings};
  EXPECT_EQ(verdict(snug, 1.35), "pass");       // 5 cm to the neighbour
  EXPECT_EQ(verdict(snug, 1.90), "joint_gap");  // 0.6 m from it, 1.8 m from the wall end
  EXPECT_EQ(verdict(snug, 3.60), "pass");       // 10 cm from the wall end
  // On the other face nothing stands yet: only the wall end counts there.
  EXPECT_EQ(verdict(snug, 1.35, -0.265), "joint_gap");
  EXPECT_EQ(verdict(snug, 0.35, -0.265), "pass");
  // Off (the default), the open place passes.
  EXPECT_EQ(verdict(planner, 1.90), "pass");
}

TEST_F(PoseChecks, ScoringRanksASnugPlacementAboveABridgingOne) {
  const auto left = add("left", testing::centred_box(0.6, 0.45, 0.3));
  const auto right = add("right", testing::centred_box(0.6, 0.45, 0.3));
  const auto candidate = add("candidate", testing::centred_box(0.6, 0.45, 0.3));
  // Two blocks on the ground with a 0.4 m joint between them (x 0.4-1.0 and 1.4-2.0).
  const std::vector<physics::PlacedStone> wall_so_far = {placed(left, at(0.7, 0.265, 0.15)),
                                                         placed(right, at(1.7, 0.265, 0.15))};
  // Snug: on the ground right next to the right block. Bridging: across the joint, on top.
  const auto snug = check(candidate, at(2.31, 0.265, 0.15), wall_so_far);
  const auto bridging = check(candidate, at(1.2, 0.265, 0.45), wall_so_far);
  EXPECT_LT(snug.metrics.under_gap_m, bridging.metrics.under_gap_m);
  EXPECT_LT(snug.metrics.score, bridging.metrics.score);
}

TEST_F(PoseChecks, FaceCoverCountsTheTargetFaceAStoneCoversOnBothFaces) {
  PlannerSettings settings;
  settings.weight_face_cover = 1.0;
  const PlacementPlanner covering(wall, terrain, settings);
  auto cover_of = [&](std::size_t stone, const model::Transform& site_T_source) {
    return covering.check_pose(attributes_, stone, pose(stone, site_T_source), {}).metrics;
  };
  // A 0.6 x 0.45 x 0.3 block flush with the left face covers 0.6 x 0.3 of it.
  const auto block = add("block", testing::centred_box(0.6, 0.45, 0.3));
  const auto flush = cover_of(block, at(1.0, 0.265, 0.15));
  EXPECT_NEAR(flush.face_cover_m2, 0.18, 0.03);
  // Set back 15 cm (beyond the 10 cm the report counts as covered) it covers nothing.
  EXPECT_NEAR(cover_of(block, at(1.0, 0.115, 0.15)).face_cover_m2, 0.0, 1e-9);
  // A through stone covers both faces.
  const auto through = add("through", testing::centred_box(0.6, 0.95, 0.3));
  EXPECT_NEAR(cover_of(through, at(1.0, 0.0, 0.15)).face_cover_m2, 0.36, 0.05);
  // The score pays weight_face_cover per m^2; with the weight 0 the cover is not computed.
  const auto plain = check(block, at(1.0, 0.265, 0.15));
  EXPECT_EQ(plain.metrics.face_cover_m2, 0.0);
  EXPECT_NEAR(flush.score, plain.metrics.score - flush.face_cover_m2, 1e-9);
}

TEST_F(PoseChecks, PairDepthFavoursAFaceStoneHalfTheWallDeepOrFillingTheSlotBehindIt) {
  PlannerSettings settings;
  settings.weight_pair_depth = 1.0;
  const PlacementPlanner pairing(wall, terrain, settings);
  auto metrics_of = [&](std::size_t stone, const model::Transform& site_T_source) {
    return pairing.check_pose(attributes_, stone, pose(stone, site_T_source), {}).metrics;
  };
  // Against the left face of the 1 m wall, 1 cm inside it: 0.5 deep leaves the other face a
  // slot as deep; 0.7 deep leaves it 0.3, and pays the 0.2 m by which it is deeper than half.
  const auto half = add("half", testing::centred_box(0.6, 0.5, 0.3));
  const auto deep = add("deep", testing::centred_box(0.6, 0.7, 0.3));
  const auto at_half = metrics_of(half, at(1.0, 0.24, 0.15));
  const auto at_deep = metrics_of(deep, at(1.0, 0.14, 0.15));
  EXPECT_NEAR(at_half.pair_depth_mismatch_m, 0.01, 0.01);
  EXPECT_NEAR(at_deep.pair_depth_mismatch_m, 0.21, 0.01);
  // A through stone binds both faces and pays nothing.
  const auto through = add("through", testing::centred_box(0.6, 0.95, 0.3));
  EXPECT_NEAR(metrics_of(through, at(1.0, 0.0, 0.15)).pair_depth_mismatch_m, 0.0, 1e-9);
  // The score pays weight_pair_depth per metre; with the weight 0 the term is not computed.
  const auto plain = check(deep, at(1.0, 0.14, 0.15));
  EXPECT_EQ(plain.metrics.pair_depth_mismatch_m, 0.0);
  EXPECT_NEAR(at_deep.score, plain.metrics.score + at_deep.pair_depth_mismatch_m, 1e-9);
  // Where a stone of the right face already stands behind (0.5 deep, y -0.49 to +0.01, as high
  // as the stone), the left face stone should fill the 0.49 m it leaves: the half-deep one
  // fills it and pays about nothing, a 0.3 deep one leaves 0.19 m of it empty and pays that
  // (within the 2.5 cm steps of the room and the upper surface's grid).
  const auto right = add("right", testing::centred_box(0.6, 0.5, 0.3));
  const std::vector<physics::PlacedStone> behind = {placed(right, at(1.0, -0.24, 0.15))};
  auto closing = [&](std::size_t stone, const model::Transform& site_T_source) {
    return pairing.check_pose(attributes_, stone, pose(stone, site_T_source), behind).metrics;
  };
  const auto shallow = add("shallow", testing::centred_box(0.6, 0.3, 0.3));
  EXPECT_NEAR(closing(half, at(1.0, 0.24, 0.15)).pair_depth_mismatch_m, 0.0, 0.04);
  EXPECT_NEAR(closing(shallow, at(1.0, 0.34, 0.15)).pair_depth_mismatch_m, 0.19, 0.04);
}

}  // namespace
}  // namespace drystone::planner
