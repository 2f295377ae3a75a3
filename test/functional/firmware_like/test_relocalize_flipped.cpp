// SimWorldService::relocalize_stone on the simulated VLP-16s (issue 7, paper 3.2), without the
// runtime and the planners' choices: on the simulated HEAP (paper-wall site, 2 stones, seeded) a
// stone is turned over sim-side (the side -y down) and left to settle; the cabin, commanded over
// CAN through the HEAP driver, then sweeps lidar_right's vertical fan across it (+-0.35 rad about
// the slew at which the fan passes where the stone lay, as MotionGoal::kScanSweep does) with the
// returns recorded; relocalize_stone must find the stone by multi-start ICP, starting from where
// it lay before the flip, within 5 cm / 5 deg of the simulator's pose, and the services must then
// believe that estimate (not the truth) for it; asked for 1.3 m from where it lies, it is found
// among the sweep's detections; a stone next to it that the services believe 6 cm off is found
// where it lies on the same sweep. A flip request where no stone lies (a fixed scan of empty
// ground) gives kNotFound and leaves the estimate as it was. This test's thread is the simulation
// loop (lockstep, as in `drystone simulate`; simulated time, no sleeps).
#include <gtest/gtest.h>

#include <atomic>
#include <cmath>
#include <thread>

#include "drystone/firmware_like/sim_lidar.hpp"
#include "drystone/firmware_like/sim_services.hpp"
#include "drystone/hal/dbc.hpp"
#include "drystone/hal/heap_can_driver.hpp"
#include "drystone/hal/inproc_bus.hpp"
#include "drystone/model/machine_model.hpp"
#include "drystone/model/site.hpp"
#include "drystone/sim/heap_simulator.hpp"

namespace dfl = drystone::firmware_like;
namespace model = drystone::model;
namespace sim = drystone::sim;
namespace hal = drystone::hal;
namespace tasks = drystone::tasks;

namespace {

double angle_deg(const model::Transform& a, const model::Transform& b) {
  return Eigen::AngleAxisd(a.linear().transpose() * b.linear()).angle() * 180.0 / M_PI;
}

const model::SensorMount& lidar_right(const model::MachineModel& machine) {
  for (const auto& m : machine.sensor_mounts())
    if (m.name == "lidar_right") return m;
  throw std::runtime_error("no lidar_right");
}

// Elevation (rad) of a site point above lidar_right's fan plane at cabin slew `slew`.
double fan_elevation(const model::MachineModel& machine, const model::Transform& site_T_base,
                     double slew, const model::Vector3& p_site) {
  const model::Vector3 p =
      (site_T_base * machine.base_T_sensor(lidar_right(machine), slew)).inverse(Eigen::Isometry) *
      p_site;
  return std::atan2(p.z(), std::hypot(p.x(), p.y()));
}

// The slew in (-pi, pi] nearest 0 at which the fan passes through p (0.1 deg steps).
double slew_towards(const model::MachineModel& machine, const model::Transform& site_T_base,
                    const model::Vector3& p) {
  double best = 0.0, best_e = 1e9;
  for (int k = -1800; k <= 1800; ++k) {
    const double s = k * M_PI / 1800.0;
    const double e = std::abs(fan_elevation(machine, site_T_base, s, p));
    if (e < best_e - 1e-9 || (std::abs(e - best_e) < 1e-9 && std::abs(s) < std::abs(best)))
      best = s, best_e = e;
  }
  return best;
}

struct Rig {
  model::SiteSpec site;
  model::MachineModel machine;
  hal::Dbc dbc;
  model::Heightfield terrain;
  hal::InprocNetwork net;
  std::unique_ptr<hal::CanBus> bus, controller_bus;
  std::unique_ptr<sim::HeapSimulator> heap;
  std::unique_ptr<hal::HeapCanDriver> driver;
  model::JointVector setpoint{};
  std::unique_ptr<dfl::SimLidarFeed> lidar;
  std::unique_ptr<dfl::SimGroundTruth> truth;
  std::unique_ptr<dfl::SimWorldService> world;

  Rig()
      : site(load()),
        machine(model::MachineModel::load(model::default_machine_urdf_path())),
        dbc(hal::Dbc::from_file(hal::default_heap_dbc_path())),
        terrain(model::build_terrain(site.terrain)) {}

  static model::SiteSpec load() {
    auto s = model::load_site(std::string(DRYSTONE_SOURCE_DIR) + "/config/sites/paper-wall.yaml");
    s.inventory.count = 2;
    return s;
  }

  void start(double slew) {
    sim::HeapSimConfig config;
    config.seed = site.inventory.seed;
    config.initial_joints[model::index(model::JointId::kCabinSlew)] = slew;
    driver.reset();
    heap.reset();
    bus = net.open("can");
    controller_bus = net.open("can");
    heap = std::make_unique<sim::HeapSimulator>(site, machine, dbc, *bus, config);
    hal::HeapDriverConfig dc;
    dc.joint_limits = machine.joint_limits();
    dc.protocol = hal::ProtocolConfig::from_dbc(dbc);
    driver = std::make_unique<hal::HeapCanDriver>(*controller_bus, dbc, dc);
    lidar = std::make_unique<dfl::SimLidarFeed>(machine, site.machine.site_T_base());
    heap->set_lidars_active(false);
    heap->set_lidar_sink(
        [this](std::size_t sensor, const sim::Vlp16Bytes& p) { lidar->add_packet(sensor, p); });
    std::vector<model::Stone> stones;
    for (std::size_t i = 0; i < heap->stone_count(); ++i) stones.push_back(heap->stone(i));
    truth = std::make_unique<dfl::SimGroundTruth>(stones);
    publish();
    world = std::make_unique<dfl::SimWorldService>(*truth, site, terrain);
    world->use_lidar(*lidar, machine, site.machine.site_T_base());
  }
  void publish() {
    dfl::SimGroundTruth::Snapshot s;
    for (std::size_t i = 0; i < heap->stone_count(); ++i)
      s.site_T_stone.push_back(heap->stone_pose(i));
    s.held = heap->held_stone();
    s.site_T_grapple = heap->site_T_grapple();
    truth->publish(std::move(s));
  }
  // One 20 ms control cycle: two simulator steps, then the driver holds `setpoint`.
  void step() {
    for (int k = 0; k < 2; ++k) {
      heap->set_lidars_active(lidar->scan_wanted() || lidar->recording());
      heap->step();
      lidar->end_step(heap->now(), heap->joint_positions(), heap->grapple_opening());
    }
    publish();
    driver->update(heap->now());
    if (driver->lifecycle_state() == hal::LifecycleState::kActive)
      (void)driver->command_joints({hal::JointCommandMode::kPosition, setpoint}, heap->now());
  }
  bool activate() {
    for (int i = 0; i < 100; ++i) {
      step();
      if (driver->lifecycle_state() == hal::LifecycleState::kUnconfigured &&
          !driver->configure(heap->now()))
        continue;
      if (driver->activate(heap->now())) {
        setpoint = heap->joint_positions();
        return true;
      }
    }
    return false;
  }
  // The cabin alone turns from `from` to `to` (rad) at a third of its velocity limit, recorded.
  bool sweep(double from, double to) {
    const std::size_t s = model::index(model::JointId::kCabinSlew);
    const double v = machine.joint_limits()[s].max_velocity / 3.0;
    lidar->set_recording(true);
    setpoint[s] = from;
    for (int i = 0; i < 2000; ++i) {
      const double d = to - setpoint[s];
      setpoint[s] += std::copysign(std::min(std::abs(d), v * 0.02), d);
      step();
      if (std::abs(heap->joint_positions()[s] - to) < 0.01) break;
    }
    lidar->set_recording(false);
    return std::abs(heap->joint_positions()[s] - to) < 0.01;
  }
  // Runs relocalize_stone on a worker while this thread steps the simulator for its scans.
  tasks::ServiceStatus relocalize(const std::string& id) {
    return on_worker([&] { return world->relocalize_stone(id, tasks::CancellationToken{}); });
  }
  // The wall rescan (Relocalize) of the placed stones, on the last sweep.
  tasks::ServiceStatus rescan_wall() {
    return on_worker([&] { return world->relocalize("", tasks::CancellationToken{}); });
  }
  template <class Call>
  tasks::ServiceStatus on_worker(Call call) {
    std::atomic<bool> done{false};
    tasks::ServiceStatus status{tasks::ServiceStatus::kFailed};
    std::thread worker([&] {
      status = call();
      done = true;
    });
    while (!done) {
      if (lidar->scan_wanted())
        step();
      else
        std::this_thread::yield();
    }
    worker.join();
    return status;
  }
};

}  // namespace

TEST(RelocalizeFlipped, TurnedStoneIsFoundByMultiStartIcpAndBelievedThereafter) {
  Rig rig;
  rig.start(0.0);
  // The sweep's start: the cabin 0.35 rad short of the slew at which the fan passes through
  // stone 0 (a second simulator, same seed: the same stones in the same places).
  const model::Vector3 at = rig.heap->stone_pose(0).translation();
  const double slew = slew_towards(rig.machine, rig.site.machine.site_T_base(), at);
  ASSERT_LT(std::abs(fan_elevation(rig.machine, rig.site.machine.site_T_base(), slew, at)), 0.01);
  rig.start(slew - 0.35);
  ASSERT_LT((rig.heap->stone_pose(0).translation() - at).norm(), 1e-6);
  ASSERT_TRUE(rig.activate());

  const std::string id = rig.heap->stone(0).id;
  const model::Transform before = rig.heap->stone_pose(0);
  const model::Vector3 face(0.0, -1.0, 0.0);
  // What plan_grasp records with its kNeedsFlip answer: where the stone was, the side to put down.
  rig.truth->set_flip_request(0, {before, face});
  ASSERT_TRUE(rig.heap->flip_stone(0, face));
  for (int k = 0; k < 500; ++k) rig.step();  // 5 s: it drops and settles
  const model::Transform turned = rig.heap->stone_pose(0);
  ASSERT_GT(angle_deg(before, turned), 45.0);  // it really was turned over
  ASSERT_TRUE(rig.sweep(slew - 0.35, slew + 0.35));
  ASSERT_LT((rig.heap->stone_pose(0).translation() - turned.translation()).norm(), 0.005);

  // Stone 1 lies near it; the services believe it 6 cm from where it lies (as if the turn had
  // knocked it): refined on the same sweep, its estimate moves to where it lies.
  const model::Transform neighbour = rig.heap->stone_pose(1);
  ASSERT_LT((neighbour.translation() - turned.translation()).head<2>().norm(), 2.5);
  model::Transform stale = neighbour;
  stale.translation().x() += 0.06;
  rig.truth->set_loose_estimate(1, stale);
  EXPECT_EQ(rig.relocalize(id), tasks::ServiceStatus::kOk);
  ASSERT_TRUE(rig.truth->loose_estimate(1).has_value());
  EXPECT_LT((rig.truth->loose_estimate(1)->translation() - neighbour.translation()).norm(), 0.02);
  EXPECT_EQ(rig.world->figures().flip_neighbours_refined, 1U);
  EXPECT_EQ(rig.world->figures().flip_neighbours_moved, 1U);
  const auto estimate = rig.truth->loose_estimate(0);
  ASSERT_TRUE(estimate.has_value());
  EXPECT_LT((estimate->translation() - turned.translation()).norm(), 0.05);
  EXPECT_LT(angle_deg(*estimate, turned), 5.0);
  // The planners' view of that stone is the estimate, not the simulator's pose.
  const auto snap = rig.truth->snapshot();
  EXPECT_TRUE(rig.truth->believed_pose(0, snap).isApprox(*estimate));
  EXPECT_FALSE(rig.truth->believed_pose(0, snap).isApprox(snap.site_T_stone[0], 1e-9));
  const auto f = rig.world->figures();
  EXPECT_EQ(f.flipped_attempts, 1U);
  EXPECT_EQ(f.flipped_found, 1U);
  EXPECT_EQ(f.flipped_from_sweep, 1U);
  EXPECT_GE(f.flipped_starts, 24U);
  EXPECT_LT(f.flipped_error_max_m, 0.05);
  const auto steps = rig.world->ground_truth_steps();
  EXPECT_EQ(std::find(steps.begin(), steps.end(), "relocalize_stone"), steps.end());
  std::cout << "relocalize_stone: error " << (estimate->translation() - turned.translation()).norm()
            << " m, " << angle_deg(*estimate, turned) << " deg, fitness min "
            << f.flipped_fitness_min << ", ICP " << f.flipped_icp_s_max << " s\n";

  // Rolled farther than the fit reaches: the same stone asked for 1.3 m from where it lies
  // (radially away from the machine, on a fresh sweep). The fit where it "lay" fails; the
  // detections of the sweep near there that no other stone explains are searched, and the stone
  // is found at its true pose.
  const model::Vector3 outwards =
      (turned.translation() - rig.site.machine.site_T_base().translation())
          .cwiseProduct(model::Vector3(1.0, 1.0, 0.0))
          .normalized();
  model::Transform far_off = before;
  far_off.translation() += 1.3 * outwards;
  rig.truth->set_flip_request(0, {far_off, face});
  ASSERT_TRUE(rig.sweep(slew + 0.35, slew - 0.35));
  EXPECT_EQ(rig.relocalize(id), tasks::ServiceStatus::kOk);
  const auto found_far = rig.truth->loose_estimate(0);
  ASSERT_TRUE(found_far.has_value());
  EXPECT_LT((found_far->translation() - turned.translation()).norm(), 0.05);
  EXPECT_LT(angle_deg(*found_far, turned), 5.0);
  EXPECT_EQ(rig.world->figures().flipped_wide_searched, 1U);
  EXPECT_EQ(rig.world->figures().flipped_wide_found, 1U);
  EXPECT_EQ(rig.world->figures().flipped_found, 2U);

  // A flip request where no stone lies (stone 1's request moved to the other side of the cabin,
  // in the fan, nothing within 2 m; no new sweep: a fixed scan): not found, no new estimate.
  const model::Transform site_T_base = rig.site.machine.site_T_base();
  const model::Transform sensor =
      site_T_base * rig.machine.base_T_sensor(lidar_right(rig.machine), slew + 0.35);
  model::Vector3 local = sensor.inverse(Eigen::Isometry) * at;
  local.x() = -local.x();
  local.y() = -local.y();  // the opposite side of the spin axis, still in the fan plane
  model::Transform nowhere = rig.heap->stone_pose(1);
  nowhere.translation() = sensor * local;
  for (std::size_t i = 0; i < rig.heap->stone_count(); ++i)
    ASSERT_GT((rig.heap->stone_pose(i).translation() - nowhere.translation()).head<2>().norm(),
              2.0);
  rig.truth->set_flip_request(1, {nowhere, face});
  const auto before_request = rig.truth->loose_estimate(1);  // where the neighbour check put it
  ASSERT_TRUE(before_request.has_value());
  EXPECT_EQ(rig.relocalize(rig.heap->stone(1).id), tasks::ServiceStatus::kNotFound);
  ASSERT_TRUE(rig.truth->loose_estimate(1).has_value());
  EXPECT_TRUE(rig.truth->loose_estimate(1)->isApprox(*before_request));
  EXPECT_EQ(rig.world->figures().flipped_not_found, 1U);
  EXPECT_EQ(rig.world->figures().flipped_wide_searched, 2U);
  EXPECT_EQ(rig.world->figures().flipped_wide_found, 1U);
}

// The wall rescan asks the rays before it searches (perception/visibility.hpp). Narrated: stone 0
// is taken as placed in the wall and the cabin sweeps the fan across it. (It lies in the
// inventory area, outside the wall's target volume.)
//  1. Believed where it lies: refined there, no search.
//  2. Believed 1.3 m farther out: the rays to the ground there went through where it should be,
//     so it is searched for, and found where it lies: outside the wall, so it "fell off" and is
//     a loose stone again, no longer placed, believed where it was found.
//  3. Placed again and believed 4.5 m out, on bare ground in the fan: searched for near there
//     and among the sweep's objects within 3.5 m that no other stone explains (none: it lies
//     farther away); no confirmed pose, so it is lost from the wall, no longer planned on.
//  4. Stone 1, believed 5 m above where it lies, higher than the LiDARs: no ray with a return
//     passes there, so the fit finds nothing and the rays say nothing, and its estimate is kept
//     without a search (a stone covered by the stones laid on it is the same case).
TEST(WallRescan, SearchesOnlyWhereTheRaysContradictTheEstimateFindsFallenStonesAndLosesTheRest) {
  Rig rig;
  rig.start(0.0);
  const model::Vector3 at = rig.heap->stone_pose(0).translation();
  const double slew = slew_towards(rig.machine, rig.site.machine.site_T_base(), at);
  rig.start(slew - 0.35);
  ASSERT_TRUE(rig.activate());
  ASSERT_TRUE(rig.sweep(slew - 0.35, slew + 0.35));
  const std::string id = rig.heap->stone(0).id;

  const model::Transform lies = rig.heap->stone_pose(0);
  ASSERT_GT(rig.world->wall().outside_distance(lies.translation()), 0.5);
  rig.truth->mark_placed(0);
  rig.truth->set_estimate(0, lies);
  EXPECT_EQ(rig.rescan_wall(), tasks::ServiceStatus::kOk);
  auto f = rig.world->figures();
  EXPECT_EQ(f.wall_refined, 1U);
  EXPECT_EQ(f.wall_multistart, 0U);
  EXPECT_TRUE(f.wall_lost_ids.empty());
  ASSERT_TRUE(rig.truth->estimate(0).has_value());
  EXPECT_LT((rig.truth->estimate(0)->translation() - lies.translation()).norm(), 0.03);

  const model::Vector3 outwards =
      (lies.translation() - rig.site.machine.site_T_base().translation())
          .cwiseProduct(model::Vector3(1.0, 1.0, 0.0))
          .normalized();
  model::Transform off = lies;
  off.translation() += 1.3 * outwards;
  rig.truth->set_estimate(0, off);
  EXPECT_EQ(rig.rescan_wall(), tasks::ServiceStatus::kOk);
  f = rig.world->figures();
  EXPECT_EQ(f.wall_multistart, 1U);
  ASSERT_EQ(f.wall_fallen_found_ids.size(), 1U);
  EXPECT_EQ(f.wall_fallen_found_ids[0], id);
  EXPECT_FALSE(rig.truth->is_placed(0));
  EXPECT_FALSE(rig.truth->estimate(0).has_value());
  const auto loose = rig.truth->loose_estimate(0);
  ASSERT_TRUE(loose.has_value());
  EXPECT_LT((loose->translation() - lies.translation()).norm(), 0.05);
  EXPECT_LT(angle_deg(*loose, lies), 5.0);

  model::Transform gone = lies;
  gone.translation() += 4.5 * outwards;
  rig.truth->mark_placed(0);
  rig.truth->set_estimate(0, gone);
  EXPECT_EQ(rig.rescan_wall(), tasks::ServiceStatus::kOk);
  f = rig.world->figures();
  EXPECT_EQ(f.wall_multistart, 2U);
  ASSERT_EQ(f.wall_lost_ids.size(), 1U);
  EXPECT_EQ(f.wall_lost_ids[0], id);
  EXPECT_TRUE(rig.truth->is_lost(0));

  model::Transform above = rig.heap->stone_pose(1);
  above.translation().z() += 5.0;
  rig.truth->mark_placed(1);
  rig.truth->set_estimate(1, above);
  EXPECT_EQ(rig.rescan_wall(), tasks::ServiceStatus::kOk);
  f = rig.world->figures();
  EXPECT_EQ(f.wall_kept_unseen, 1U);
  EXPECT_EQ(f.wall_multistart, 2U);  // no search for it; the lost stone 0 is skipped
  EXPECT_FALSE(rig.truth->is_lost(1));
  EXPECT_TRUE(rig.truth->estimate(1)->isApprox(above));
}
