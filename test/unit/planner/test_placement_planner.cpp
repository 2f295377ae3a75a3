#include "drystone/planner/placement_planner.hpp"

#include "drystone/model/stone_generator.hpp"
#include "planner_test_helpers.hpp"

#include <gtest/gtest.h>

namespace drystone::planner {
namespace {

using model::Vector3;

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
  model::StoneGeneratorSettings generator;
  generator.count = 4;
  generator.mass_min_kg = 300;
  generator.mass_max_kg = 500;
  const auto stones = model::generate_stones(generator);
  std::vector<StoneAttributes> attributes;
  for (const auto& s : stones) attributes.push_back(compute_stone_attributes(s));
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

}  // namespace
}  // namespace drystone::planner
