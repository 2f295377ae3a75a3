#include <gtest/gtest.h>

#include "drystone/hal/mock/mock_machine.hpp"
#include "hal_test_support.hpp"

namespace drystone::hal::mock {
namespace {

using namespace std::chrono_literals;

MockConfig heap_mock_config() {
  MockConfig c;
  c.joint_limits = test::heap_joint_limits();
  c.initial_position = test::mid_joint_positions();
  c.lidar_mount.translation() = Eigen::Vector3d(0.5, 0.0, 3.0);
  c.lidar_firings_per_scan = 90;
  return c;
}

class MockRig : public ::testing::Test {
 protected:
  void SetUp() override {
    ASSERT_TRUE(m.configure(t));
    ASSERT_TRUE(m.activate(t));
  }
  void step(Duration dt = 10ms) {
    t += dt;
    m.step(t);
  }
  Time t{0};
  MockMachine m{heap_mock_config()};
};

TEST_F(MockRig, VelocityCommandIsTrackedWithAFirstOrderLagWithinTheLimits) {
  const auto boom = model::index(model::JointId::kBoom);
  JointCommand c;
  double v = 0.0;
  const double start = m.true_position()[boom];
  for (int i = 0; i < 200; ++i) {  // ramp to 0.3 rad/s at 1.5 rad/s^2, then hold it for 2 s
    v = std::min(0.3, v + 0.015);
    c.setpoint[boom] = v;
    ASSERT_EQ(m.arm().command_joints(c, t), CommandStatus::kAccepted) << i;
    step();
    EXPECT_LE(std::abs(m.true_velocity()[boom]), 0.5 + 1e-9);
  }
  EXPECT_NEAR(m.arm().joint_state().velocity[boom], 0.3, 0.01);
  EXPECT_GT(m.true_position()[boom] - start, 0.3 * 1.5);
  // Commands stop: after the deadman the arm stops and holds.
  for (int i = 0; i < 100; ++i) step();
  EXPECT_NEAR(m.true_velocity()[boom], 0.0, 1e-3);
}

TEST_F(MockRig, PositionCommandConvergesAndJointLimitsHold) {
  const auto tele = model::index(model::JointId::kTelescope);
  JointCommand c;
  c.mode = JointCommandMode::kPosition;
  c.setpoint = m.true_position();
  for (int i = 0; i < 600; ++i) {
    c.setpoint[tele] = std::min(1.2, c.setpoint[tele] + 0.005);  // 0.5 m/s stream
    ASSERT_EQ(m.arm().command_joints(c, t), CommandStatus::kAccepted) << i;
    step();
  }
  EXPECT_NEAR(m.arm().joint_state().position[tele], 1.2, 0.01);
  JointCommand outside = c;
  outside.setpoint[tele] = 1.81;
  EXPECT_EQ(m.arm().command_joints(outside, t), CommandStatus::kPositionLimit);
}

TEST_F(MockRig, DropEveryNthSampleAndSilenceMakeStatesStaleThenFault) {
  m.faults().drop_every_nth_sample = 2;  // every other 20 ms sample lost -> 40 ms old at worst
  for (int i = 0; i < 20; ++i) {
    step();
    EXPECT_TRUE(m.arm().joint_state().valid);
    EXPECT_LE(t - m.arm().joint_state().stamp, 40ms);
  }
  m.faults().drop_every_nth_sample = 0;
  m.faults().silent_from = t;
  step(60ms);
  EXPECT_FALSE(m.arm().joint_state().valid);
  EXPECT_FALSE(m.pose().machine_pose().valid);
  EXPECT_EQ(m.arm().command_joints(JointCommand{}, t), CommandStatus::kCommunicationLost);
  step(60ms);
  EXPECT_EQ(m.lifecycle_state(), LifecycleState::kFault);
  EXPECT_FALSE(m.operator_reset(t));
}

TEST_F(MockRig, StuckEncoderFreezesTheReportedPositionButNotTheJoint) {
  const auto dipper = model::index(model::JointId::kDipper);
  step();
  m.faults().stuck_encoder = dipper;
  const double frozen = m.arm().joint_state().position[dipper];
  JointCommand c;
  for (int i = 0; i < 50; ++i) {
    c.setpoint[dipper] = std::min(0.4, c.setpoint[dipper] + 0.02);
    ASSERT_EQ(m.arm().command_joints(c, t), CommandStatus::kAccepted);
    step();
  }
  EXPECT_DOUBLE_EQ(m.arm().joint_state().position[dipper], frozen);
  EXPECT_GT(m.true_position()[dipper] - frozen, 0.05);
}

TEST_F(MockRig, GrappleGripsAnObjectAndTheSlipFaultLosesIt) {
  m.set_object_between_jaws(0.6);
  ASSERT_EQ(m.grapple().command_grapple({GrappleMode::kClose, 0.0, 10e6}, t),
            CommandStatus::kAccepted);
  for (int i = 0; i < 200; ++i) step();
  GrappleState g = m.grapple().grapple_state();
  EXPECT_TRUE(g.holding);
  EXPECT_NEAR(g.opening, 0.6, 1e-3);
  EXPECT_DOUBLE_EQ(g.pressure, 10e6);
  m.faults().slip_stone_at = t + 50ms;
  for (int i = 0; i < 10; ++i) step();
  EXPECT_TRUE(m.stone_slipped());
  for (int i = 0; i < 200; ++i) step();
  EXPECT_FALSE(m.grapple().grapple_state().holding);
  EXPECT_EQ(m.grapple().command_grapple({GrappleMode::kOpen, 1.7, 0.0}, t),
            CommandStatus::kValueLimit);
}

TEST_F(MockRig, LidarSeesTheGroundPlaneAtTheRightHeightAndDropsOut) {
  for (int i = 0; i < 10; ++i) step();
  LidarScan scan;
  ASSERT_EQ(m.lidar().read_scan(scan), IoStatus::Ok);
  ASSERT_EQ(scan.firings.size(), 90U);
  ASSERT_FALSE(scan.points.empty());
  for (const auto& firing : scan.firings) {
    for (std::uint32_t k = 0; k < firing.point_count; ++k) {
      const auto& p = scan.points[firing.first_point + k];
      const Eigen::Vector3d in_site = firing.sensor_in_site * Eigen::Vector3d(p.x, p.y, p.z);
      EXPECT_NEAR(in_site.z(), 0.0, 1e-4);
    }
  }
  m.faults().lidar_dropout_from = t;
  for (int i = 0; i < 30; ++i) step();
  EXPECT_EQ(m.lidar().read_scan(scan), IoStatus::WouldBlock);
  m.faults().lidar_failed = true;
  EXPECT_EQ(m.lidar().read_scan(scan), IoStatus::Error);
}

TEST_F(MockRig, EstopFaultsTheMockUntilResetAfterRelease) {
  m.faults().estop = true;
  step();
  EXPECT_EQ(m.lifecycle_state(), LifecycleState::kFault);
  EXPECT_EQ(m.arm().command_joints(JointCommand{}, t), CommandStatus::kNotActive);
  EXPECT_FALSE(m.operator_reset(t));
  m.faults().estop = false;
  EXPECT_TRUE(m.operator_reset(t));
  EXPECT_TRUE(m.activate(t));
  m.operator_channel().acknowledge(3, AckKind::kOperatorReset, t);
  EXPECT_EQ(m.operator_channel().take_acknowledgement()->kind, AckKind::kOperatorReset);
}

TEST(MockConfigValidation, UnusableValuesThrowNamingTheField) {
  MockConfig c = heap_mock_config();
  c.grapple_speed = 0.0;
  try {
    MockMachine m(c);
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("grapple_speed"), std::string::npos);
  }
}

}  // namespace
}  // namespace drystone::hal::mock
