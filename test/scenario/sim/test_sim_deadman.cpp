// Deadman scenarios on the simulated HEAP, in lockstep over an in-process CAN bus:
//  - the controller's heartbeat stops while a stone is held -> the machine stops and holds the
//    arm within the deadman + one cycle, and the grapple keeps the stone;
//  - the machine's heartbeat stops -> the HEAP CAN driver reports communication loss within the
//    same bound.
#include "drystone/hal/heap_can_driver.hpp"
#include "drystone/hal/inproc_bus.hpp"
#include "drystone/sim/heap_simulator.hpp"
#include "sim_test_support.hpp"

#include <gtest/gtest.h>

namespace ds = drystone::sim;
namespace dm = drystone::model;
namespace dh = drystone::hal;

namespace {
const dm::MachineModel& machine() {
  static const dm::MachineModel m = dm::MachineModel::load(dm::default_machine_urdf_path());
  return m;
}
const dh::Dbc& dbc() {
  static const dh::Dbc d = dh::Dbc::from_file(dh::default_heap_dbc_path());
  return d;
}
}  // namespace

TEST(SimDeadman, ControllerHeartbeatStopsWhileHoldingStoneArmHoldsGrappleKeepsGrip) {
  dh::InprocNetwork net;
  auto machine_bus = net.open("can");
  auto controller_bus = net.open("can");
  ds::HeapSimConfig cfg;
  cfg.lidars_enabled = false;
  ds::HeapSimulator sim(ds::testing::small_site(6), machine(), dbc(), *machine_bus, cfg);
  ds::testing::TestController c(*controller_bus, dbc());
  c.start(sim.now());

  // Pick up the lightest reachable stone and lift it 1 m.
  std::vector<dm::Transform> poses;
  std::vector<dm::Vector3> extents;
  for (std::size_t i = 0; i < sim.stone_count(); ++i) {
    poses.push_back(sim.stone_pose(i));
    extents.push_back(sim.stone(i).extents());
  }
  const auto plan =
      ds::testing::plan_grasp(machine(), sim.site_T_base(), poses, extents, sim.joint_positions());
  ASSERT_TRUE(plan);
  c.grapple_command = {dh::GrappleMode::kOpen, plan->open_m, 0.0};
  ASSERT_TRUE(ds::testing::drive_to(sim, c, plan->above, 20.0));
  ds::testing::hold_for(sim, c, 1.0);
  ASSERT_TRUE(ds::testing::drive_to(sim, c, plan->at, 10.0));
  c.grapple_command = {dh::GrappleMode::kClose, 0.0, 30e6};
  for (int i = 0; i < 600 && !sim.grapple_holding(); ++i) ds::testing::hold_for(sim, c, 0.01);
  ASSERT_EQ(sim.held_stone(), plan->stone);

  // Slew at full speed with the stone, then the controller falls silent mid-motion.
  c.arm_command = {dh::JointCommandMode::kVelocity, {}};
  c.arm_command.setpoint[0] = 0.8;
  c.arm_command.setpoint[1] = -0.2;  // boom up
  ds::testing::hold_for(sim, c, 1.5);
  ASSERT_GT(sim.joint_velocities()[0], 0.7);
  const dh::Time last_command = sim.now();
  c.cycle(sim.now());  // t: last heartbeat and command
  sim.step();
  const dh::Duration deadman = dh::ProtocolConfig::from_dbc(dbc()).deadman;
  // One cycle = the command's DBC cycle time (20 ms): the deadman is checked per received cycle.
  const dh::Duration cycle = std::chrono::milliseconds(dbc().message("ARM_CMD_1").cycle_time_ms);
  const dh::Time bound = last_command + deadman + cycle;
  bool stopped = false;
  dh::Time stopped_at{0};
  while (sim.now() <= bound + sim.control_period()) {  // t += 10 ms; no controller frames
    sim.step();
    const auto v = sim.joint_velocities();
    if (!stopped && std::all_of(v.begin(), v.end(), [](double x) { return x == 0.0; })) {
      stopped = true;
      stopped_at = sim.now();
    }
  }
  ASSERT_TRUE(stopped);
  EXPECT_LE(stopped_at, bound) << "stopped " << dh::to_seconds(stopped_at - last_command)
                               << " s after the last command";
  EXPECT_GT(stopped_at, last_command + deadman - sim.control_period());  // not before the deadman
  EXPECT_TRUE(sim.controller_timed_out());
  EXPECT_TRUE(sim.arm_holding());
  // The arm stays put and the grapple keeps the stone for the next 3 s.
  const auto q = sim.joint_positions();
  const dm::Vector3 stone_at = sim.stone_pose(plan->stone).translation();
  sim.run_for(dh::from_seconds(3.0));
  EXPECT_EQ(sim.joint_positions(), q);
  EXPECT_EQ(sim.held_stone(), plan->stone);
  EXPECT_LT((sim.stone_pose(plan->stone).translation() - stone_at).norm(), 1e-6);
  // The machine reports the tripped deadman in MACHINE_STATUS.
  c.cycle(sim.now(), false);
  EXPECT_TRUE(c.status(sim.now()).controller_timeout);
}

TEST(SimDeadman, MachineHeartbeatStopsDriverReportsCommunicationLoss) {
  dh::InprocNetwork net;
  auto machine_bus = net.open("can");
  auto controller_bus = net.open("can");
  ds::HeapSimConfig cfg;
  cfg.lidars_enabled = false;
  ds::HeapSimulator sim(ds::testing::small_site(2), machine(), dbc(), *machine_bus, cfg);
  dh::HeapDriverConfig dc;
  dc.joint_limits = machine().joint_limits();
  dc.protocol = dh::ProtocolConfig::from_dbc(dbc());
  dh::HeapCanDriver driver(*controller_bus, dbc(), dc);
  ASSERT_TRUE(driver.configure(sim.now()));
  for (int i = 0; i < 20; ++i) {  // 200 ms of normal traffic
    sim.step();
    driver.update(sim.now());
  }
  ASSERT_TRUE(driver.activate(sim.now()));
  ASSERT_FALSE(driver.fault_flags().communication_lost);
  ASSERT_TRUE(driver.joint_state().valid);

  sim.faults().machine_silent = true;  // the machine's last frames went out at sim.now()
  const dh::Time last_frame = sim.now();
  const dh::Duration cycle =
      std::chrono::milliseconds(dbc().message("MACHINE_HEARTBEAT").cycle_time_ms);
  const dh::Time bound = last_frame + dc.protocol.deadman + cycle;
  dh::Time lost_at{0};
  while (sim.now() <= bound + sim.control_period()) {  // t += 10 ms
    sim.step();
    driver.update(sim.now());
    if (driver.fault_flags().communication_lost && lost_at == dh::Time{0}) lost_at = sim.now();
  }
  ASSERT_NE(lost_at, dh::Time{0}) << "driver never reported communication loss";
  EXPECT_LE(lost_at, bound);
  EXPECT_GT(lost_at, last_frame + dc.protocol.deadman - sim.control_period());
  EXPECT_EQ(driver.lifecycle_state(), dh::LifecycleState::kFault);
}
