#include <gtest/gtest.h>

#include <cmath>
#include <memory>

#include "drystone/hal/fault_injecting_bus.hpp"
#include "drystone/hal/heap_can_driver.hpp"
#include "drystone/hal/inproc_bus.hpp"
#include "hal_test_support.hpp"

namespace drystone::hal {
namespace {

using namespace std::chrono_literals;
using test::FakeMachine;
using test::heap_dbc_for_tests;
using test::heap_joint_limits;

// Controller (driver behind a fault-injecting wrapper) and machine on one in-process bus,
// stepped by a fake clock in 10 ms steps.
class DriverRig : public ::testing::Test {
 protected:
  void SetUp() override { build({}); }

  void build(FaultInjectionConfig faults) {
    driver.reset();
    faulty.reset();
    machine.reset();
    controller_bus = network.open("heap");
    machine_bus = network.open("heap");
    faulty = std::make_unique<FaultInjectingBus>(*controller_bus, clock, faults);
    HeapDriverConfig config;
    config.joint_limits = heap_joint_limits();
    config.protocol = ProtocolConfig::from_dbc(heap_dbc_for_tests());
    driver = std::make_unique<HeapCanDriver>(*faulty, heap_dbc_for_tests(), config);
    machine = std::make_unique<FakeMachine>(*machine_bus, heap_dbc_for_tests());
    machine->protocol.start(clock.now());
    ASSERT_TRUE(driver->configure(clock.now()));
  }

  void step(Duration dt = 10ms) {
    clock.advance(dt);
    machine->step(clock.now());
    driver->update(clock.now());
  }
  void run_for(Duration d, Duration dt = 10ms) {
    for (Time end = clock.now() + d; clock.now() < end;) step(dt);
  }
  void bring_up() {
    run_for(100ms);
    ASSERT_TRUE(driver->activate(clock.now()));
  }
  // States must always equal what the machine sent, whatever faults were injected.
  void expect_state_is_truth() {
    const JointState s = driver->joint_state();
    for (std::size_t j = 0; j < model::kJointCount; ++j) {
      EXPECT_NEAR(s.position[j], machine->snapshot.joints.position[j], 1e-4)
          << model::kJointNames[j];
    }
  }

  ManualClock clock{1000s};
  InprocNetwork network;
  std::unique_ptr<InprocBus> controller_bus;
  std::unique_ptr<InprocBus> machine_bus;
  std::unique_ptr<FaultInjectingBus> faulty;
  std::unique_ptr<HeapCanDriver> driver;
  std::unique_ptr<FakeMachine> machine;
};

TEST_F(DriverRig, ReadsStatesPoseAndStatusSentByTheMachine) {
  machine->snapshot.joints.velocity = {0.1, -0.2, 0.3, -0.4, 0.5, -0.6, 0.7};
  machine->snapshot.grapple.load_N = {120.4, -35.0, -9810.0};  // a 1 t stone, a little side load
  machine->snapshot.pose.cabin_in_site.linear() =
      Eigen::AngleAxisd(0.7, Eigen::Vector3d::UnitZ()).toRotationMatrix() *
      Eigen::AngleAxisd(0.05, Eigen::Vector3d::UnitY()).toRotationMatrix() *
      Eigen::AngleAxisd(-0.03, Eigen::Vector3d::UnitX()).toRotationMatrix();
  run_for(60ms);
  const JointState s = driver->joint_state();
  ASSERT_TRUE(s.valid);
  expect_state_is_truth();
  for (std::size_t j = 0; j < model::kJointCount; ++j)
    EXPECT_NEAR(s.velocity[j], machine->snapshot.joints.velocity[j], 1e-4);
  const MachinePose pose = driver->machine_pose();
  ASSERT_TRUE(pose.valid);
  EXPECT_EQ(pose.fix, GnssFix::kRtkFixed);
  EXPECT_TRUE(pose.cabin_in_site.isApprox(machine->snapshot.pose.cabin_in_site, 1e-3));
  const GrappleState g = driver->grapple_state();
  ASSERT_TRUE(g.valid);
  EXPECT_NEAR(g.opening, 0.8, 1e-4);
  EXPECT_NEAR(g.pressure, 2.0e6, 1e3);
  ASSERT_TRUE(g.load_valid);  // GRAPPLE_LOAD, 1 N resolution
  EXPECT_NEAR(g.load_N.x(), 120.0, 0.5);
  EXPECT_NEAR(g.load_N.y(), -35.0, 0.5);
  EXPECT_NEAR(g.load_N.z(), -9810.0, 0.5);
  const MachineStatus status = driver->machine_status();
  ASSERT_TRUE(status.valid);
  EXPECT_EQ(status.mode, MachineMode::kRemoteReady);
  EXPECT_FALSE(driver->fault_flags().any() &&
               !driver->fault_flags().machine_reports_controller_timeout);
  EXPECT_EQ(driver->rx_statistics().rejected(), 0U);
}

TEST_F(DriverRig, LifecycleGatesCommandsAndTheMachineReceivesAcceptedOnes) {
  run_for(100ms);
  JointCommand hold;  // zero velocities
  EXPECT_EQ(driver->command_joints(hold, clock.now()), CommandStatus::kNotActive);
  ASSERT_TRUE(driver->activate(clock.now()));
  EXPECT_EQ(driver->lifecycle_state(), LifecycleState::kActive);
  EXPECT_EQ(driver->command_joints(hold, clock.now()), CommandStatus::kAccepted);
  JointCommand move = hold;
  move.setpoint[model::index(model::JointId::kBoom)] = 0.015;  // 2 rad/s^2 * 10 ms = 0.02 allowed
  step();
  EXPECT_EQ(driver->command_joints(move, clock.now()), CommandStatus::kAccepted);
  step();
  const auto received = machine->protocol.arm_command(clock.now());
  ASSERT_TRUE(received.has_value());
  EXPECT_EQ(received->mode, JointCommandMode::kVelocity);
  EXPECT_NEAR(received->setpoint[1], 0.015, 1e-4);
  EXPECT_EQ(machine->protocol.controller_state(), LifecycleState::kActive);
  EXPECT_TRUE(driver->deactivate(clock.now()));
  EXPECT_EQ(driver->command_joints(hold, clock.now()), CommandStatus::kNotActive);
}

TEST_F(DriverRig, CommandsOutsideJointVelocityOrRateLimitsAreRefusedAndNeverSent) {
  bring_up();
  const auto boom = model::index(model::JointId::kBoom);
  const std::uint64_t sent_before = driver->frames_sent();
  JointCommand too_fast;
  too_fast.setpoint[boom] = 0.51;  // max 0.5 rad/s
  EXPECT_EQ(driver->command_joints(too_fast, clock.now()), CommandStatus::kVelocityLimit);
  JointCommand jerk;
  jerk.setpoint[boom] = 0.3;  // from 0 in one 20 ms period: needs 15 rad/s^2 > 2
  EXPECT_EQ(driver->command_joints(jerk, clock.now()), CommandStatus::kRateLimit);
  JointCommand nan_command;
  nan_command.setpoint[3] = std::nan("");
  EXPECT_EQ(driver->command_joints(nan_command, clock.now()), CommandStatus::kNotFinite);
  JointCommand outside;
  outside.mode = JointCommandMode::kPosition;
  outside.setpoint = test::mid_joint_positions();
  outside.setpoint[boom] = 0.45;  // upper 0.44
  EXPECT_EQ(driver->command_joints(outside, clock.now()), CommandStatus::kPositionLimit);
  JointCommand leap;
  leap.mode = JointCommandMode::kPosition;
  leap.setpoint = test::mid_joint_positions();
  leap.setpoint[boom] += 0.05;  // 0.05 rad in 20 ms = 2.5 rad/s > 0.5
  EXPECT_EQ(driver->command_joints(leap, clock.now()), CommandStatus::kRateLimit);
  EXPECT_EQ(driver->frames_sent(), sent_before);  // none of them went out
  // At the upper boom limit, a velocity pushing further out is refused; pulling back is fine.
  machine->snapshot.joints.position[boom] = 0.44;
  run_for(40ms);
  JointCommand outward;
  outward.setpoint[boom] = 0.01;
  EXPECT_EQ(driver->command_joints(outward, clock.now()), CommandStatus::kPositionLimit);
  JointCommand inward;
  inward.setpoint[boom] = -0.01;
  EXPECT_EQ(driver->command_joints(inward, clock.now()), CommandStatus::kAccepted);
  // Continuous joints have no position limit: a slew setpoint across +-pi is a small step.
  machine->snapshot.joints.position[0] = 3.14;
  run_for(40ms);
  JointCommand wrap;
  wrap.mode = JointCommandMode::kPosition;
  wrap.setpoint = machine->snapshot.joints.position;
  wrap.setpoint[0] = -3.14;  // 0.0032 rad across the seam
  EXPECT_EQ(driver->command_joints(wrap, clock.now()), CommandStatus::kAccepted);
}

TEST_F(DriverRig, GrappleCommandsAreRangeCheckedAndDelivered) {
  bring_up();
  EXPECT_EQ(driver->command_grapple({GrappleMode::kOpen, 1.7, 0.0}, clock.now()),
            CommandStatus::kValueLimit);
  EXPECT_EQ(driver->command_grapple({GrappleMode::kClose, 0.0, 40e6}, clock.now()),
            CommandStatus::kValueLimit);
  EXPECT_EQ(driver->command_grapple({GrappleMode::kClose, 0.0, 12e6}, clock.now()),
            CommandStatus::kAccepted);
  step();
  const auto g = machine->protocol.grapple_command(clock.now());
  ASSERT_TRUE(g.has_value());
  EXPECT_EQ(g->mode, GrappleMode::kClose);
  EXPECT_NEAR(g->closing_pressure, 12e6, 1e3);
}

TEST_F(DriverRig, OperatorAlertsAndAcknowledgementsTravelBothWays) {
  bring_up();
  ASSERT_EQ(
      driver->raise_alert({17, AlertSeverity::kPause, 301, "stone needs a flip"}, clock.now()),
      IoStatus::Ok);
  step();
  const auto alert = machine->protocol.take_alert();
  ASSERT_TRUE(alert.has_value());
  EXPECT_EQ(alert->id, 17);
  EXPECT_EQ(alert->severity, AlertSeverity::kPause);
  EXPECT_EQ(alert->code, 301);
  CanFrame ack;
  ASSERT_EQ(machine->protocol.encode_acknowledgement({17, AckKind::kAcknowledge, Time{0}}, ack),
            CodecStatus::kOk);
  ASSERT_EQ(machine_bus->send(ack), IoStatus::Ok);
  step();
  const auto got = driver->take_acknowledgement();
  ASSERT_TRUE(got.has_value());
  EXPECT_EQ(got->alert_id, 17);
  EXPECT_EQ(got->kind, AckKind::kAcknowledge);
}

// ---- IEC 61784-3 error classes, each injected by the wrapper and detected by the driver
// ----------

TEST_F(DriverRig, CorruptionIsDetectedByTheCrcAndNeverActedOn) {
  FaultInjectionConfig f;
  f.corrupt.probability = 0.2;
  f.seed = 7;
  build(f);
  for (int i = 0; i < 100; ++i) {
    step();
    if (i > 5 && driver->joint_state().valid) expect_state_is_truth();
  }
  EXPECT_GT(faulty->counts().corrupted, 0U);
  EXPECT_EQ(driver->rx_statistics().bad_crc, faulty->counts().corrupted);
}

TEST_F(DriverRig, RepetitionIsDetectedByTheCounter) {
  FaultInjectionConfig f;
  f.repeat.probability = 0.2;
  f.seed = 8;
  build(f);
  run_for(1s);
  EXPECT_GT(faulty->counts().repeated, 0U);
  EXPECT_EQ(driver->rx_statistics().repeated, faulty->counts().repeated);
  expect_state_is_truth();
}

TEST_F(DriverRig, WrongOrderIsDetectedByTheCounter) {
  FaultInjectionConfig f;
  f.reorder.probability = 0.1;
  f.reorder.only_id = 0x200;
  f.seed = 9;
  build(f);
  run_for(1s);
  EXPECT_GT(faulty->counts().reordered, 0U);
  EXPECT_EQ(driver->rx_statistics().wrong_sequence, faulty->counts().reordered);
}

TEST_F(DriverRig, OccasionalLossIsCountedAndSustainedLossIsCommunicationLoss) {
  FaultInjectionConfig f;
  f.drop.probability = 0.1;
  f.seed = 10;
  build(f);
  run_for(1s);
  EXPECT_GT(driver->rx_statistics().lost_frames, 0U);
  EXPECT_FALSE(driver->fault_flags().communication_lost);
  f.drop.probability = 1.0;
  faulty->set_config(f);
  run_for(130ms);
  EXPECT_TRUE(driver->fault_flags().communication_lost);
  EXPECT_EQ(driver->lifecycle_state(), LifecycleState::kFault);
}

TEST_F(DriverRig, DelayBeyondTheCycleMakesStatesStaleAndBeyondTheDeadmanIsCommunicationLoss) {
  bring_up();
  FaultInjectionConfig f;
  f.delay.probability = 1.0;
  f.delay_by = 60ms;
  faulty->set_config(f);
  bool saw_invalid_state = false;
  for (int i = 0; i < 30; ++i) {
    step();
    saw_invalid_state = saw_invalid_state || !driver->joint_state().valid;
  }
  EXPECT_TRUE(saw_invalid_state);  // 60 ms gap > 2.5 cycles
  EXPECT_GT(driver->rx_statistics().stale_events, 0U);
  EXPECT_FALSE(driver->fault_flags().communication_lost);
  // A constant latency only shows at its onset (without timestamps in the payload): growing it
  // from 60 to 250 ms leaves a 190 ms gap, beyond the 100 ms deadman.
  f.delay_by = 250ms;
  faulty->set_config(f);
  bool saw_communication_loss = false;
  for (int i = 0; i < 30; ++i) {
    step();
    saw_communication_loss = saw_communication_loss || driver->fault_flags().communication_lost;
  }
  EXPECT_TRUE(saw_communication_loss);
  EXPECT_EQ(driver->lifecycle_state(), LifecycleState::kFault);  // latched after the gap
}

TEST_F(DriverRig, InsertionOfForeignFramesIsRejected) {
  FaultInjectionConfig f;
  f.insert.probability = 0.1;
  f.insert_id = 0x200;
  f.seed = 11;
  build(f);
  for (int i = 0; i < 100; ++i) {
    step();
    if (i > 5 && driver->joint_state().valid) expect_state_is_truth();
  }
  EXPECT_GT(faulty->counts().inserted, 0U);
  EXPECT_EQ(driver->rx_statistics().rejected(), faulty->counts().inserted);
}

TEST_F(DriverRig, MasqueradeUnderAnotherIdFailsTheIdCoveringCrc) {
  FaultInjectionConfig f;
  f.masquerade.probability = 0.2;
  f.masquerade.only_id = 0x201;  // JOINT_POS_2 relabelled as JOINT_POS_1
  f.masquerade_id = 0x200;
  f.seed = 12;
  build(f);
  for (int i = 0; i < 100; ++i) {
    step();
    if (i > 5 && driver->joint_state().valid) expect_state_is_truth();
  }
  EXPECT_GT(faulty->counts().masqueraded, 0U);
  EXPECT_EQ(driver->rx_statistics().bad_crc, faulty->counts().masqueraded);
}

TEST_F(DriverRig, AFrameWithAnIdOnlyTheControllerSendsIsImpersonation) {
  run_for(50ms);
  CanFrame fake = E2eEndpoint::blank_frame(heap_dbc_for_tests().message("ARM_CMD_1"));
  ASSERT_EQ(machine_bus->send(fake), IoStatus::Ok);
  step();
  EXPECT_EQ(driver->rx_statistics().impersonation, 1U);
}

TEST_F(DriverRig, WrongDlcAndOutOfRangeFramesAreDropped) {
  run_for(50ms);
  const MessageDef& pos = heap_dbc_for_tests().message("JOINT_POS_1");
  CanFrame short_frame = E2eEndpoint::blank_frame(pos);
  short_frame.length = 6;
  ASSERT_EQ(machine_bus->send(short_frame), IoStatus::Ok);
  // Boom position raw 10000 = 1.0 rad, outside the DBC range [-1.5, 0.6], with the next counter
  // and a valid CRC: only the range check can catch it.
  std::array<CanFrame, 5> frames;
  ASSERT_EQ(machine->protocol.encode_joint_state(machine->snapshot.joints, frames),
            CodecStatus::kOk);
  pos.signal("BoomPosition").encode_raw(10000, frames[0].bytes());
  frames[0].data[7] = e2e_frame_crc(frames[0], 7);
  ASSERT_EQ(machine_bus->send(frames[0]), IoStatus::Ok);
  step();
  EXPECT_EQ(driver->rx_statistics().wrong_length, 1U);
  EXPECT_EQ(driver->rx_statistics().out_of_range, 1U);
  expect_state_is_truth();
}

TEST_F(DriverRig, RepeatedBadFramesLatchAnIntegrityFaultUntilOperatorReset) {
  FaultInjectionConfig f;
  f.corrupt.probability = 1.0;
  f.corrupt.only_id = 0x200;
  build(f);
  run_for(40ms);
  EXPECT_FALSE(driver->fault_flags().integrity_fault);
  run_for(100ms);  // 5 bad JOINT_POS_1 frames at 20 ms
  EXPECT_TRUE(driver->fault_flags().integrity_fault);
  EXPECT_EQ(driver->lifecycle_state(), LifecycleState::kFault);
  faulty->set_config({});
  run_for(100ms);
  EXPECT_EQ(driver->lifecycle_state(), LifecycleState::kFault);  // latched
  EXPECT_TRUE(driver->operator_reset(clock.now()));
  EXPECT_EQ(driver->lifecycle_state(), LifecycleState::kInactive);
  EXPECT_FALSE(driver->fault_flags().integrity_fault);
  EXPECT_TRUE(driver->activate(clock.now()));
}

TEST_F(DriverRig, EstopFromTheMachineFaultsTheDriverAndBlocksResetWhileActive) {
  bring_up();
  machine->snapshot.status.estop_active = true;
  run_for(40ms);
  EXPECT_TRUE(driver->fault_flags().estop_active);
  EXPECT_EQ(driver->lifecycle_state(), LifecycleState::kFault);
  EXPECT_FALSE(driver->operator_reset(clock.now()));
  machine->snapshot.status.estop_active = false;
  run_for(40ms);
  EXPECT_TRUE(driver->operator_reset(clock.now()));
}

// ---- deadman
// -------------------------------------------------------------------------------------

TEST_F(DriverRig, MachineHeartbeatStopsDriverReportsCommunicationLossWithinDeadmanPlusOneCycle) {
  bring_up();
  run_for(200ms, 5ms);
  machine->silent = true;  // t += 5 ms per step; the machine's last frames went out at last_sent
  const Time last = machine->last_sent;
  std::optional<Time> detected;
  while (!detected && clock.now() - last < 1s) {
    step(5ms);
    if (driver->fault_flags().communication_lost) detected = clock.now();
    if (!detected) {
      EXPECT_LE(clock.now() - last, 100ms + 20ms) << "not yet lost after the deadman + one cycle";
    }
  }
  ASSERT_TRUE(detected.has_value());
  EXPECT_GT(*detected - last, 100ms);  // not before the deadman
  EXPECT_LE(*detected - last, 100ms + 20ms);
  EXPECT_EQ(driver->lifecycle_state(), LifecycleState::kFault);
  EXPECT_EQ(driver->command_joints(JointCommand{}, clock.now()), CommandStatus::kNotActive);
}

TEST_F(DriverRig, ControllerStopsCommandingMachineSideDeadmanTripsWithinDeadmanPlusOneCycle) {
  bring_up();
  Time last_command{0};
  for (int i = 0; i < 20; ++i) {
    step();
    ASSERT_EQ(driver->command_joints(JointCommand{}, clock.now()), CommandStatus::kAccepted);
    last_command = clock.now();
  }
  step();
  EXPECT_FALSE(machine->protocol.controller_timed_out(clock.now()));
  std::optional<Time> tripped;
  while (!tripped && clock.now() - last_command < 1s) {
    step(5ms);
    if (machine->protocol.controller_timed_out(clock.now())) tripped = clock.now();
  }
  ASSERT_TRUE(tripped.has_value());
  EXPECT_GT(*tripped - last_command, 100ms);
  EXPECT_LE(*tripped - last_command, 100ms + 20ms);
  EXPECT_FALSE(machine->protocol.arm_command(clock.now()).has_value());  // -> stop and hold
}

TEST(HeapCanDriverConfig, UnusableJointLimitsThrowNamingTheJoint) {
  InprocNetwork network;
  auto bus = network.open("x");
  HeapDriverConfig config;
  config.joint_limits = heap_joint_limits();
  config.joint_limits[2].max_velocity = 0.0;
  try {
    HeapCanDriver driver(*bus, heap_dbc_for_tests(), config);
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("dipper"), std::string::npos) << e.what();
  }
}

TEST(Lifecycle, TransitionTableFollowsRos2Control) {
  Lifecycle l("test");
  EXPECT_FALSE(l.apply(LifecycleTransition::kActivate, "too early"));
  EXPECT_TRUE(l.apply(LifecycleTransition::kConfigure, "x"));
  EXPECT_TRUE(l.apply(LifecycleTransition::kActivate, "x"));
  EXPECT_FALSE(l.apply(LifecycleTransition::kOperatorReset, "nothing to reset"));
  EXPECT_TRUE(l.apply(LifecycleTransition::kFault, "boom"));
  EXPECT_FALSE(l.apply(LifecycleTransition::kActivate, "not from fault"));
  EXPECT_EQ(l.last_reason(), "boom");
  EXPECT_TRUE(l.apply(LifecycleTransition::kOperatorReset, "operator"));
  EXPECT_EQ(l.state(), LifecycleState::kInactive);
  EXPECT_TRUE(l.apply(LifecycleTransition::kCleanup, "x"));
  EXPECT_EQ(l.state(), LifecycleState::kUnconfigured);
}

}  // namespace
}  // namespace drystone::hal
