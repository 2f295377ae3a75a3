// The hydraulic arm model: velocity and acceleration limits, first-order lag, end stops,
// position commands without overshoot, and the valves-closed hold.
#include "drystone/sim/heap_simulator.hpp"
#include "drystone/sim/hydraulic_arm.hpp"

#include <gtest/gtest.h>

namespace ds = drystone::sim;
namespace dm = drystone::model;
namespace dh = drystone::hal;

namespace {
const dm::MachineModel& machine() {
  static const dm::MachineModel m = dm::MachineModel::load(dm::default_machine_urdf_path());
  return m;
}
}  // namespace

TEST(HydraulicArm, VelocityCommandRespectsAccelerationAndVelocityLimits) {
  ds::HydraulicArm arm(machine().joint_limits(), machine().joint_dynamics(),
                       ds::default_initial_joints());
  dh::JointCommand cmd{dh::JointCommandMode::kVelocity, {}};
  cmd.setpoint[0] = 5.0;  // far above the slew's 1.047 rad/s
  arm.set_command(cmd);
  const auto& l = machine().joint_limit(dm::JointId::kCabinSlew);
  double prev = 0.0;
  for (int i = 0; i < 1000; ++i) {
    arm.step(0.002);
    const double v = arm.velocities()[0];
    EXPECT_LE(v - prev, l.max_acceleration * 0.002 + 1e-12);
    EXPECT_LE(v, l.max_velocity + 1e-12);
    prev = v;
  }
  EXPECT_NEAR(arm.velocities()[0], l.max_velocity, 1e-3);
  EXPECT_LE(arm.positions()[0], M_PI);  // wrapped
}

TEST(HydraulicArm, PositionCommandArrivesWithoutOvershootAndStopsAtEndStops) {
  ds::HydraulicArm arm(machine().joint_limits(), machine().joint_dynamics(),
                       ds::default_initial_joints());
  dh::JointCommand cmd{dh::JointCommandMode::kPosition, ds::default_initial_joints()};
  cmd.setpoint[3] = 1.2;  // telescope out
  cmd.setpoint[1] = 5.0;  // boom beyond its upper limit
  arm.set_command(cmd);
  double max_tele = 0.0;
  for (int i = 0; i < 5000; ++i) {
    arm.step(0.002);
    max_tele = std::max(max_tele, arm.positions()[3]);
  }
  EXPECT_NEAR(arm.positions()[3], 1.2, 2e-3);
  EXPECT_LT(max_tele, 1.2 + 5e-3);
  EXPECT_DOUBLE_EQ(arm.positions()[1], machine().joint_limit(dm::JointId::kBoom).upper);
  EXPECT_EQ(arm.velocities()[1], 0.0);
}

TEST(HydraulicArm, HoldClosesTheValvesAtOnce) {
  ds::HydraulicArm arm(machine().joint_limits(), machine().joint_dynamics(),
                       ds::default_initial_joints());
  dh::JointCommand cmd{dh::JointCommandMode::kVelocity, {}};
  cmd.setpoint[1] = 0.3;
  arm.set_command(cmd);
  for (int i = 0; i < 500; ++i) arm.step(0.002);
  ASSERT_GT(arm.velocities()[1], 0.2);
  arm.set_command(std::nullopt);
  arm.step(0.002);
  const auto q = arm.positions();
  EXPECT_EQ(arm.velocities()[1], 0.0);
  for (int i = 0; i < 100; ++i) arm.step(0.002);
  EXPECT_EQ(arm.positions(), q);
}
