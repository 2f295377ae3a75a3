// Motion planning: splines within limits, OMPL statuses, pick-and-place on seeded scenes.
#include "grasp_test_helpers.hpp"

#include <gtest/gtest.h>

#include <iostream>
#include <thread>

namespace drystone::planner {
namespace {

using testing::machine;

SiteState empty_state() {
  SiteState state;
  state.terrain = testing::flat_terrain();
  return state;
}

TEST(JointSpline, TimeScalingStaysWithinEveryJointsVelocityAndAccelerationLimits) {
  const auto& limits = machine().joint_limits();
  std::mt19937_64 rng(9);
  const PlanningScene scene(machine(), empty_state());
  for (int trial = 0; trial < 20; ++trial) {
    std::vector<model::JointVector> pts;
    model::JointVector q = default_start_configuration(machine());
    pts.push_back(q);
    for (int k = 0; k < 6; ++k) {
      for (std::size_t i = 0; i < model::kJointCount; ++i)
        q[i] += std::uniform_real_distribution<double>(-0.2, 0.2)(rng) * limits[i].max_velocity;
      pts.push_back(q);
    }
    TrajectorySegment seg;
    seg.spline = JointSpline::fit(pts, limits);
    ASSERT_EQ(seg.spline.points.size(), pts.size());
    MotionSettings settings;
    settings.velocity_scale = settings.acceleration_scale = 1.0;
    Trajectory tr;
    std::vector<TrajectorySegment> out;
    std::string message;
    // make_segments verifies collisions too: the empty scene has none above the terrain.
    ArmQuery context;
    context.margin = 0.0;
    if (!make_segments(scene, pts, context, "test", settings, out, message))
      continue;  // limits may fail
    tr.segments = out;
    double t = 0.0;
    for (auto& s : tr.segments) {
      s.t0 = t;
      t += s.duration;
    }
    for (const auto& s : tr.samples(0.005)) {
      for (std::size_t i = 0; i < model::kJointCount; ++i) {
        EXPECT_LE(std::abs(s.qd[i]), limits[i].max_velocity * (1 + 1e-9));
        EXPECT_LE(std::abs(s.qdd[i]), limits[i].max_acceleration * (1 + 1e-9));
      }
    }
    // Passes through every waypoint (spline) and ends at rest on the last one.
    const auto end = tr.sample(tr.duration());
    for (std::size_t i = 0; i < model::kJointCount; ++i) {
      EXPECT_NEAR(end.q[i], pts.back()[i], 1e-9);
      EXPECT_NEAR(end.qd[i], 0.0, 1e-9);
    }
  }
}

TEST(MotionPlanner, StartOrGoalInCollisionGiveInvalidStatuses) {
  auto state = empty_state();
  const PlanningScene scene(machine(), state);
  const ArmKinematics kin(machine());
  const auto start = default_start_configuration(machine());
  // A goal with the grapple 1 m under the ground.
  model::Transform below = kin.forward(start);
  below.translation().z() = -1.0;
  const auto goal = kin.solve(below, start);
  ASSERT_TRUE(goal.has_value());
  MotionRequest req{start, *goal, {}, PlanningBudget::of_iterations(200), "test"};
  EXPECT_EQ(plan_joint_motion(scene, req).status, MotionStatus::kInvalidGoal);
  std::swap(req.start, req.goal);
  EXPECT_EQ(plan_joint_motion(scene, req).status, MotionStatus::kInvalidStart);
  model::JointVector outside = start;
  outside[model::index(model::JointId::kBoom)] = 3.0;
  req.start = outside;
  EXPECT_EQ(plan_joint_motion(scene, req).status, MotionStatus::kInvalidStart);
  req.start[0] = std::nan("");
  EXPECT_EQ(plan_joint_motion(scene, req).status, MotionStatus::kInvalidInput);
}

/// The machine behind a tall block: the slew from one side to the other must go over it.
SiteState blocked_state() {
  auto state = empty_state();
  SceneStone block;
  block.id = "block";
  block.mesh = testing::subdivided_box(1.0, 3.0, 4.5, 0);
  block.site_T_stone = model::Transform::Identity();
  block.site_T_stone.translation() = model::Vector3(0.0, 4.2, 2.25);
  state.stones.push_back(block);
  return state;
}

TEST(MotionPlanner, PlansAroundAnObstacleAndTheTrajectoryIsDenselyCollisionFree) {
  const PlanningScene scene(machine(), blocked_state());
  const ArmKinematics kin(machine());
  const auto start = default_start_configuration(machine());
  model::JointVector goal = start;
  goal[model::index(model::JointId::kCabinSlew)] = M_PI;  // swing to the back, past the block
  MotionRequest req{start, goal, {}, PlanningBudget::of_iterations(5000), "swing"};
  req.context.margin = scene.settings().margin_m;
  const auto result = plan_joint_motion(scene, req);
  ASSERT_EQ(result.status, MotionStatus::kExact) << result.message;
  Trajectory tr;
  tr.segments = result.segments;
  double t = 0.0;
  for (auto& s : tr.segments) {
    s.t0 = t;
    t += s.duration;
  }
  EXPECT_GT(testing::expect_trajectory_valid(scene, tr), 100u);
  // Deterministic for a seed and an iteration budget.
  const auto again = plan_joint_motion(scene, req);
  ASSERT_EQ(again.segments.size(), result.segments.size());
  for (std::size_t k = 0; k < again.segments.size(); ++k)
    EXPECT_EQ(again.segments[k].spline.points, result.segments[k].spline.points);
}

TEST(MotionPlanner, AnIterationBudgetTooSmallTimesOut) {
  const PlanningScene scene(machine(), blocked_state());
  const auto start = default_start_configuration(machine());
  model::JointVector goal = start;
  goal[model::index(model::JointId::kCabinSlew)] = M_PI;
  MotionRequest req{start, goal, {}, PlanningBudget::of_iterations(1), "swing"};
  req.context.margin = scene.settings().margin_m;
  const auto status = plan_joint_motion(scene, req).status;
  EXPECT_TRUE(status == MotionStatus::kTimeout || status == MotionStatus::kApproximate)
      << to_string(status);
}

TEST(PickAndPlace, SeededScenesGiveDenselyCollisionFreeTrajectoriesWithinLimits) {
  const ArmKinematics kin(machine());
  int exact = 0;
  int opened_wider = 0;
  for (std::uint64_t seed = 1; seed <= 6; ++seed) {
    const auto rs = testing::random_scene(seed);
    const PlanningScene scene(machine(), rs.state);
    PickAndPlaceRequest req{rs.target, rs.site_T_place, default_start_configuration(machine()),
                            PlanningBudget::of_iterations(5000), std::nullopt};
    const auto result = plan_pick_and_place(scene, kin, req);
    if (result.status != MotionStatus::kExact) {
      std::cout << "seed " << seed << ": " << result.message << "\n";
      EXPECT_EQ(result.grasps.status, GraspStatus::kFlipRequired)
          << "seed " << seed << ": " << result.message;
      continue;
    }
    ++exact;
    SCOPED_TRACE("seed " + std::to_string(seed));
    testing::expect_trajectory_valid(scene, result.trajectory);
    // The sequence and its ends: starts at the start, stone at the place pose at set-down's end.
    const auto first = result.trajectory.sample(0.0);
    for (std::size_t i = 0; i < model::kJointCount; ++i)
      EXPECT_NEAR(first.q[i], req.start[i], 1e-9);
    for (const auto& s : result.trajectory.segments)
      if (s.name == "set_down") {
        const auto end = result.trajectory.sample(s.t0 + s.duration);
        const auto& g = result.grasps.grasps[*result.grasp];
        const auto site_T_stone =
            rs.state.site_T_base * machine().base_T_grapple(end.q) * g.stone_T_grapple.inverse();
        EXPECT_LT((site_T_stone.translation() - rs.site_T_place.translation()).norm(), 2e-3);
      }
    // The release opens at least as wide as the pick, wider where the place pose leaves room,
    // and the retreat is checked (above) with the jaws that wide.
    for (const auto& s : result.trajectory.segments)
      if (s.name == "open_jaws") {
        const auto& g = result.grasps.grasps[*result.grasp];
        EXPECT_GE(s.opening1, g.open_width - 1e-9);
        EXPECT_LE(s.opening1, machine().grapple().max_opening + 1e-9);
        EXPECT_DOUBLE_EQ(s.context.opening, s.opening1);
        if (s.opening1 > g.open_width + 0.01) ++opened_wider;
      }
  }
  EXPECT_GE(exact, 5);
  EXPECT_GE(opened_wider, 1);
}

/// A seeded scene plus a post of `half_width_m` (across the jaws) standing between the jaws of
/// the arm at its start, at the jaws' mid-depth.
SiteState with_post_between_the_jaws(SiteState state, double half_width_m) {
  const auto start = default_start_configuration(machine());
  const auto jaws = machine().jaws(0.0);
  double z_low = 1e9, z_high = -1e9;
  for (const auto& v : jaws.left.vertices) {
    z_low = std::min(z_low, v.z());
    z_high = std::max(z_high, v.z());
  }
  SceneStone post;
  post.id = "post";
  post.mesh = testing::subdivided_box(0.2, 2.0 * half_width_m, 0.5 * (z_high - z_low), 0);
  model::Transform grapple_T_post = model::Transform::Identity();
  grapple_T_post.translation() = model::Vector3(0.0, 0.0, 0.5 * (z_low + z_high));
  post.site_T_stone = state.site_T_base * machine().base_T_grapple(start) * grapple_T_post;
  state.stones.push_back(post);
  return state;
}

TEST(PickAndPlace, TheStartIsCheckedWithTheJawsAsMeasuredAndEveryOpeningToTheApproach) {
  const ArmKinematics kin(machine());
  const auto rs = testing::random_scene(1);
  const auto start = default_start_configuration(machine());
  // A thin post between the open jaws: the start is refused as if the jaws were closed (an
  // unknown opening), and planned from where the jaws measure 1 m apart.
  {
    const PlanningScene scene(machine(), with_post_between_the_jaws(rs.state, 0.1));
    PickAndPlaceRequest req{rs.target, rs.site_T_place, start, PlanningBudget::of_iterations(5000),
                            std::nullopt};
    EXPECT_EQ(plan_pick_and_place(scene, kin, req).status, MotionStatus::kInvalidStart);
    req.start_opening_m = 1.0;
    const auto result = plan_pick_and_place(scene, kin, req);
    ASSERT_EQ(result.status, MotionStatus::kExact) << result.message;
    ASSERT_TRUE(result.grasp.has_value());
    const double approach_opening = result.grasps.grasps[*result.grasp].open_width;
    ASSERT_LT(approach_opening, 0.85) << "the scene's grasp no longer closes in from 1 m";
  }
  // A post that just fits between the jaws 1 m apart: closing them to the approach opening
  // would press them into it, so no grasp is planned from there.
  const PlanningScene scene(machine(), with_post_between_the_jaws(rs.state, 0.46));
  PickAndPlaceRequest req{rs.target, rs.site_T_place, start, PlanningBudget::of_iterations(5000),
                          1.0};
  const auto result = plan_pick_and_place(scene, kin, req);
  EXPECT_NE(result.status, MotionStatus::kExact);
  EXPECT_NE(result.status, MotionStatus::kInvalidStart) << result.message;
  EXPECT_NE(result.message.find("at the start"), std::string::npos) << result.message;
}

// MotionSettings::transit_margin_m: the empty grapple's transit keeps the wider berth where it
// can, and is planned with the scene's margin where its start lies within the wider one.
TEST(PickAndPlace, TheTransitKeepsTheWiderMarginWhereItCanAndTheScenesWhereItStartsWithinIt) {
  const ArmKinematics kin(machine());
  MotionSettings wide;
  wide.transit_margin_m = 0.10;
  const auto transit_margins = [](const PickAndPlaceResult& r) {
    std::vector<double> margins;
    for (const auto& seg : r.trajectory.segments)
      if (seg.name == "transit") margins.push_back(seg.context.margin);
    return margins;
  };
  int kept = 0;
  for (std::uint64_t seed = 1; seed <= 6; ++seed) {
    SCOPED_TRACE("seed " + std::to_string(seed));
    const auto rs = testing::random_scene(seed);
    const PlanningScene scene(machine(), rs.state);
    const PickAndPlaceRequest req{rs.target, rs.site_T_place,
                                  default_start_configuration(machine()),
                                  PlanningBudget::of_iterations(5000), std::nullopt};
    const auto result = plan_pick_and_place(scene, kin, req, {}, wide);
    if (result.status != MotionStatus::kExact) continue;
    const auto margins = transit_margins(result);
    ASSERT_FALSE(margins.empty());
    if (margins.front() < wide.transit_margin_m) continue;
    ++kept;
    // Every sample of the transit clears the scene by the wider margin.
    for (const auto& seg : result.trajectory.segments)
      if (seg.name == "transit") {
        std::string what;
        EXPECT_FALSE(first_invalid_time(scene, seg, 0.01, wide.transit_margin_m, &what)) << what;
      }
    // The default plans the same scene with the scene's margin.
    const auto plain = plan_pick_and_place(scene, kin, req);
    ASSERT_EQ(plain.status, MotionStatus::kExact) << plain.message;
    EXPECT_DOUBLE_EQ(transit_margins(plain).front(), scene.settings().margin_m);
  }
  EXPECT_GE(kept, 4);

  // A wall 5 cm beside the jaws of the arm at its start (along the jaw plates, beyond them at
  // any opening): within the wider margin, outside the scene's. The start is not refused, and
  // the transit falls back to the scene's margin.
  const auto rs = testing::random_scene(1);
  const auto start = default_start_configuration(machine());
  const model::Transform site_T_grapple = rs.state.site_T_base * machine().base_T_grapple(start);
  const model::Vector3 along = site_T_grapple.linear().col(0);
  double outer = -1e9, z_low = 1e9, z_high = -1e9;
  for (const double opening : {0.0, machine().grapple().max_opening})
    for (const auto& solid : machine().posed_collisions(start, opening))
      if (solid.link == model::MachineLink::kJawLeft || solid.link == model::MachineLink::kJawRight)
        for (const auto& v : solid.polytope.vertices) {
          const model::Vector3 p = rs.state.site_T_base * v;
          outer = std::max(outer, (p - site_T_grapple.translation()).dot(along));
          z_low = std::min(z_low, p.z());
          z_high = std::max(z_high, p.z());
        }
  SiteState state = rs.state;
  SceneStone block;
  block.id = "block";
  block.mesh = testing::subdivided_box(0.2, 1.6, 0.3, 0);  // across both jaws at any opening
  block.site_T_stone = model::Transform::Identity();
  block.site_T_stone.linear() = site_T_grapple.linear();  // faces along the grapple's axes
  block.site_T_stone.translation() = site_T_grapple.translation() + (outer + 0.05 + 0.1) * along;
  block.site_T_stone.translation().z() = 0.5 * (z_low + z_high);
  state.stones.push_back(block);
  const PlanningScene scene(machine(), state);
  ArmQuery at_start;
  at_start.q = start;
  at_start.margin = wide.transit_margin_m;
  ASSERT_TRUE(scene.check(at_start).collision) << "the wall is not within the wider margin";
  at_start.margin = scene.settings().margin_m;
  ASSERT_FALSE(scene.check(at_start).collision) << scene.check(at_start).what;
  const PickAndPlaceRequest req{rs.target, rs.site_T_place, start,
                                PlanningBudget::of_iterations(5000), std::nullopt};
  const auto result = plan_pick_and_place(scene, kin, req, {}, wide);
  ASSERT_EQ(result.status, MotionStatus::kExact) << result.message;
  EXPECT_DOUBLE_EQ(transit_margins(result).front(), scene.settings().margin_m);
  testing::expect_trajectory_valid(scene, result.trajectory);
}

TEST(PickAndPlace, ATooWideStoneIsInfeasibleWithAClearGraspStatus) {
  auto state = empty_state();
  SceneStone big;
  big.id = "big";
  big.mesh = testing::subdivided_box(2.0, 1.9, 1.8, 3);
  big.density_kg_m3 = 400.0;
  big.site_T_stone =
      testing::set_down(big.mesh, testing::yaw_rotation(0.0), -2.0, 5.0, state.terrain, {});
  state.stones.push_back(big);
  const PlanningScene scene(machine(), state);
  const ArmKinematics kin(machine());
  const auto place =
      testing::set_down(big.mesh, testing::yaw_rotation(0.0), 5.0, 0.0, state.terrain, {});
  const auto result = plan_pick_and_place(scene, kin,
                                          {"big", place, default_start_configuration(machine()),
                                           PlanningBudget::of_iterations(100), std::nullopt});
  EXPECT_EQ(result.status, MotionStatus::kInfeasible);
  EXPECT_EQ(result.grasps.status, GraspStatus::kTooWide);
}

}  // namespace
}  // namespace drystone::planner

namespace drystone::planner {
namespace {

TEST(PickAndPlace, ConcurrentCallsOnOneSceneGiveTheSerialResults) {
  const auto rs = testing::random_scene(3);
  const PlanningScene scene(testing::machine(), rs.state);
  const ArmKinematics kin(testing::machine());
  const PickAndPlaceRequest req{rs.target, rs.site_T_place,
                                default_start_configuration(testing::machine()),
                                PlanningBudget::of_iterations(5000), std::nullopt};
  const auto serial = plan_pick_and_place(scene, kin, req);
  ASSERT_EQ(serial.status, MotionStatus::kExact) << serial.message;
  std::vector<PickAndPlaceResult> results(2);
  std::vector<std::thread> threads;
  for (auto& r : results)
    threads.emplace_back([&scene, &kin, &req, &r] { r = plan_pick_and_place(scene, kin, req); });
  for (auto& t : threads) t.join();
  for (const auto& r : results) {
    ASSERT_EQ(r.status, MotionStatus::kExact);
    ASSERT_EQ(r.trajectory.segments.size(), serial.trajectory.segments.size());
    for (std::size_t k = 0; k < r.trajectory.segments.size(); ++k)
      EXPECT_EQ(r.trajectory.segments[k].spline.points,
                serial.trajectory.segments[k].spline.points);
  }
}

}  // namespace
}  // namespace drystone::planner
