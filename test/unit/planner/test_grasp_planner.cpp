// Grasp planning: hypotheses, cloud collisions, force closure, reach, flip advice.
#include "grasp_test_helpers.hpp"

#include <gtest/gtest.h>

namespace drystone::planner {
namespace {

using testing::machine;

/// Box stones of a light material (400 kg/m^3) so that size, not weight, is what is tested.
SceneStone box_stone(const std::string& id, double a, double b, double c) {
  SceneStone s;
  s.id = id;
  s.density_kg_m3 = 400.0;
  s.mesh = testing::subdivided_box(a, b, c, 4);
  return s;
}

/// A box stone lying on the ground at (x, y), and its place pose in front of the machine.
SiteState one_stone_state(SceneStone stone, const model::Matrix3& pick_rotation, double x,
                          double y) {
  SiteState state;
  state.terrain = testing::flat_terrain();
  stone.site_T_stone = testing::set_down(stone.mesh, pick_rotation, x, y, state.terrain, {});
  state.stones.push_back(std::move(stone));
  return state;
}

model::Transform place_on_ground(const SiteState& state, const model::Matrix3& rotation, double x,
                                 double y) {
  return testing::set_down(state.stones[0].mesh, rotation, x, y, state.terrain, {});
}

TEST(GraspPlanner, RanksGraspsThatWorkAtPickAndPlace) {
  auto state =
      one_stone_state(box_stone("s", 1.0, 0.7, 0.5), testing::yaw_rotation(0.3), -2.0, 5.0);
  const auto place = place_on_ground(state, testing::yaw_rotation(M_PI / 2), 5.0, 0.0);
  const PlanningScene scene(machine(), state);
  const ArmKinematics kin(machine());
  GraspRequest req{"s", place, default_start_configuration(machine()), true};
  const auto result = plan_grasps(scene, kin, req);
  ASSERT_EQ(result.status, GraspStatus::kOk) << result.message;
  ASSERT_FALSE(result.grasps.empty());
  for (std::size_t k = 1; k < result.grasps.size(); ++k)
    EXPECT_GE(result.grasps[k - 1].score, result.grasps[k].score);
  for (const auto& g : result.grasps) {
    EXPECT_LE(g.open_width, machine().grapple().max_opening);
    EXPECT_GT(g.contact_width, 0.45);  // the thinnest side is 0.5 m
    EXPECT_LE(g.friction_angle_used_rad, std::atan(0.5) + 1e-9);
    const auto pick_pose =
        state.site_T_base.inverse() * state.stones[0].site_T_stone * g.stone_T_grapple;
    const auto fk = machine().base_T_grapple(g.q_pick);
    EXPECT_LT((fk.translation() - pick_pose.translation()).norm(), 1e-3);
    EXPECT_LT(model::rotation_angle_between(fk, pick_pose), 1e-3);
    const auto place_pose = state.site_T_base.inverse() * place * g.stone_T_grapple;
    EXPECT_LT((machine().base_T_grapple(g.q_place).translation() - place_pose.translation()).norm(),
              1e-3);
  }
  // The best grasp approaches from above and holds the stone across a short side.
  const auto& best = result.grasps.front();
  EXPECT_GT(best.align, 0.8);
}

TEST(GraspPlanner, AGraspIntersectingACloudPointIsRejected) {
  auto state =
      one_stone_state(box_stone("s", 1.0, 0.7, 0.5), testing::yaw_rotation(0.3), -2.0, 5.0);
  const auto place = place_on_ground(state, testing::yaw_rotation(M_PI / 2), 5.0, 0.0);
  const ArmKinematics kin(machine());
  GraspRequest req{"s", place, default_start_configuration(machine()), true};
  Grasp best;
  {
    const PlanningScene scene(machine(), state);
    const auto result = plan_grasps(scene, kin, req);
    ASSERT_EQ(result.status, GraspStatus::kOk);
    best = result.grasps.front();
  }
  // A map point inside the left jaw of the best grasp at the pick pose.
  const auto site_T_grapple = state.stones[0].site_T_stone * best.stone_T_grapple;
  const model::Vector3 in_jaw =
      site_T_grapple * model::Vector3(0.0, 0.5 * best.open_width + 0.06, -0.1);
  state.map_cloud.push_back(in_jaw);
  const PlanningScene scene(machine(), state);
  const auto shapes = grapple_shapes(machine(), best.open_width);
  std::vector<model::Transform> poses(shapes.size(), site_T_grapple);
  EXPECT_TRUE(scene.cloud_hits(shapes, poses, 0.0, std::nullopt, std::nullopt));
  const auto result = plan_grasps(scene, kin, req);
  EXPECT_GT(result.rejections.at("collision_pick"), 0u);
  for (const auto& g : result.grasps)
    EXPECT_FALSE(g.stone_T_grapple.isApprox(best.stone_T_grapple, 1e-9))
        << "the blocked grasp was kept";
}

TEST(GraspPlanner, AStoneTooWideForTheGrappleGivesNoGrasp) {
  auto state =
      one_stone_state(box_stone("big", 2.0, 1.9, 1.8), testing::yaw_rotation(0.0), -2.0, 5.0);
  const auto place = place_on_ground(state, testing::yaw_rotation(0.0), 5.0, 0.0);
  const PlanningScene scene(machine(), state);
  const ArmKinematics kin(machine());
  const auto result =
      plan_grasps(scene, kin, {"big", place, default_start_configuration(machine()), true});
  EXPECT_EQ(result.status, GraspStatus::kTooWide) << result.message;
  EXPECT_TRUE(result.grasps.empty());
  EXPECT_GT(result.rejections.at("too_wide"), 0u);
}

TEST(GraspPlanner, AStoneLyingOnItsOnlyGraspableFacesNeedsAFlipAndTheFlipResolvesIt) {
  // A slab 1.9 x 1.7 x 0.5 m: only its 0.5 m thickness fits between the jaws. Lying flat, those
  // faces are top and bottom (the jaws would have to close vertically); in the wall it stands on
  // edge, where the grapple takes it from above.
  auto state =
      one_stone_state(box_stone("slab", 1.9, 1.7, 0.5), testing::yaw_rotation(0.4), -1.0, 5.5);
  const model::Matrix3 on_edge =
      testing::yaw_rotation(M_PI / 2) *
      Eigen::AngleAxisd(M_PI / 2, model::Vector3::UnitX()).toRotationMatrix();
  const auto place = place_on_ground(state, on_edge, 5.5, 0.0);
  const ArmKinematics kin(machine());
  const auto seed = default_start_configuration(machine());
  FlipAdvice flip;
  {
    const PlanningScene scene(machine(), state);
    const auto result = plan_grasps(scene, kin, {"slab", place, seed, true});
    ASSERT_EQ(result.status, GraspStatus::kFlipRequired) << result.message;
    ASSERT_TRUE(result.flip.has_value());
    flip = *result.flip;
    // The face to put down is a side face (+-x or +-y), never the big faces it lies on.
    EXPECT_LT(std::abs(flip.face_down_stone.z()), 1e-9);
    const auto without = plan_grasps(scene, kin, {"slab", place, seed, false});
    EXPECT_EQ(without.status, GraspStatus::kUnreachable);
  }
  // Flip it on the ground as advised and plan again.
  state.stones[0].site_T_stone = flip.site_T_resting;
  const model::Vector3 down = flip.site_T_resting.linear() * flip.face_down_stone;
  EXPECT_LT(down.z(), -0.999);
  const PlanningScene scene(machine(), state);
  const auto after = plan_grasps(scene, kin, {"slab", place, seed, true});
  EXPECT_EQ(after.status, GraspStatus::kOk) << after.message;
}

TEST(SettleOnFlatGround, ABoxStaysOnEveryFaceItIsLaidOn) {
  const auto hull = physics::make_box_hull(model::Vector3(0.5, 0.3, 0.2));
  for (int i = 0; i < 6; ++i) {
    model::Vector3 d = model::Vector3::Zero();
    d[i / 2] = (i % 2 == 0) ? 1.0 : -1.0;
    const auto rest = settle_on_flat_ground(hull, model::Vector3::Zero(), d);
    EXPECT_GT(rest.normal.dot(d), 1.0 - 1e-9) << i;
    EXPECT_EQ(rest.tips, 0u);
    EXPECT_NEAR(rest.com_height_m, std::abs(model::Vector3(0.5, 0.3, 0.2).dot(d)), 1e-9);
    EXPECT_GT(rest.stability_margin_m, 0.19);
  }
  // Laid tilted (down 20 deg off -z), it lands on the bottom face all the same.
  const auto tilted = settle_on_flat_ground(hull, model::Vector3::Zero(),
                                            model::Vector3(std::sin(0.35), 0.0, -std::cos(0.35)));
  EXPECT_GT(-tilted.normal.z(), 1.0 - 1e-9);
}

TEST(SettleOnFlatGround, ALeaningBlockStoodOnItsSmallEndTipsOntoItsSlantedSide) {
  // Narrated: a 0.2 m square column leaning 45 deg (its top 1 m over in x) stood on its end: its
  // centre of mass (0.6, 0.1, 0.5) is 0.4 m beyond the end's edge, so it tips over that edge onto
  // the slanted side x - z = 0.2, whose outward normal is (1, 0, -1) / sqrt 2, and stays there.
  const std::vector<model::Vector3> corners{{0, 0, 0},   {0.2, 0, 0}, {0.2, 0.2, 0}, {0, 0.2, 0},
                                            {1.0, 0, 1}, {1.2, 0, 1}, {1.2, 0.2, 1}, {1.0, 0.2, 1}};
  const auto hull = physics::compute_convex_hull(corners);
  const model::Vector3 com(0.6, 0.1, 0.5);
  const auto rest = settle_on_flat_ground(hull, com, -model::Vector3::UnitZ());
  EXPECT_EQ(rest.tips, 1u);
  EXPECT_NEAR(rest.normal.x(), std::sqrt(0.5), 1e-9);
  EXPECT_NEAR(rest.normal.z(), -std::sqrt(0.5), 1e-9);
  EXPECT_NEAR(rest.com_height_m, 0.1 * std::sqrt(0.5), 1e-9);
  EXPECT_GE(rest.stability_margin_m, 0.0);
}

TEST(GraspPlanner, BadRequestsGiveClearStatuses) {
  auto state =
      one_stone_state(box_stone("s", 1.0, 0.7, 0.5), testing::yaw_rotation(0.0), -2.0, 5.0);
  const PlanningScene scene(machine(), state);
  const ArmKinematics kin(machine());
  const auto seed = default_start_configuration(machine());
  EXPECT_EQ(plan_grasps(scene, kin, {"nope", model::Transform::Identity(), seed, true}).status,
            GraspStatus::kInvalidInput);
  model::Transform nan = model::Transform::Identity();
  nan.translation().x() = std::nan("");
  EXPECT_EQ(plan_grasps(scene, kin, {"s", nan, seed, true}).status, GraspStatus::kInvalidInput);
  // Far outside the workspace: unreachable.
  const auto far = place_on_ground(state, testing::yaw_rotation(0.0), 12.5, 0.0);
  EXPECT_EQ(plan_grasps(scene, kin, {"s", far, seed, true}).status, GraspStatus::kUnreachable);
}

TEST(PlanningScene, RejectsBadStones) {
  SiteState state;
  state.terrain = testing::flat_terrain();
  state.stones.push_back(box_stone("a", 1, 1, 1));
  state.stones.push_back(box_stone("a", 1, 1, 1));
  EXPECT_THROW(PlanningScene(machine(), state), InputError);
  state.stones.pop_back();
  state.stones.front().mesh.faces.clear();
  EXPECT_THROW(PlanningScene(machine(), state), InputError);
}

TEST(PlanningScene, ANegativeCarriedToleranceIsAClearanceFromTheOtherStones) {
  // A carried 1 m box 2.5 m out beyond the grapple (no arm link near it, the machine raised
  // clear of the ground), another box 2 cm
  // beside it: touching nothing, it passes with no tolerance and with a 1 cm clearance, and is
  // refused with a 3 cm one.
  SiteState state;
  state.terrain = testing::flat_terrain();
  state.site_T_base.translation().z() = 6.0;  // the machine high above the ground: no link on it
  ArmQuery q;
  q.carried = 0;
  for (std::size_t j = 0; j < model::kJointCount; ++j) {  // mid-range: within every limit
    const auto& l = machine().joint_limits()[j];
    q.q[j] = l.continuous ? 0.0 : 0.5 * (l.lower + l.upper);
  }
  const model::Transform site_T_grapple = state.site_T_base * machine().base_T_grapple(q.q);
  model::Vector3 out = site_T_grapple.translation();
  out.z() = 0.0;
  out.normalize();
  model::Transform carried = model::Transform::Identity();
  carried.translation() = site_T_grapple.translation() + 2.5 * out;
  carried.translation().z() = site_T_grapple.translation().z();
  q.grapple_T_carried = site_T_grapple.inverse(Eigen::Isometry) * carried;
  state.stones.push_back(box_stone("carried", 1, 1, 1));
  state.stones.push_back(box_stone("wall", 1, 1, 1));
  state.stones[0].site_T_stone = carried;
  state.stones[1].site_T_stone = carried;
  state.stones[1].site_T_stone.translation() += 1.02 * out;
  for (const double tolerance : {0.0, -0.01, -0.03}) {
    SceneSettings settings;
    settings.carried_contact_tolerance_m = tolerance;
    const PlanningScene scene(machine(), state, settings);
    const auto r = scene.check(q);
    EXPECT_EQ(r.collision, tolerance < -0.02) << tolerance << ": " << r.what;
    if (r.collision) {
      EXPECT_NE(r.what.find("carried stone carried within 3 cm"), std::string::npos) << r.what;
      // What it met, as data: the other stone (not the carried one).
      EXPECT_EQ(r.obstacle, Obstacle::kStone);
      EXPECT_EQ(r.stone_id, "wall");
    } else {
      EXPECT_EQ(r.obstacle, Obstacle::kNone);
      EXPECT_TRUE(r.stone_id.empty());
    }
  }
  // A joint past its limit is reported as such, with no stone.
  const PlanningScene scene(machine(), state);
  ArmQuery beyond = q;
  beyond.q[1] = machine().joint_limits()[1].upper + 0.1;
  const auto r = scene.check(beyond);
  EXPECT_TRUE(r.collision);
  EXPECT_EQ(r.obstacle, Obstacle::kJointLimits) << r.what;
  EXPECT_TRUE(r.stone_id.empty());
}

TEST(PlanningScene, ConvexQueriesAgreeWithBoxes) {
  const auto box =
      ConvexShape::from_points(testing::subdivided_box(1.0, 1.0, 1.0, 0).vertices, true);
  EXPECT_EQ(box.planes.size(), 6u);
  model::Transform a = model::Transform::Identity(), b = model::Transform::Identity();
  b.translation().x() = 1.05;
  EXPECT_FALSE(convex_intersect(box, a, box, b));
  EXPECT_TRUE(convex_intersect(box, a, box, b, 0.06));
  b.translation().x() = 0.9;
  EXPECT_TRUE(convex_intersect(box, a, box, b));
  EXPECT_NEAR(convex_penetration(box, a, box, b), 0.1, 1e-3);
  EXPECT_TRUE(convex_contains(box, a, model::Vector3(0.49, 0.0, 0.0)));
  EXPECT_FALSE(convex_contains(box, a, model::Vector3(0.51, 0.0, 0.0)));
  EXPECT_TRUE(convex_contains(box, a, model::Vector3(0.51, 0.0, 0.0), 0.02));
}

}  // namespace
}  // namespace drystone::planner
