// record_spin_scan on the simulated HEAP: grasp a stone, spin it in front of the LiDARs, and
// reconstruct it from the simulator's own VLP-16 packets; the mesh is checked against the
// simulator's ground truth (label long: a minute of simulated machine time).
#include "drystone/sim/spin_recorder.hpp"

#include "drystone/hal/inproc_bus.hpp"
#include "drystone/perception/reconstruction.hpp"
#include "drystone/perception/testing/surface_distance.hpp"
#include "sim_test_support.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cstdio>
#include <optional>
#include <vector>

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
  explicit Rig(bool lidars = true, std::optional<std::size_t> only_stone = std::nullopt)
      : only(only_stone), machine_bus(net.open("can")), controller_bus(net.open("can")) {
    ds::HeapSimConfig cfg;
    cfg.seed = 3;
    cfg.lidars_enabled = lidars;
    sim = std::make_unique<ds::HeapSimulator>(ds::testing::small_site(6), machine(), dbc(),
                                              *machine_bus, cfg);
    controller = std::make_unique<ds::testing::TestController>(*controller_bus, dbc());
    controller->start(sim->now());
  }
  // Grasps the lightest reachable stone (or the one asked for) and lifts it 1 m (as
  // test_heap_simulator does).
  bool grasp_and_lift() {
    std::vector<dm::Transform> poses;
    std::vector<dm::Vector3> extents;
    std::vector<std::size_t> index;
    for (std::size_t i = 0; i < sim->stone_count(); ++i) {
      if (only && i != *only) continue;
      poses.push_back(sim->stone_pose(i));
      extents.push_back(sim->stone(i).extents());
      index.push_back(i);
    }
    auto p = ds::testing::plan_grasp(machine(), sim->site_T_base(), poses, extents,
                                     sim->joint_positions());
    if (!p) return false;
    p->stone = index[p->stone];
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
  std::optional<std::size_t> only;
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

// Local shape, not only the mean: the planner rests stones on each other's surfaces, so a patch a
// few centimetres off (under the jaw pads, where the self filter leaves no returns) decides
// whether a placed stone holds. Every stone of the small site, its true surface against the
// reconstruction: the share of it more than 2 cm off, overall and near the jaws, with
// project_onto_grapple and trim_distance_m 0.06 (not the defaults: see params.hpp), and for
// comparison with the defaults.
TEST(SpinRecorder, EveryStoneHoldsItsLocalShapeUnderTheJawsToo) {
  const std::size_t stones = 6;
  std::size_t measured = 0;
  for (std::size_t k = 0; k < stones; ++k) {
    Rig rig(true, k);
    if (!rig.grasp_and_lift()) {
      std::printf("MEASURE local shape stone %zu: not grasped by the test's simple grasp\n", k);
      continue;
    }
    const auto rec = ds::record_spin_scan(*rig.sim, *rig.controller_bus, dbc());
    ASSERT_EQ(rec.status, ds::SpinRecordingStatus::kOk) << rec.message;
    // As `drystone simulate` reconstructs (SimWorldService: larger holes filled, more depths).
    dp::ReconstructionParams params;
    params.max_hole_edges = 96;
    params.poisson_retry_depths = {8, 6, 9};
    dp::ReconstructionParams radial_trim = params;  // the defaults: radial trim at 0.03 m
    params.project_onto_grapple = true;
    params.trim_distance_m = 0.06;
    const auto r = dp::reconstruct_held_stone(rec.scans, rec.grapple_geometry, "held", params);
    ASSERT_EQ(r.status, dp::ReconstructionStatus::kOk) << r.message;
    const auto old =
        dp::reconstruct_held_stone(rec.scans, rec.grapple_geometry, "held", radial_trim);
    const auto& truth = rig.sim->stone(k);
    const dm::Transform grapple_T_stone =
        rig.sim->site_T_grapple().inverse() * rig.sim->stone_pose(k);
    const dm::TriangleMesh true_mesh = truth.mesh.transformed(grapple_T_stone);
    const auto deviations = [&](const dm::TriangleMesh& reconstruction, std::vector<double>& all,
                                std::vector<double>& near_jaws) {
      const dp::testing::SurfaceDistance to_reconstruction(reconstruction);
      for (const auto& v : true_mesh.vertices) {
        const double d = to_reconstruction.distance(v);
        all.push_back(d);
        if (std::any_of(rec.grapple_geometry.begin(), rec.grapple_geometry.end(),
                        [&](const dp::ConvexPolytope& g) { return g.contains(v, 0.08); }))
          near_jaws.push_back(d);
      }
    };
    std::vector<double> all, near_jaws, old_all, old_near_jaws;
    deviations(r.mesh_grapple, all, near_jaws);
    if (old.status == dp::ReconstructionStatus::kOk)
      deviations(old.mesh_grapple, old_all, old_near_jaws);
    const auto share_over = [](const std::vector<double>& d, double limit) {
      if (d.empty()) return 0.0;
      return double(std::count_if(d.begin(), d.end(), [&](double x) { return x > limit; })) /
             double(d.size());
    };
    const auto quantile = [](std::vector<double> d, double q) {
      if (d.empty()) return 0.0;
      std::sort(d.begin(), d.end());
      return d[std::min(d.size() - 1, std::size_t(q * double(d.size())))];
    };
    const double volume_error =
        r.stone->mass_properties.volume / truth.mass_properties.volume - 1.0;
    std::printf(
        "MEASURE local shape %s %.0f kg: over 2 cm %.1f %% (near the jaws %.1f %% of %zu "
        "vertices), p95 %.4f m, max %.4f m (near the jaws %.4f m), volume %+.2f %%, %zu "
        "vertices inside the grapple\n",
        truth.id.c_str(), truth.mass(), 100.0 * share_over(all, 0.02),
        100.0 * share_over(near_jaws, 0.02), near_jaws.size(), quantile(all, 0.95),
        quantile(all, 1.0), quantile(near_jaws, 1.0), 100.0 * volume_error,
        r.vertices_inside_grapple);
    std::printf(
        "MEASURE   trimmed radially instead (%s): over 2 cm %.1f %% (near the jaws %.1f %%), p95 "
        "%.4f m, max %.4f m (near the jaws %.4f m); %zu vertices inside, deepest %.3f m\n",
        dp::to_string(old.status), 100.0 * share_over(old_all, 0.02),
        100.0 * share_over(old_near_jaws, 0.02), quantile(old_all, 0.95), quantile(old_all, 1.0),
        quantile(old_near_jaws, 1.0), old.vertices_inside_grapple, old.deepest_inside_grapple_m);
    // Measured: at most 0.2 % over 2 cm, 2.8 cm at most (trimmed radially at 0.03 m before:
    // up to 5.2 % and 7.2 cm).
    EXPECT_LE(share_over(all, 0.02), 0.01) << truth.id;
    EXPECT_LE(quantile(all, 1.0), 0.035) << truth.id;
    ++measured;
  }
  EXPECT_GE(measured, stones / 2) << "too few stones grasped to measure";
}
