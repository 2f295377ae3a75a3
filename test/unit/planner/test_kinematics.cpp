// Inverse kinematics of the HEAP arm: round trips through forward kinematics.
#include "grasp_test_helpers.hpp"

#include <gtest/gtest.h>

namespace drystone::planner {
namespace {

using testing::machine;

model::JointVector random_configuration(std::mt19937_64& rng) {
  model::JointVector q{};
  const auto& limits = machine().joint_limits();
  for (std::size_t i = 0; i < model::kJointCount; ++i) {
    const auto& l = limits[i];
    const double lo = l.continuous ? -M_PI : l.lower, hi = l.continuous ? M_PI : l.upper;
    q[i] = std::uniform_real_distribution<double>(lo, hi)(rng);
  }
  return q;
}

TEST(ArmKinematics, ClosedFormForwardKinematicsMatchesTheUrdf) {
  const ArmKinematics kin(machine());
  std::mt19937_64 rng(3);
  for (int i = 0; i < 200; ++i) {
    const auto q = random_configuration(rng);
    const auto a = kin.forward(q), b = machine().base_T_grapple(q);
    EXPECT_LT((a.translation() - b.translation()).norm(), 1e-9);
    EXPECT_LT(model::rotation_angle_between(a, b), 1e-9);
  }
}

TEST(ArmKinematics, RoundTripOverRandomReachablePosesWithinOneMillimetreAndATenthDegree) {
  const ArmKinematics kin(machine());
  const auto seed = default_start_configuration(machine());
  std::mt19937_64 rng(42);
  int solved = 0, total = 0;
  double worst_position = 0.0, worst_angle = 0.0;
  for (int i = 0; i < 1000; ++i) {
    const auto q = random_configuration(rng);
    const auto pose = kin.forward(q);
    ++total;
    const auto solutions = kin.solve_all(pose, seed);
    if (!solutions.empty()) ++solved;
    for (const auto& s : solutions) {
      EXPECT_TRUE(kin.within_limits(s.q));
      const auto back = machine().base_T_grapple(s.q);
      worst_position = std::max(worst_position, (back.translation() - pose.translation()).norm());
      worst_angle = std::max(worst_angle, model::rotation_angle_between(back, pose));
    }
    // Seeded with the configuration itself, the best solution is that configuration.
    const auto own = kin.solve(pose, q);
    ASSERT_TRUE(own.has_value()) << "pose of configuration " << i << " not solved";
    for (std::size_t j = 0; j < model::kJointCount; ++j) EXPECT_NEAR((*own)[j], q[j], 1e-6);
  }
  EXPECT_LE(worst_position, 1e-3);
  EXPECT_LE(worst_angle, 0.1 * M_PI / 180.0);
  // The telescope grid (19 values) misses only poses reachable in a narrow telescope band.
  EXPECT_GE(solved, total * 95 / 100) << solved << " of " << total;
  RecordProperty("solved", solved);
}

TEST(ArmKinematics, SolutionsAreSortedByTheTimeLikeCostToTheSeed) {
  const ArmKinematics kin(machine());
  std::mt19937_64 rng(5);
  const auto seed = default_start_configuration(machine());
  for (int i = 0; i < 50; ++i) {
    const auto pose = kin.forward(random_configuration(rng));
    const auto all = kin.solve_all(pose, seed);
    for (std::size_t k = 1; k < all.size(); ++k) EXPECT_LE(all[k - 1].cost, all[k].cost);
    for (const auto& s : all) EXPECT_NEAR(s.cost, kin.cost(s.q, seed), 1e-12);
  }
}

TEST(ArmKinematics, PosesOutsideTheWorkspaceHaveNoSolution) {
  const ArmKinematics kin(machine());
  model::Transform far = model::Transform::Identity();
  far.translation() = model::Vector3(30.0, 0.0, 0.0);
  EXPECT_TRUE(kin.solve_all(far, {}).empty());
  model::Transform sideways = model::Transform::Identity();  // approach along the boom's pin axis
  sideways.translation() = model::Vector3(5.0, 0.0, 1.0);
  sideways.linear() = Eigen::AngleAxisd(M_PI / 2, model::Vector3::UnitX()).toRotationMatrix();
  EXPECT_TRUE(kin.solve_all(sideways, {}).empty());  // needs 90 deg of grapple roll (limit 40 deg)
  model::Transform nan = model::Transform::Identity();
  nan.translation().x() = std::nan("");
  EXPECT_TRUE(kin.solve_all(nan, {}).empty());
}

}  // namespace
}  // namespace drystone::planner
