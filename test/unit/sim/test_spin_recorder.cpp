// record_spin_scan on the simulated HEAP: grasp a stone, spin it in front of the LiDARs, and
// reconstruct it from the simulator's own VLP-16 packets; the mesh is checked against the
// simulator's ground truth (label long: a minute of simulated machine time).
#include "drystone/sim/spin_recorder.hpp"

#include "drystone/hal/inproc_bus.hpp"
#include "drystone/perception/reconstruction.hpp"
#include "drystone/perception/testing/surface_distance.hpp"
#include "sim_test_support.hpp"

#include <gtest/gtest.h>

#include <cstdio>

namespace ds = drystone::sim;
namespace dm = drystone::model;
namespace dh = drystone::hal;
namespace dp = drystone::perception;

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
  explicit Rig(bool lidars = true) : machine_bus(net.open("can")), controller_bus(net.open("can")) {
    ds::HeapSimConfig cfg;
    cfg.seed = 3;
    cfg.lidars_enabled = lidars;
    sim = std::make_unique<ds::HeapSimulator>(ds::testing::small_site(6), machine(), dbc(),
                                              *machine_bus, cfg);
    controller = std::make_unique<ds::testing::TestController>(*controller_bus, dbc());
    controller->start(sim->now());
  }
  // Grasps the lightest reachable stone and lifts it 1 m (as test_heap_simulator does).
  bool grasp_and_lift() {
    std::vector<dm::Transform> poses;
    std::vector<dm::Vector3> extents;
    for (std::size_t i = 0; i < sim->stone_count(); ++i) {
      poses.push_back(sim->stone_pose(i));
      extents.push_back(sim->stone(i).extents());
    }
    const auto p = ds::testing::plan_grasp(machine(), sim->site_T_base(), poses, extents,
                                           sim->joint_positions());
    if (!p) return false;
    controller->grapple_command = {dh::GrappleMode::kOpen, p->open_m, 0.0};
    if (!ds::testing::drive_to(*sim, *controller, p->above, 20.0)) return false;
    ds::testing::hold_for(*sim, *controller, 1.0);
    if (!ds::testing::drive_to(*sim, *controller, p->at, 10.0)) return false;
    controller->grapple_command = {dh::GrappleMode::kClose, 0.0, 30e6};
    const dh::Time end = sim->now() + dh::from_seconds(6.0);
    while (sim->now() < end && !sim->grapple_holding()) {
      controller->cycle(sim->now());
      sim->step();
    }
    if (sim->held_stone() != p->stone) return false;
    return ds::testing::drive_to(*sim, *controller, p->lifted, 10.0);
  }
  dh::InprocNetwork net;
  std::unique_ptr<dh::InprocBus> machine_bus, controller_bus;
  std::unique_ptr<ds::HeapSimulator> sim;
  std::unique_ptr<ds::testing::TestController> controller;
};

TEST(SpinRecorder, WithoutAHeldStoneSaysSo) {
  Rig rig(false);
  const auto rec = ds::record_spin_scan(*rig.sim, *rig.controller_bus, dbc());
  EXPECT_EQ(rec.status, ds::SpinRecordingStatus::kNotHolding);
  EXPECT_TRUE(rec.scans.empty());
  EXPECT_FALSE(rec.message.empty());
}

TEST(SpinRecorder, HeldStoneIsReconstructedFromTheSimulatorsOwnScans) {
  Rig rig;
  ASSERT_TRUE(rig.grasp_and_lift());
  const std::size_t held = *rig.sim->held_stone();
  const auto rec = ds::record_spin_scan(*rig.sim, *rig.controller_bus, dbc());
  ASSERT_EQ(rec.status, ds::SpinRecordingStatus::kOk) << rec.message;
  ASSERT_TRUE(rig.sim->grapple_holding());
  EXPECT_EQ(rec.stone, held);
  EXPECT_FALSE(rec.grapple_geometry.empty());
  std::printf("MEASURE spin recording: %s, %.1f s simulated\n", rec.message.c_str(),
              rec.simulated_s);

  const auto r = dp::reconstruct_held_stone(rec.scans, rec.grapple_geometry, "held");
  ASSERT_EQ(r.status, dp::ReconstructionStatus::kOk) << r.message;
  ASSERT_TRUE(r.stone.has_value());
  EXPECT_TRUE(dm::analyze_mesh(r.stone->mesh).is_valid_solid());
  // Ground truth: the simulator's stone where the grapple holds it (rigidly, in the grapple frame).
  const auto& truth = rig.sim->stone(held);
  const dm::Transform grapple_T_stone =
      rig.sim->site_T_grapple().inverse() * rig.sim->stone_pose(held);
  const double volume_error =
      std::abs(r.stone->mass_properties.volume / truth.mass_properties.volume - 1.0);
  const double distance = dp::testing::mean_surface_distance(
      r.mesh_grapple, truth.mesh.transformed(grapple_T_stone), 20000);
  std::printf(
      "MEASURE sim reconstruction %s %.0f kg: %s; mean surface distance %.4f m, volume error "
      "%.2f%%\n",
      truth.id.c_str(), truth.mass(), r.message.c_str(), distance, 100.0 * volume_error);
  EXPECT_LE(distance, 0.02);
  EXPECT_LE(volume_error, 0.05);
  // The same scans trimmed under the jaws too (trim_keep_near_grapple_m 0), for comparison.
  dp::ReconstructionParams trim_all;
  trim_all.trim_keep_near_grapple_m = 0.0;
  const auto all = dp::reconstruct_held_stone(rec.scans, rec.grapple_geometry, "held", trim_all);
  if (all.stone)
    std::printf("MEASURE the same trimmed under the jaws too: volume error %.2f%%\n",
                100.0 * (all.stone->mass_properties.volume / truth.mass_properties.volume - 1.0));

  // A station out of reach is a clear status, and the stone stays in the grapple.
  ds::SpinRecordingPlan far;
  far.reach_m = 30.0;
  const auto bad = ds::record_spin_scan(*rig.sim, *rig.controller_bus, dbc(), far);
  EXPECT_EQ(bad.status, ds::SpinRecordingStatus::kUnreachable) << bad.message;
  EXPECT_TRUE(bad.scans.empty());
  EXPECT_TRUE(rig.sim->grapple_holding());
}

}  // namespace
