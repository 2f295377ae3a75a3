// The simulated HEAP in-process: frames from start-up without a controller, joints tracking
// commands within the model's dynamics, a real grip (close on a stone, lift, it rises), the
// slip fault, flipping a stone, and determinism for a seed.
#include "drystone/sim/heap_simulator.hpp"

#include "drystone/hal/inproc_bus.hpp"
#include "sim_test_support.hpp"

#include <gtest/gtest.h>

#include <map>

namespace ds = drystone::sim;
namespace dm = drystone::model;
namespace dh = drystone::hal;
using ds::testing::TestController;

namespace {

const dm::MachineModel& machine() {
  static const dm::MachineModel m = dm::MachineModel::load(dm::default_machine_urdf_path());
  return m;
}
const dh::Dbc& dbc() {
  static const dh::Dbc d = dh::Dbc::from_file(dh::default_heap_dbc_path());
  return d;
}

struct Rig {
  explicit Rig(int stones = 6, std::uint64_t seed = 0, bool lidars = false)
      : net(), machine_bus(net.open("can")), controller_bus(net.open("can")) {
    ds::HeapSimConfig cfg;
    cfg.seed = seed;
    cfg.lidars_enabled = lidars;
    sim = std::make_unique<ds::HeapSimulator>(ds::testing::small_site(stones), machine(), dbc(),
                                              *machine_bus, cfg);
    controller = std::make_unique<TestController>(*controller_bus, dbc());
    controller->start(sim->now());
  }
  ds::testing::GraspPlan plan() {
    std::vector<dm::Transform> poses;
    std::vector<dm::Vector3> extents;
    for (std::size_t i = 0; i < sim->stone_count(); ++i) {
      poses.push_back(sim->stone_pose(i));
      extents.push_back(sim->stone(i).extents());
    }
    auto p = ds::testing::plan_grasp(machine(), sim->site_T_base(), poses, extents,
                                     sim->joint_positions());
    EXPECT_TRUE(p.has_value()) << "no reachable stone";
    return p.value_or(ds::testing::GraspPlan{});
  }
  // Opens, moves above, descends, closes; returns whether the grapple holds the planned stone.
  bool grasp(const ds::testing::GraspPlan& p) {
    controller->grapple_command = {dh::GrappleMode::kOpen, p.open_m, 0.0};
    EXPECT_TRUE(ds::testing::drive_to(*sim, *controller, p.above, 20.0)) << "above";
    ds::testing::hold_for(*sim, *controller, 1.0);  // jaws finish opening
    EXPECT_TRUE(ds::testing::drive_to(*sim, *controller, p.at, 10.0)) << "at";
    controller->grapple_command = {dh::GrappleMode::kClose, 0.0, 30e6};
    const dh::Time end = sim->now() + dh::from_seconds(6.0);
    while (sim->now() < end && !sim->grapple_holding()) {
      controller->cycle(sim->now());
      sim->step();
    }
    return sim->held_stone() == p.stone;
  }
  dh::InprocNetwork net;
  std::unique_ptr<dh::InprocBus> machine_bus, controller_bus;
  std::unique_ptr<ds::HeapSimulator> sim;
  std::unique_ptr<TestController> controller;
};

}  // namespace

TEST(HeapSimulator, SendsEveryPeriodicFrameFromStartUpWithoutController) {
  Rig rig(2);
  rig.sim->run_for(dh::from_seconds(1.0));
  std::map<std::uint32_t, int> count;
  dh::CanFrame f;
  while (rig.controller_bus->receive(f) == dh::IoStatus::Ok) ++count[f.id];
  for (const auto& m : dbc().messages()) {
    if (m.sender != "MACHINE" || m.cycle_time_ms == 0) continue;
    EXPECT_NEAR(count[m.id], 1000 / m.cycle_time_ms, 2) << m.name;
  }
  EXPECT_TRUE(rig.sim->controller_timed_out());
  EXPECT_TRUE(rig.sim->arm_holding());
}

TEST(HeapSimulator, StonesRestAtTheirStagingPosesAfterStartUp) {
  Rig rig(6);
  for (std::size_t i = 0; i < rig.sim->stone_count(); ++i) {
    const dm::Vector3 p = rig.sim->stone_pose(i).translation();
    const double ground = rig.sim->terrain().height_at(p.x(), p.y());
    EXPECT_GT(p.z(), ground) << i;
    EXPECT_LT(p.z(), ground + rig.sim->stone(i).extents().z()) << i;
  }
}

TEST(HeapSimulator, JointsTrackVelocityCommandsWithinTheModelDynamics) {
  Rig rig(2);
  auto& c = *rig.controller;
  c.arm_command.mode = dh::JointCommandMode::kVelocity;
  c.arm_command.setpoint = {0.5, -0.2, 0.3, 0.4, 0.5, 0.3, 0.6};
  ds::testing::hold_for(*rig.sim, c, 2.0);
  const auto v = rig.sim->joint_velocities();
  for (std::size_t i = 0; i < dm::kJointCount; ++i)
    EXPECT_NEAR(v[i], c.arm_command.setpoint[i], 1e-3) << i;
  // The controller sees the same state over CAN (within the DBC's 1e-4 resolution).
  const auto js = c.joints(rig.sim->now());
  ASSERT_TRUE(js.valid);
  for (std::size_t i = 0; i < dm::kJointCount; ++i) EXPECT_NEAR(js.velocity[i], v[i], 2e-4) << i;
}

TEST(HeapSimulator, GripsLiftsAndReleasesAStone) {
  Rig rig(6);
  const auto plan = rig.plan();
  const double z0 = rig.sim->stone_pose(plan.stone).translation().z();
  ASSERT_TRUE(rig.grasp(plan));
  ds::testing::hold_for(*rig.sim, *rig.controller, 0.05);  // the next GRAPPLE_STATE reports it
  EXPECT_TRUE(rig.controller->grapple(rig.sim->now()).holding);
  ASSERT_TRUE(ds::testing::drive_to(*rig.sim, *rig.controller, plan.lifted, 10.0));
  const double z1 = rig.sim->stone_pose(plan.stone).translation().z();
  EXPECT_GT(z1 - z0, 0.9);
  EXPECT_TRUE(rig.sim->grapple_holding());
  // Open: the stone falls and settles on the ground.
  rig.controller->grapple_command = {dh::GrappleMode::kOpen, 1.6, 0.0};
  ds::testing::hold_for(*rig.sim, *rig.controller, 3.0);
  EXPECT_FALSE(rig.sim->grapple_holding());
  EXPECT_LT(rig.sim->stone_pose(plan.stone).translation().z(), z0 + 0.3);
  EXPECT_EQ(rig.sim->counters().releases, 1u);
}

TEST(HeapSimulator, TheWristForceSensorReadsTheHeldStonesWeightAndItsSupport) {
  // GRAPPLE_LOAD: empty jaws in free air read nothing; the lifted stone reads its weight; set
  // back down with the jaws 3 cm lower than where they picked it, the ground takes the weight
  // and pushes back. (The closing jaws lift the stone off its rest by a few mm and the arm
  // stops about 1.4 cm above the commanded pose with the stone in the jaws, so 1 cm lower would
  // only touch the rigid ground.)
  Rig rig(6);
  const auto plan = rig.plan();
  const dm::Transform base_T_stone =
      rig.sim->site_T_base().inverse() * rig.sim->stone_pose(plan.stone);
  const double weight = rig.sim->stone(plan.stone).mass() * 9.81;
  ASSERT_TRUE(ds::testing::drive_to(*rig.sim, *rig.controller, plan.above, 20.0));
  ds::testing::hold_for(*rig.sim, *rig.controller, 0.1);
  dh::GrappleState g = rig.controller->grapple(rig.sim->now());
  ASSERT_TRUE(g.load_valid);
  EXPECT_LT(g.load_N.norm(), 1.0);
  ASSERT_TRUE(rig.grasp(plan));
  ASSERT_TRUE(ds::testing::drive_to(*rig.sim, *rig.controller, plan.lifted, 10.0));
  ds::testing::hold_for(*rig.sim, *rig.controller, 0.2);
  g = rig.controller->grapple(rig.sim->now());
  ASSERT_TRUE(g.load_valid);
  EXPECT_NEAR(g.load_N.norm(), weight, 0.02 * weight);
  const dh::Time stamp = g.stamp;
  const Eigen::Vector3d free_load = g.load_N;
  const auto pressed =
      ds::testing::grapple_ik(machine(), base_T_stone.translation() + dm::Vector3(0, 0, 0.02),
                              base_T_stone.linear().col(1), plan.at);
  ASSERT_TRUE(pressed.has_value());
  ds::testing::drive_to(*rig.sim, *rig.controller, *pressed, 10.0);
  ds::testing::hold_for(*rig.sim, *rig.controller, 0.2);
  g = rig.controller->grapple(rig.sim->now());
  ASSERT_TRUE(g.load_valid);
  EXPECT_GT(g.stamp, stamp);
  EXPECT_GT((g.load_N - free_load).norm(), 0.9 * weight) << g.load_N.transpose();
}

TEST(HeapSimulator, ReportsTheStonesTheGrappleTouchesAndNeverTheHeldOne) {
  // The ground truth behind `drystone simulate`'s collision figures: nothing while the open
  // jaws hang above the stone; the stone being gripped while the jaws close on it; nothing once
  // it is held and lifted clear (the held stone itself is never a contact).
  Rig rig(6);
  const auto plan = rig.plan();
  ASSERT_TRUE(ds::testing::drive_to(*rig.sim, *rig.controller, plan.above, 20.0));
  ds::testing::hold_for(*rig.sim, *rig.controller, 0.1);
  EXPECT_TRUE(rig.sim->machine_contacts().empty());
  rig.controller->grapple_command = {dh::GrappleMode::kOpen, plan.open_m, 0.0};
  ds::testing::hold_for(*rig.sim, *rig.controller, 1.0);
  ASSERT_TRUE(ds::testing::drive_to(*rig.sim, *rig.controller, plan.at, 10.0));
  rig.controller->grapple_command = {dh::GrappleMode::kClose, 0.0, 30e6};
  double force_on_target_N = 0.0;
  const dh::Time end = rig.sim->now() + dh::from_seconds(6.0);
  while (rig.sim->now() < end && !rig.sim->grapple_holding()) {
    rig.controller->cycle(rig.sim->now());
    rig.sim->step();
    for (const auto& c : rig.sim->machine_contacts()) {
      EXPECT_FALSE(c.by_held_stone);
      if (c.stone == plan.stone)
        force_on_target_N = std::max(force_on_target_N, c.max_normal_force_N);
    }
  }
  ASSERT_EQ(rig.sim->held_stone(), plan.stone);
  EXPECT_GT(force_on_target_N, 1000.0);  // the grip force squeezes it
  ASSERT_TRUE(ds::testing::drive_to(*rig.sim, *rig.controller, plan.lifted, 10.0));
  ds::testing::hold_for(*rig.sim, *rig.controller, 0.2);
  EXPECT_TRUE(rig.sim->machine_contacts().empty());
}

TEST(HeapSimulator, OpeningTheJawsLetsTheStoneGoWithoutThrowingIt) {
  // Gripped where it lies and let go again without moving the arm: the jaws open off it and the
  // stone stays where it is (the squeeze of the grip is not a spring that throws it).
  Rig rig(6);
  const auto plan = rig.plan();
  ASSERT_TRUE(rig.grasp(plan));
  const dm::Transform gripped = rig.sim->stone_pose(plan.stone);
  rig.controller->grapple_command = {dh::GrappleMode::kOpen, plan.open_m, 0.0};
  double max_force_N = 0.0;
  const dh::Time end = rig.sim->now() + dh::from_seconds(3.0);
  while (rig.sim->now() < end) {
    rig.controller->cycle(rig.sim->now());
    rig.sim->step();
    for (const auto& c : rig.sim->machine_contacts())
      if (c.stone == plan.stone) max_force_N = std::max(max_force_N, c.max_normal_force_N);
  }
  ASSERT_FALSE(rig.sim->grapple_holding());
  const dm::Transform after = rig.sim->stone_pose(plan.stone);
  EXPECT_LT((after.translation() - gripped.translation()).norm(), 0.01);
  // The grip lifts the stone a few mm off its rest; let go, it seats again on the rigid ground's
  // high points, tilting by up to about 1.3 degrees.
  EXPECT_LT(Eigen::AngleAxisd(after.linear() * gripped.linear().transpose()).angle(), 0.035);
  EXPECT_LT(max_force_N, 5000.0);  // the jaws come off it, they do not shove it
}

TEST(HeapSimulator, SlipFaultDropsTheHeldStone) {
  Rig rig(6);
  const auto plan = rig.plan();
  ASSERT_TRUE(rig.grasp(plan));
  ASSERT_TRUE(ds::testing::drive_to(*rig.sim, *rig.controller, plan.lifted, 10.0));
  rig.sim->faults().slip = true;
  ds::testing::hold_for(*rig.sim, *rig.controller, 2.0);
  EXPECT_FALSE(rig.sim->grapple_holding());
  EXPECT_FALSE(rig.controller->grapple(rig.sim->now()).holding);
  EXPECT_EQ(rig.sim->counters().slips, 1u);
}

TEST(HeapSimulator, FlipStoneTurnsItOverWhereItLies) {
  Rig rig(4);
  const dm::Transform before = rig.sim->stone_pose(1);
  ASSERT_TRUE(rig.sim->flip_stone(1));
  EXPECT_FALSE(rig.sim->flip_stone(99));
  rig.sim->run_for(dh::from_seconds(3.0));
  const dm::Transform after = rig.sim->stone_pose(1);
  EXPECT_LT(before.linear().col(2).dot(after.linear().col(2)), -0.8);  // upside down
  EXPECT_LT((after.translation() - before.translation()).head<2>().norm(), 0.3);
}

TEST(HeapSimulator, FlipStoneOntoAFaceLaysThatSideDown) {
  // The operator is asked to "put face -y down": after the flip and settling that side of the
  // stone points down (within the tilt a resting stone keeps). Checked on the sides stone 1 rests
  // on (the flat +-z sides and -y; laid on +y it rolls over, 0.58 m, as a real stone would).
  for (const dm::Vector3& face :
       {dm::Vector3(0, 0, -1), dm::Vector3(0, 0, 1), dm::Vector3(0, -1, 0)}) {
    Rig rig(4);
    const dm::Transform before = rig.sim->stone_pose(1);
    ASSERT_TRUE(rig.sim->flip_stone(1, face));
    rig.sim->run_for(dh::from_seconds(3.0));
    const dm::Transform after = rig.sim->stone_pose(1);
    EXPECT_LT((after.linear() * face).z(), -0.8) << "face " << face.transpose();
    EXPECT_LT((after.translation() - before.translation()).head<2>().norm(), 0.3);
  }
}

TEST(HeapSimulator, DeterministicForASeed) {
  auto run = [](std::uint64_t seed) {
    Rig rig(4, seed, true);
    std::vector<ds::Vlp16Bytes> packets;
    rig.sim->set_lidar_sink([&](std::size_t, const ds::Vlp16Bytes& p) { packets.push_back(p); });
    rig.controller->arm_command.setpoint = {0.4, 0.0, 0.2, 0.3, 0.0, 0.0, 0.5};
    ds::testing::hold_for(*rig.sim, *rig.controller, 1.0);
    return std::make_pair(rig.sim->joint_positions(), packets);
  };
  const auto a = run(5), b = run(5), c = run(6);
  EXPECT_EQ(a.first, b.first);
  EXPECT_EQ(a.second, b.second);
  EXPECT_NE(a.second, c.second);
  EXPECT_GT(a.second.size(), 700u);  // ~754 packets/s per sensor
}

TEST(HeapSimulator, TwoLidarsAndACabinSlewCoverAStonesSurface) {
  Rig rig(4, 0, true);
  std::vector<dm::Vector3> cloud;
  rig.sim->set_lidar_sink([&](std::size_t s, const ds::Vlp16Bytes& bytes) {
    ds::Vlp16Packet p;
    ASSERT_TRUE(ds::decode_vlp16_packet(bytes, p).ok());
    std::vector<dh::LidarPoint> pts;
    ds::vlp16_points(p, pts);
    const dm::Transform site_T_sensor = rig.sim->site_T_sensor(s);  // end of the 10 ms step
    for (const auto& q : pts) cloud.push_back(site_T_sensor * dm::Vector3(q.x, q.y, q.z));
  });
  rig.controller->arm_command.setpoint[0] = 1.0;  // one full cabin turn
  ds::testing::hold_for(*rig.sim, *rig.controller, 2 * M_PI / 1.0 + 1.0);
  // The upper half of every stone is seen except its far side, which no roof-mounted sensor
  // can see from one machine position (measured: 67-90 % of the upper-half vertices).
  for (std::size_t i = 0; i < rig.sim->stone_count(); ++i) {
    const dm::Transform pose = rig.sim->stone_pose(i);
    std::size_t upper = 0, seen = 0;
    for (const auto& v : rig.sim->stone(i).mesh.vertices) {
      const dm::Vector3 p = pose * v;
      if (p.z() < pose.translation().z()) continue;
      ++upper;
      for (const auto& c : cloud) {
        if ((c - p).squaredNorm() < 0.12 * 0.12) {
          ++seen;
          break;
        }
      }
    }
    EXPECT_GT(double(seen) / double(upper), 0.55) << rig.sim->stone(i).id;
  }
}
