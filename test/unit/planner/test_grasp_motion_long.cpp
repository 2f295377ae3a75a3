// Slow runs of the grasp and motion planners (label `long`): 100 seeded pick-and-place scenes
// checked densely, and the paper-wall site's 40 placements with the flip fallback.
#include "grasp_test_helpers.hpp"

#include <gtest/gtest.h>

#include <iostream>

namespace drystone::planner {
namespace {

using testing::machine;

TEST(PickAndPlaceLong,
     EveryTrajectoryOfOneHundredSeededScenesIsDenselyCollisionFreeAndWithinLimits) {
  const ArmKinematics kin(machine());
  int exact = 0, flip = 0, other = 0;
  std::size_t checks = 0;
  for (std::uint64_t seed = 1; seed <= 100; ++seed) {
    const auto rs = testing::random_scene(seed);
    const PlanningScene scene(machine(), rs.state);
    MotionSettings settings;
    settings.seed = std::uint32_t(seed);
    const auto result =
        plan_pick_and_place(scene, kin,
                            {rs.target, rs.site_T_place, default_start_configuration(machine()),
                             PlanningBudget::of_iterations(20000), std::nullopt},
                            {}, settings);
    if (result.status == MotionStatus::kExact) {
      ++exact;
      SCOPED_TRACE("seed " + std::to_string(seed));
      checks += testing::expect_trajectory_valid(scene, result.trajectory);
    } else if (result.grasps.status == GraspStatus::kFlipRequired) {
      ++flip;
    } else {
      ++other;
      std::cout << "seed " << seed << ": " << to_string(result.status) << ": " << result.message
                << "\n";
    }
  }
  std::cout << "100 scenes: " << exact << " exact, " << flip << " flip_required, " << other
            << " other; " << checks << " dense checks\n";
  RecordProperty("exact", exact);
  EXPECT_GE(exact, 90);
  EXPECT_LE(other, 5);
}

TEST(PickAndPlaceLong, PaperWallFortyPlacementsSucceedOrNeedAFlipThatResolvesThem) {
  const auto job = testing::paper_wall_job(std::filesystem::path(DRYSTONE_SOURCE_DIR) /
                                           "config/sites/paper-wall.yaml");
  ASSERT_EQ(job.order.size(), 40u);
  const ArmKinematics kin(machine());
  std::size_t exact = 0, flipped_ok = 0;
  for (std::size_t k = 0; k < job.order.size(); ++k) {
    const std::size_t i = job.order[k];
    const auto& id = job.stones[i].id;
    auto state = job.state_before(k);
    const PlanningScene scene(machine(), state);
    const PickAndPlaceRequest request{id, job.place[i], testing::PaperWallJob::start(),
                                      PlanningBudget::of_iterations(20000), std::nullopt};
    const auto result = plan_pick_and_place(scene, kin, request);
    if (result.status == MotionStatus::kExact) {
      ++exact;
      SCOPED_TRACE("placement " + std::to_string(k) + " " + id);
      testing::expect_trajectory_valid(scene, result.trajectory);
      continue;
    }
    std::cout << "placement " << k << " " << id << ": " << result.message << "\n";
    ASSERT_EQ(result.grasps.status, GraspStatus::kFlipRequired) << id << ": " << result.message;
    // Flip it on the ground as advised, then plan again.
    state.stones[i].site_T_stone = result.grasps.flip->site_T_resting;
    const PlanningScene flipped(machine(), state);
    const auto again = plan_pick_and_place(flipped, kin, request);
    ASSERT_EQ(again.status, MotionStatus::kExact) << id << " after the flip: " << again.message;
    testing::expect_trajectory_valid(flipped, again.trajectory);
    ++flipped_ok;
  }
  std::cout << "paper wall: " << exact << " of 40 placements planned directly, " << flipped_ok
            << " after a flip; wall top " << job.wall_top_m << " m\n";
  RecordProperty("exact", int(exact));
  EXPECT_GE(exact, 38u);  // >= 95 %
}

}  // namespace
}  // namespace drystone::planner
