// `drystone simulate`: the whole construction on the simulated HEAP. The controller runtime
// (Runtime over the HEAP CAN driver) drives the simulator (by default `drystone heap-sim` as a
// child process over cannelloni and UDP VLP-16 packets on loopback; `--can inproc`: a
// HeapSimulator in this process on an in-process bus; simulated_heap.hpp) on one simulated
// clock: each 20 ms control cycle the simulator steps twice (its 10 ms period), its ground truth
// is published for the services, and the runtime cycles; then the loop
// waits until no planning task is in flight, so planning takes no simulated time and the run is
// deterministic (no wall-clock sleeps); a LiDAR scan does take simulated time (the loop cycles
// on while a perception step waits for it, sim_lidar.hpp). The world and grasp/motion services
// are sim_services.hpp's (placement planner, grasp planner, OMPL pick-and-place, in-grapple ICP,
// the wall rescan and the turned stone's multi-start ICP on the simulated VLP-16s; the steps
// still on ground truth are listed there and in report.json). --mode supervised gates every
// transition on `step`. Without
// --script, in autonomous mode the simulated operator answers by itself: it acknowledges
// alerts, turns the stone onto the side the flip alert names (sim-side, as a person with another
// machine would) and says "flipped" once it lies still (a script's or the console's answer
// waits for that too), and after a safe stop caused by planning leaves the stone out and
// resets; in supervised mode the operator types on stdin (the simulated clock waits).
//
// Outputs as `drystone plan` (report.json, asbuilt.ply, target.ply, stones/, placements.json),
// from the simulator's ground truth after the run, plus events.jsonl; report.json also holds
// per-stone execution time and alert count, and a "simulation" section (simulated time, stones
// disturbed by a motion, the wall's largest shift after placement).
#include "drystone/firmware_like/cli.hpp"
#include "drystone/firmware_like/runtime.hpp"
#include "drystone/firmware_like/sim_lidar.hpp"
#include "drystone/firmware_like/sim_services.hpp"
#include "drystone/firmware_like/simulated_heap.hpp"
#include "drystone/perception/params.hpp"

#include "drystone/hal/dbc.hpp"
#include "drystone/hal/heap_can_driver.hpp"
#include "drystone/model/errors.hpp"
#include "drystone/model/machine_model.hpp"
#include "drystone/model/mesh_io.hpp"
#include "drystone/model/site.hpp"
#include "drystone/physics/settle.hpp"
#include "drystone/planner/build_outputs.hpp"
#include "drystone/planner/build_search.hpp"
#include "drystone/planner/planner_settings_yaml.hpp"
#include "drystone/planner/wall_geometry.hpp"
#include "drystone/planner/wall_metrics.hpp"

#include <spdlog/spdlog.h>
#include <nlohmann/json.hpp>

#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <memory>
#include <sstream>
#include <thread>

namespace drystone::firmware_like {
namespace {

// A placed stone that ends farther than this from its planned pose is counted as fallen, not
// placed (releases land within ~8 cm; the planner's own settle check allows 15 cm).
constexpr double kLeftItsPlaceM = 0.25;

/// Debug (-v): where the jaws held the stone just before they opened, and whether the true stone
/// (the simulator's mesh) and the controller's model of it (its reconstruction) stand at the
/// target by the physics, among the true stones and among the modelled ones at their estimates.
/// A release that goes wrong is either the model (stands in the model, falls in the truth) or
/// the set-down (falls from where it was held). Costs a few settle simulations per release.
void explain_release(const model::Heightfield& terrain, const std::vector<model::Stone>& stones,
                     const SimulatedHeap& heap, const SimGroundTruth& truth,
                     const std::vector<bool>& touched, std::size_t released,
                     const model::Transform& last_held, const model::Transform& target_true,
                     const model::Transform& target_model) {
  const std::string& id = stones[released].id;
  const Eigen::Vector3d held = last_held.translation();
  const Eigen::Vector3d d = held - target_true.translation();
  spdlog::debug(
      "{} last held at ({:.3f}, {:.3f}, {:.3f}), {:.3f} m from its target (dx {:.3f} dy {:.3f} "
      "dz {:.3f}); moved {:.3f} m while the jaws opened",
      id, held.x(), held.y(), held.z(), d.norm(), d.x(), d.y(), d.z(),
      (heap.stone_pose(released).translation() - held).norm());
  std::vector<physics::PlacedStone> true_others;  // every stone the machine handled
  for (std::size_t k = 0; k < stones.size(); ++k)
    if (k != released && touched[k]) true_others.push_back({&stones[k], heap.stone_pose(k)});
  const physics::SettleScene true_scene(terrain, true_others);
  std::vector<std::shared_ptr<const model::Stone>> models;
  std::vector<physics::PlacedStone> modelled_others;  // the placed ones, as the planner sees them
  for (std::size_t k : truth.placed()) {
    if (k == released) continue;
    models.push_back(truth.model(k));
    const auto estimate = truth.estimate(k);
    modelled_others.push_back(
        {models.back().get(), estimate ? *estimate : truth.true_model_pose(k, truth.snapshot())});
  }
  const physics::SettleScene model_scene(terrain, modelled_others);
  const auto model = truth.model(released);
  const auto say = [&](const char* what, const physics::SettleResult& r) {
    spdlog::debug("{} {}: {} (moves {:.3f} m / {:.1f} deg)", id, what, physics::to_string(r.status),
                  r.candidate_translation_m, r.candidate_rotation_rad * 180.0 / M_PI);
  };
  say("true stone where held", true_scene.validate(stones[released], last_held));
  say("true stone at its target", true_scene.validate(stones[released], target_true));
  say("model at its target among the true stones", true_scene.validate(*model, target_model));
  say("model at its target among the modelled stones", model_scene.validate(*model, target_model));
}

using Json = nlohmann::ordered_json;

struct SimulateOptions {
  std::string site;
  std::string out;
  std::size_t stones{0};
  std::uint64_t seed{0};
  std::string mode{"autonomous"};  ///< autonomous | supervised
  std::string script;
  double max_sim_s{0.0};
  unsigned iterations{20000};
  double release_height_m{-1.0};  ///< < 0: GraspMotionSettings' default
  int threads{2};
  std::vector<std::string> planner_set;  ///< KEY=VALUE overrides of the site's planner settings
  std::vector<std::string> motion_set;   ///< KEY=VALUE overrides of GraspMotionSettings
  std::string can{"cannelloni:127.0.0.1:0:0"};  ///< the heap-sim child's link, or inproc
  std::string heap_sim_exe;                     ///< empty: this executable
  std::string digitize{"spin-scan"};            ///< spin-scan | simulator-mesh
};

double seconds_since(std::chrono::steady_clock::time_point start) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
}

Json perception_json(const PerceptionFigures& f, const SimLidarFeed& lidar,
                     std::size_t corrected_set_downs, std::size_t refused_set_downs,
                     std::size_t contact_transfers, std::size_t retimed, std::size_t start_escapes,
                     std::size_t retreat_lifts) {
  return Json{{"lidar_scans", lidar.scans_taken()},
              {"lidar_scan_simulated_s", lidar.simulated_scan_s()},
              {"in_grapple_attempts", f.in_grapple_attempts},
              {"in_grapple_found", f.in_grapple_found},
              {"in_grapple_not_seen", f.in_grapple_not_seen},
              {"in_grapple_rejected", f.in_grapple_rejected},
              {"in_grapple_no_better", f.in_grapple_no_better},
              {"in_grapple_retried", f.in_grapple_retried},
              {"in_grapple_rescanned", f.in_grapple_rescanned},
              {"in_grapple_points_min", f.in_grapple_points_min},
              {"in_grapple_error_max_m", f.in_grapple_error_max_m},
              {"in_grapple_error_max_deg", f.in_grapple_error_max_deg},
              {"planned_grasp_offset_max_m", f.grasp_offset_max_m},
              {"planned_grasp_offset_max_deg", f.grasp_offset_max_deg},
              {"set_downs_corrected_for_measured_grasp", corrected_set_downs},
              {"set_downs_refused_for_measured_grasp", refused_set_downs},
              {"transfers_with_contact_allowance", contact_transfers},
              {"grasps_after_a_lift_out_of_the_margin", start_escapes},
              {"retreats_lifted_before_the_rescan_sweep", retreat_lifts},
              {"streamed_intervals_slowed_to_limits", retimed},
              {"wall_rescans", f.wall_rescans},
              {"wall_stones_refined", f.wall_refined},
              {"wall_stones_not_seen", f.wall_not_seen},
              {"placed_stones_never_seen", f.placed_not_seen},
              {"wall_stones_searched_by_multistart", f.wall_multistart},
              {"wall_stones_multistart_kept", f.wall_multistart_taken},
              {"wall_stones_kept_unseen", f.wall_kept_unseen},
              {"wall_moved_poses_refused_by_rays", f.wall_moved_refused},
              {"wall_stones_lost", f.wall_lost_ids.size()},
              {"wall_stones_lost_ids", f.wall_lost_ids},
              {"wall_stones_fallen_found_ids", f.wall_fallen_found_ids},
              {"wall_error_max_m", f.wall_error_max_m},
              {"wall_error_max_deg", f.wall_error_max_deg},
              {"flipped_relocalize_attempts", f.flipped_attempts},
              {"flipped_relocalize_found", f.flipped_found},
              {"flipped_relocalize_not_found", f.flipped_not_found},
              {"flipped_relocalize_from_sweep", f.flipped_from_sweep},
              {"flipped_relocalize_wide_searched", f.flipped_wide_searched},
              {"flipped_relocalize_wide_found", f.flipped_wide_found},
              {"flipped_relocalize_ambiguity_settled", f.flipped_ambiguity_settled},
              {"flipped_relocalize_starts", f.flipped_starts},
              {"flip_neighbours_refined", f.flip_neighbours_refined},
              {"flip_neighbours_found_moved", f.flip_neighbours_moved},
              {"flip_neighbour_move_max_m", f.flip_neighbour_move_max_m},
              {"flipped_relocalize_fitness_min", f.flipped_fitness_min},
              {"flipped_relocalize_error_max_m", f.flipped_error_max_m},
              {"flipped_relocalize_error_max_deg", f.flipped_error_max_deg},
              {"flipped_relocalize_icp_s_max", f.flipped_icp_s_max},
              {"survey_from_sweep", f.survey_from_sweep},
              {"survey_returns", f.survey_returns},
              {"survey_points", f.survey_points},
              {"survey_detections", f.survey_detections},
              {"survey_detections_ignored", f.survey_ghosts},
              {"survey_stones_missed", f.survey_missed},
              {"survey_stones_localized", f.survey_localized},
              {"survey_stones_not_localized", f.survey_not_localized},
              {"survey_fitness_min", f.survey_fitness_min},
              {"survey_error_max_m", f.survey_error_max_m},
              {"survey_error_max_deg", f.survey_error_max_deg},
              {"survey_icp_s_max", f.survey_icp_s_max},
              {"digitize_spin_scans", f.digitize_scanned},
              {"digitize_reconstructed", f.digitize_reconstructed},
              {"digitize_not_reconstructed", f.digitize_not_reconstructed},
              {"digitize_scan_returns_min", f.digitize_scan_points_min},
              {"digitize_volume_error_max", f.digitize_volume_error_max},
              {"digitize_reconstruct_s_max", f.digitize_reconstruct_s_max},
              {"digitize_located", f.digitize_located},
              {"digitize_not_located", f.digitize_not_located},
              {"digitize_locate_error_max_m", f.digitize_locate_error_max_m},
              {"digitize_locate_error_max_deg", f.digitize_locate_error_max_deg}};
}

/// The machine waits for the operator: a supervised step, an alert to answer, a latched stop.
bool waits_for_operator(const fsm::StateMachine& m) {
  return m.pending().has_value() || m.in(fsm::State::kAwaitFlip) || m.in(fsm::State::kSafeStop) ||
         m.in(fsm::State::kEStop) || m.in(fsm::State::kPaused);
}

void run_simulate(CLI::App& command, const SimulateOptions& o) {
  auto site = load_site_with_overrides(command, o.site, o.stones, o.seed);
  // Planner settings, checked up front: `plan`'s (planner::wall_building_settings; the library
  // defaults, with which the controller ran until session 33, left the courses open below stacked
  // stones: greedy `plan` with them and the robustness check placed 20 of 40, 0 m), then the site's
  // planner: section, then --planner-set. The controller's planner demands robust placements: each
  // must also come to rest when set down 3 cm off. Without the check a stone balanced on a ridge
  // rolled 0.47 m off right after its release. The set-down itself lands 0.7-1.7 cm off, but the
  // in-grapple ICP is off by up to 3 cm: at 1.5 cm, a stone held 2.6 cm off its target rolled 1.17
  // m off the wall in the 12-stone run (docs/status.md, session 21). The check also tilts the stone
  // by 4 deg: the machine holds it to 2 deg, and the as-built model its supports are seen in is
  // 1.5-6 deg off the true stones; a stone whose model tipped from every 2 deg tilt tipped 28 deg
  // and slid 0.35 m as the real stone, and with 2 deg a 40-stone run lost 6 of 20 stones set down
  // after their release (with 4 deg: 0 of 17; session 32). A fragile placement (no candidate of any
  // round robust) is taken only where at least 6 of its 8 shifted and tilted starts came to rest: a
  // 40-stone run's upper courses took ones with 1-3 of 8, each fell as the jaws opened and brought
  // others down. `drystone plan` places exactly and keeps all three off.
  planner::PlannerSettings planner_settings = planner::wall_building_settings();
  planner_settings.robust_offset_m = 0.03;
  planner_settings.robust_tilt_rad = 4.0 * M_PI / 180.0;
  planner_settings.robust_min_stable_share = 0.75;
  planner::apply_planner_yaml(site.planner_yaml, site.source, planner_settings);
  planner::apply_planner_overrides(o.planner_set, "--planner-set", planner_settings);
  GraspMotionSettings gm_settings;
  gm_settings.budget = planner::PlanningBudget::of_iterations(o.iterations);
  if (o.release_height_m >= 0.0) gm_settings.release_height_m = o.release_height_m;
  apply_motion_overrides(o.motion_set, "--motion-set", gm_settings);
  const bool supervised = o.mode == "supervised";
  // Who answers the operator's part: the script, else in supervised mode a person on stdin, else
  // (autonomous) the simulated operator of this loop.
  const bool console_operator = supervised && o.script.empty();
  std::optional<OperatorScript> script;
  if (!o.script.empty()) {
    std::ifstream in(o.script);
    if (!in) throw BadInput(o.script + ": cannot open");
    std::ostringstream text;
    text << in.rdbuf();
    try {
      script = OperatorScript::parse(text.str(), o.script);
    } catch (const InputError& e) {
      throw BadInput(e.what());
    }
  }
  // The site's perception section: simulate applies its reconstruction keys (over the
  // controller's own settings, SimWorldService::apply_site_perception); any other section is
  // refused here, before the machine starts, not ignored.
  try {
    (void)perception::parse_perception_params(site.perception_yaml, site.source, {},
                                              {"reconstruction"}, "drystone simulate");
  } catch (const InputError& e) {
    throw BadInput(e.what());
  }
  const model::MachineModel machine = model::MachineModel::load(model::default_machine_urdf_path());
  const hal::Dbc dbc = hal::Dbc::from_file(hal::default_heap_dbc_path());
  const auto terrain = model::build_terrain(site.terrain);
  const auto target = model::build_target_wall(site.wall, terrain);

  // The LiDARs cast rays only while a perception step scans (sim_lidar.hpp).
  SimLidarFeed lidar(machine, site.machine.site_T_base());
  const LidarSink sink = [&lidar](std::size_t sensor, const sim::Vlp16Bytes& packet) {
    lidar.add_packet(sensor, packet);
  };
  // The simulated machine: a heap-sim child process over cannelloni and UDP LiDAR packets, or
  // (--can inproc) a simulator in this process; both in lockstep (simulated_heap.hpp). Started
  // before any worker thread exists (the child is forked).
  std::unique_ptr<SimulatedHeap> simulated;
  const bool in_process = o.can == "inproc";
  if (in_process) {
    simulated = make_in_process_heap(site, machine, dbc, site.inventory.seed, sink);
  } else {
    ChildHeapOptions child;
    child.can_uri = o.can;
    child.executable = o.heap_sim_exe;
    child.site_file = o.site;
    if (command.count("--stones")) child.stones = site.inventory.count;
    if (command.count("--seed")) child.inventory_seed = site.inventory.seed;
    child.seed = site.inventory.seed;
    try {
      simulated = make_child_process_heap(site, child, sink);
    } catch (const InputError& e) {
      throw BadInput(e.what());
    }
  }
  SimulatedHeap& heap = *simulated;
  spdlog::info("simulated HEAP: {}", heap.description());
  heap.set_lidars_active(false);
  const std::size_t n = heap.stone_count();
  std::vector<model::Stone> stones;
  for (std::size_t i = 0; i < n; ++i) stones.push_back(heap.stone(i));
  spdlog::info("site '{}': {} stones on the simulated HEAP", site.name, n);

  SimGroundTruth truth(stones);
  const auto publish = [&] {
    SimGroundTruth::Snapshot s;
    for (std::size_t i = 0; i < n; ++i) s.site_T_stone.push_back(heap.stone_pose(i));
    s.held = heap.held_stone();
    s.site_T_grapple = heap.site_T_grapple();
    truth.publish(std::move(s));
  };
  publish();
  planner_settings.threads = std::max(1, o.threads);
  SimWorldService world(truth, site, terrain, planner_settings);
  world.use_lidar(lidar, machine, site.machine.site_T_base());
  world.apply_site_perception(site);
  world.set_spin_scan_digitize(o.digitize == "spin-scan");
  PlannerGraspMotionService grasp_motion(truth, machine, site, terrain, gm_settings);

  hal::HeapDriverConfig dc;
  dc.joint_limits = machine.joint_limits();
  dc.protocol = hal::ProtocolConfig::from_dbc(dbc);
  hal::HeapCanDriver driver(heap.controller_bus(), dbc, dc);
  auto link = make_driver_link(driver);
  tasks::ManualTime time;
  tasks::Executor executor(time, 2);
  // Before the executor joins its workers, a perception step waiting for a scan is let go.
  struct ReleaseScans {
    SimLidarFeed& feed;
    ~ReleaseScans() { feed.shutdown(); }
  } release_scans{lidar};
  std::filesystem::create_directories(o.out);
  std::ofstream events(std::filesystem::path(o.out) / "events.jsonl");
  if (!events) throw BadInput(o.out + ": cannot write events.jsonl");
  EventLog log(&events);
  RuntimeConfig config = RuntimeConfig::from_dbc(dbc);
  config.mode = supervised ? fsm::Mode::kSupervised : fsm::Mode::kAutonomous;
  Runtime runtime(*link, executor, world, grasp_motion, log, config);
  runtime.on_console = [](const std::string& line) { spdlog::info("console: {}", line); };

  const auto period = heap.control_period();
  const int steps_per_cycle = std::max<int>(1, static_cast<int>(config.cycle / period));
  // The stones the machine touched during the last control cycle (its simulator steps merged).
  std::vector<sim::MachineContact> cycle_contacts;
  const auto step = [&] {
    // The retreat after a release (and the rescan sweep after it) is recorded for Relocalize.
    // So is RelocalizeFlipped's scan sweep towards a turned stone, for relocalize_stone.
    // Digitize's spin of the held stone is recorded near the grapple for reconstruct_held.
    if (runtime.spin_scanning())
      lidar.set_recording(true, kSpinKeepRadiusM);
    else
      lidar.set_recording(runtime.retreating() || runtime.scan_sweeping());
    cycle_contacts.clear();
    for (int k = 0; k < steps_per_cycle; ++k) {
      heap.set_lidars_active(lidar.scan_wanted() || lidar.recording());
      heap.step();
      lidar.end_step(heap.now(), heap.joint_positions(), heap.grapple_opening());
      for (const sim::MachineContact& c : heap.machine_contacts())
        sim::add_machine_contact(cycle_contacts, c);
    }
    publish();
    time.set(heap.now());
  };
  bool started = false;
  for (int i = 0; i < 100 && !started; ++i) {
    step();
    driver.update(heap.now());
    started = runtime.start(heap.now());
  }
  if (!started)
    throw std::runtime_error("simulate: the machine link did not start: " + link->why());
  runtime.post_command("start");

  // Progress and per-stone bookkeeping.
  const double max_sim_s = o.max_sim_s > 0.0 ? o.max_sim_s : 600.0 * static_cast<double>(n) + 60.0;
  const auto wall_start = std::chrono::steady_clock::now();
  std::vector<model::Transform> initial;
  for (std::size_t i = 0; i < n; ++i) initial.push_back(heap.stone_pose(i));
  std::vector<bool> touched(n, false);  // grasped (or flipped) at some time
  std::vector<bool> disturbed(n, false);
  // A loose stone that moves while the grapple is far from it moves by itself (a boulder still
  // rolling down the site's gentle slopes after the start-up settling: ODE has no rolling
  // resistance); its reference pose follows it and it is listed apart, not as disturbed. Far:
  // the grapple's centre more than kMachineClearanceM beyond the stone's bounding radius (the
  // arm's other links pass above the stones).
  constexpr double kMachineClearanceM = 2.0;
  std::vector<double> stone_radius(n, 0.0);
  for (std::size_t i = 0; i < n; ++i)
    for (const auto& v : stones[i].mesh.vertices)
      stone_radius[i] = std::max(stone_radius[i], v.norm());
  std::vector<bool> moved_by_itself(n, false);
  // Stones in the wall: the pose when the world counted them placed, their largest shift since,
  // and what the machine was doing when it grew (the cause of a disturbed wall).
  struct WallWatch {
    model::Transform at_placement;
    double max_shift_m{0.0};
    double logged_m{0.0};
    double t_s{0.0};
    std::string during;
    double final_shift_m{0.0};  ///< when it was found fallen off the wall (past_wall_watch)
  };
  std::map<std::size_t, WallWatch> wall_watch;
  std::vector<std::pair<std::size_t, WallWatch>> past_wall_watch;  // stones that fell off
  // Every contact of the machine (the grapple, or the stone it holds) with a stone, from the
  // simulator's ground truth: an episode lasts from the first cycle with the contact to the
  // first without it. One that moved the touched stone 2 cm or more is a push, unless it ended
  // with that stone in the jaws (a grasp). What "no collision during any motion" is measured on.
  struct ContactEpisode {
    bool active{false};
    double start_s{0.0};
    std::string during;
    model::Transform start_pose;
    double max_force_N{0.0};
    double moved_m{0.0};
    std::uint64_t last_cycle{0};
  };
  std::map<std::pair<std::size_t, bool>, ContactEpisode> contact_episodes;
  std::uint64_t contact_episode_count = 0, loop_cycle = 0;
  Json pushes = Json::array();
  double max_push_m = 0.0;
  std::vector<double> pushed_m(n, 0.0);  // per stone, the sum of its pushes
  // Ends the episodes without contact in this cycle (all of them after the run).
  const auto close_contact_episodes = [&](double now_s) {
    for (auto& [key, e] : contact_episodes) {
      if (!e.active || e.last_cycle == loop_cycle) continue;
      e.active = false;
      const auto [i, by_held] = key;
      if (e.moved_m < 0.02 || heap.held_stone() == i) continue;
      pushed_m[i] += e.moved_m;
      max_push_m = std::max(max_push_m, e.moved_m);
      const bool in_wall = truth.is_placed(i);
      spdlog::warn(
          "stone {}{} pushed {:.3f} m by {} (contact {:.1f}-{:.1f} s, up to {:.1f} kN), "
          "from {}",
          stones[i].id, in_wall ? " (in the wall)" : "", e.moved_m,
          by_held ? "the held stone" : "the grapple", e.start_s, now_s, e.max_force_N / 1000.0,
          e.during);
      pushes.push_back({{"stone", stones[i].id},
                        {"in_wall", in_wall},
                        {"by", by_held ? "held stone" : "grapple"},
                        {"moved_m", e.moved_m},
                        {"max_force_N", e.max_force_N},
                        {"from_s", e.start_s},
                        {"to_s", now_s},
                        {"during", e.during}});
    }
  };
  fsm::State last_state = runtime.machine().state();
  std::size_t placed_count = 0;
  // From the first grasp move to the release; negative: not started (a plain value: an optional
  // here drew a false -Wmaybe-uninitialized from GCC 12).
  hal::Time execution_start{-1};
  std::string current_stone;
  std::uint64_t alerts_at_start = 0;
  std::map<std::string, int> flips;
  int resets = 0;
  std::vector<planner::BuildRecord> records;
  // The stone just released, from the release to the end of the retreat (and sweep): how far
  // the set-down put it from its target, and whether the jaws moved it on their way out.
  bool was_retreating = false;
  std::optional<std::pair<std::size_t, model::Transform>> last_held;  // stone index, its pose
  std::size_t released_stone = n;                                     // n: none
  model::Transform at_release = model::Transform::Identity();
  double release_error_max = 0.0, retreat_shift_max = 0.0, retreat_logged = 0.0;
  std::string stop_reason;
  // A stone the simulated operator turned over, until it lies still.
  struct FlipSettle {
    std::size_t index;
    model::Transform ref;  ///< its pose when it last moved
    double ref_t;          ///< simulated s
    double since;
    bool skip;  ///< answer `skip` (turned too often), not `flipped`
    std::vector<model::Transform> others_before;  ///< every stone's pose when it was turned
  };
  std::optional<FlipSettle> settling;
  Json flip_moved_others = Json::array();  // stones a turn pushed (GROUND TRUTH, for the report)
  const auto selected_stone = [&]() -> std::string {
    const auto& m = runtime.machine();
    if (m.selected() && *m.selected() < m.solutions().size())
      return m.solutions()[*m.selected()].stone_id;
    return {};
  };

  while (!runtime.finished()) {
    const double sim_s = hal::to_seconds(heap.now());
    if (sim_s > max_sim_s) {
      stop_reason = "simulated time limit";
      spdlog::warn("simulated time limit of {:.0f} s reached in {}", max_sim_s,
                   to_string(runtime.machine().state()));
      break;
    }
    step();
    runtime.cycle(heap.now());
    // Planning takes no simulated time: the machine holds still until the workers are done; a
    // scan does (the loop cycles on while a perception step waits for its scan).
    while (executor.active_runs() > 0 && !lidar.scan_wanted()) std::this_thread::yield();
    if (auto h = heap.held_stone()) {
      touched[*h] = true;
      last_held = {*h, heap.stone_pose(*h)};
    }
    // Digitize picks a stone up on the survey's one-sided view of it (paper 3.2): a jaw that
    // brushes its unseen side while closing moves the stone it is handling, no other.
    if (runtime.machine().in(fsm::State::kDigitize))
      if (const auto i = truth.index_of(runtime.work_stone())) touched[*i] = true;
    if (runtime.retreating() != was_retreating) {
      was_retreating = runtime.retreating();
      if (was_retreating) {
        released_stone = truth.index_of(current_stone).value_or(n);
        if (released_stone < n) {
          at_release = heap.stone_pose(released_stone);
          // The target is in the frame of the stone's model (its reconstruction).
          if (const auto target_model = truth.target(current_stone)) {
            const model::Transform target_true =
                *target_model * truth.true_T_model(released_stone).inverse(Eigen::Isometry);
            const auto target = &target_true;
            const double e = (at_release.translation() - target->translation()).norm();
            release_error_max = std::max(release_error_max, e);
            spdlog::info("{} released {:.3f} m from its target", current_stone, e);
            if (last_held && last_held->first == released_stone &&
                spdlog::should_log(spdlog::level::debug))
              explain_release(terrain, stones, heap, truth, touched, released_stone,
                              last_held->second, target_true, *target_model);
          }
        }
      } else if (released_stone < n) {
        const double d =
            (heap.stone_pose(released_stone).translation() - at_release.translation()).norm();
        retreat_shift_max = std::max(retreat_shift_max, d);
        spdlog::info("{} moved {:.3f} m during the retreat and rescan sweep",
                     stones[released_stone].id, d);
        released_stone = n;
      }
    }
    if (was_retreating && released_stone < n) {
      const double d =
          (heap.stone_pose(released_stone).translation() - at_release.translation()).norm();
      if (d > retreat_logged + 0.01) {
        retreat_logged = d;
        const auto g = heap.site_T_grapple().translation();
        const auto p = heap.stone_pose(released_stone).translation();
        spdlog::debug(
            "{} moved {:.3f} m since its release, now at ({:.3f}, {:.3f}, {:.3f}); grapple at "
            "({:.2f}, {:.2f}, {:.2f}) opening {:.2f}",
            stones[released_stone].id, d, p.x(), p.y(), p.z(), g.x(), g.y(), g.z(),
            heap.grapple_opening());
      }
    } else {
      retreat_logged = 0.0;
    }
    const auto& m = runtime.machine();
    const fsm::State state = m.state();
    const double now_s = hal::to_seconds(heap.now());

    if (state != last_state) {
      spdlog::info("[{:7.1f} s sim, {:6.1f} s wall] stone {} of {}: {}{}", now_s,
                   seconds_since(wall_start), std::min(placed_count + 1, n), n, to_string(state),
                   selected_stone().empty() ? "" : " (" + selected_stone() + ")");
      {
        const auto g = heap.site_T_grapple().translation();
        spdlog::debug("grapple at ({:.2f}, {:.2f}, {:.2f}), opening {:.2f} m, holding {}", g.x(),
                      g.y(), g.z(), heap.grapple_opening(),
                      heap.held_stone() ? stones[*heap.held_stone()].id : "nothing");
        const auto q = heap.joint_positions();
        spdlog::debug("joints {:.3f} {:.3f} {:.3f} {:.3f} {:.3f} {:.3f} {:.3f}", q[0], q[1], q[2],
                      q[3], q[4], q[5], q[6]);
        for (std::size_t i = 0; i < n; ++i) {
          const auto p = heap.stone_pose(i).translation();
          spdlog::debug("  {} at ({:.2f}, {:.2f}, {:.2f})", stones[i].id, p.x(), p.y(), p.z());
        }
        // A stop on contact: does the planners' model see what the machine met?
        if (state == fsm::State::kSafeStop && !heap.held_stone())
          spdlog::info("safe stop: the planners' model at the machine's joints: {}",
                       grasp_motion.model_verdict(q, heap.grapple_opening()));
      }
      if (state == fsm::State::kGrasp && execution_start.count() < 0) {
        execution_start = heap.now();  // from the first grasp move to the release
        alerts_at_start = runtime.stats().alerts;
        current_stone = selected_stone();
      }
      if (state == fsm::State::kAwaitFlip) {
        // The person with another machine turns the stone over where it lies (sim-side).
        const auto id = grasp_motion.last_flip_stone();
        const auto i = id ? truth.index_of(*id) : std::nullopt;
        // The alert names the side of the stone's model (its reconstruction): the person turns
        // the real stone, whose frame is the simulator's.
        if (i &&
            heap.flip_stone(*i, truth.true_T_model(*i).linear() * grasp_motion.last_flip_face())) {
          touched[*i] = true;
          ++flips[*id];
          spdlog::info("simulated operator: stone {} turned over (flip {})", *id, flips[*id]);
          // It is let go a few centimetres above the ground and rolls: the operator answers once
          // it lies still (a grasp planned on the falling stone missed it by up to 0.2 m / 37 deg).
          settling = FlipSettle{*i, heap.stone_pose(*i), now_s, now_s, flips[*id] > 2, {}};
          for (std::size_t k = 0; k < n; ++k) settling->others_before.push_back(heap.stone_pose(k));
        } else if (!script && !console_operator) {
          for (std::uint16_t a : m.open_alerts()) runtime.post_command("ack " + std::to_string(a));
          runtime.post_command("skip");
        }
      }
      if (state == fsm::State::kSafeStop && !script && !console_operator) {
        ++resets;
        const std::string stone = selected_stone();
        spdlog::warn("safe stop ({}); simulated operator: leave out {} and reset", m.stop_reason(),
                     stone.empty() ? "nothing" : stone);
        if (resets > static_cast<int>(n) + 3) {
          stop_reason = "safe stop not cleared (" + m.stop_reason() + ")";
          break;
        } else {
          if (!stone.empty() && !heap.held_stone()) world.exclude_stone(stone);
          for (std::uint16_t a : m.open_alerts()) runtime.post_command("ack " + std::to_string(a));
          runtime.post_command("reset");
        }
        // Still holding it, the reset goes on to Lift and Place (no new Grasp): the stone's
        // execution time runs on through the stop. Otherwise Select starts it again.
        if (!heap.held_stone()) execution_start = hal::Time{-1};
      }
      if (state == fsm::State::kIdle && last_state == fsm::State::kSafeStop && !script &&
          !console_operator) {
        // A reset before the build waits for start (the fsm table); the operator starts again.
        // Without it a safe stop in Survey or Digitize ended the run idle at the time limit.
        spdlog::info("simulated operator: start again after the reset");
        runtime.post_command("start");
      }
      if (state == fsm::State::kSelect) execution_start = hal::Time{-1};  // skipped: start again
      last_state = state;
    }
    if (settling) {
      // Still, when it moved less than 5 mm / 1 deg over the last second (or after 20 s anyway).
      const model::Transform pose = heap.stone_pose(settling->index);
      if ((pose.translation() - settling->ref.translation()).norm() > 0.005 ||
          Eigen::AngleAxisd(pose.linear().transpose() * settling->ref.linear()).angle() >
              M_PI / 180.0) {
        settling->ref = pose;
        settling->ref_t = now_s;
      }
      if (now_s - settling->ref_t >= 1.0 || now_s - settling->since >= 20.0) {
        spdlog::info("simulated operator: stone {} lies still after {:.1f} s",
                     stones[settling->index].id, now_s - settling->since);
        // A stone the turned one knocked (GROUND TRUTH: the controller has to find out itself).
        for (std::size_t k = 0; k < n; ++k) {
          if (k == settling->index) continue;
          const double d = (heap.stone_pose(k).translation() -
                            settling->others_before[k].translation())
                               .norm();
          if (d < 0.01) continue;
          spdlog::info("simulated operator: turning {} moved {} by {:.3f} m",
                       stones[settling->index].id, stones[k].id, d);
          flip_moved_others.push_back(
              {{"turned", stones[settling->index].id}, {"moved", stones[k].id}, {"moved_m", d}});
        }
        if (m.in(fsm::State::kAwaitFlip) && !script && !console_operator) {
          for (std::uint16_t a : m.open_alerts()) runtime.post_command("ack " + std::to_string(a));
          runtime.post_command(settling->skip ? "skip" : "flipped");
        }
        settling.reset();
      }
    }
    if (m.stones_placed() > placed_count) {
      placed_count = m.stones_placed();
      const std::string id = current_stone;
      planner::BuildRecord rec;
      rec.stone_id = id;
      if (const auto plan = world.last_plan(id)) {
        // The solution carried out (the operator may have picked another rank than the best).
        // In the frame of the simulator's stone (stones/ID.ply), not of its model.
        rec.site_T_stone = truth.target(id).value_or(plan->placement.site_T_stone) *
                           truth.true_T_model(*truth.index_of(id)).inverse(Eigen::Isometry);
        rec.score = plan->placement.metrics.score;
        rec.score_terms = planner::score_terms_of(plan->placement.metrics);
        for (const auto& [name, count] : plan->stage_counts)
          rec.candidates.push_back({name, count});
        rec.planning_s = plan->planning_s;
      }
      rec.execution_s =
          execution_start.count() < 0 ? 0.0 : hal::to_seconds(heap.now() - execution_start);
      rec.alert_count = static_cast<std::size_t>(runtime.stats().alerts - alerts_at_start);
      spdlog::info(
          "stone {} of {}: {} released; planning {:.1f} s placement + {:.1f} s grasp/motion "
          "(wall clock), execution {:.1f} s (simulated), {} alerts",
          placed_count, n, id, rec.planning_s, grasp_motion.planning_s(id), *rec.execution_s,
          *rec.alert_count);
      records.push_back(std::move(rec));
      execution_start = hal::Time{-1};
    }
    if (settling) {
      // Nobody answers while the turned stone still moves.
    } else if (script) {
      if (auto c = script->next(m)) runtime.post_command(*c);
    } else if (console_operator && waits_for_operator(m)) {
      // Lockstep: the simulated clock stands still while the person thinks.
      std::string line;
      if (!std::getline(std::cin, line)) {
        spdlog::warn("console: end of input while waiting for the operator; aborting");
        line = "abort";
      }
      runtime.post_command(line);
    }
    // Collision check on the ground truth: a stone that no one handled must not move.
    for (std::size_t i = 0; i < n; ++i) {
      if (touched[i] || truth.is_placed(i)) continue;
      if (!disturbed[i] &&
          (heap.stone_pose(i).translation() - initial[i].translation()).norm() > 0.03) {
        const auto g = heap.site_T_grapple().translation();
        if ((g - heap.stone_pose(i).translation()).norm() > stone_radius[i] + kMachineClearanceM) {
          if (!moved_by_itself[i])
            spdlog::info("stone {} moves by itself ({:.3f} m; the grapple is {:.1f} m away)",
                         stones[i].id,
                         (heap.stone_pose(i).translation() - initial[i].translation()).norm(),
                         (g - heap.stone_pose(i).translation()).norm());
          moved_by_itself[i] = true;
          initial[i] = heap.stone_pose(i);
          continue;
        }
        disturbed[i] = true;
        spdlog::warn(
            "stone {} disturbed (moved {:.3f} m) during {}; grapple at ({:.2f}, {:.2f}, "
            "{:.2f}), holding {}",
            stones[i].id, (heap.stone_pose(i).translation() - initial[i].translation()).norm(),
            runtime.status_line(), g.x(), g.y(), g.z(),
            heap.held_stone() ? stones[*heap.held_stone()].id : "nothing");
      }
    }
    ++loop_cycle;
    for (const sim::MachineContact& c : cycle_contacts) {
      ContactEpisode& e = contact_episodes[{c.stone, c.by_held_stone}];
      if (!e.active) {
        e = ContactEpisode{};
        e.active = true;
        e.start_s = now_s;
        e.during = runtime.status_line();
        e.start_pose = heap.stone_pose(c.stone);
        ++contact_episode_count;
      }
      e.last_cycle = loop_cycle;
      e.max_force_N = std::max(e.max_force_N, c.max_normal_force_N);
      e.moved_m = std::max(
          e.moved_m, (heap.stone_pose(c.stone).translation() - e.start_pose.translation()).norm());
    }
    close_contact_episodes(now_s);
    // A stone found fallen off the wall is loose again: watched afresh if it is placed again
    // (what it did in the wall stays in the report).
    const std::vector<std::size_t> placed_now = truth.placed();
    for (auto it = wall_watch.begin(); it != wall_watch.end();) {
      if (std::find(placed_now.begin(), placed_now.end(), it->first) != placed_now.end()) {
        ++it;
        continue;
      }
      WallWatch left = it->second;
      left.final_shift_m =
          (heap.stone_pose(it->first).translation() - left.at_placement.translation()).norm();
      past_wall_watch.emplace_back(it->first, left);
      it = wall_watch.erase(it);
    }
    for (std::size_t i : placed_now) {
      const auto [it, fresh] = wall_watch.try_emplace(i);
      if (fresh) {
        it->second.at_placement = heap.stone_pose(i);
        continue;
      }
      WallWatch& w = it->second;
      const double d = (heap.stone_pose(i).translation() - w.at_placement.translation()).norm();
      if (d <= w.max_shift_m) continue;
      w.max_shift_m = d;
      if (d < w.logged_m + 0.01) continue;
      w.logged_m = d;
      w.t_s = now_s;
      w.during = runtime.status_line();
      const auto g = heap.site_T_grapple().translation();
      spdlog::debug(
          "wall stone {} shifted {:.3f} m; {}; grapple at ({:.2f}, {:.2f}, {:.2f}) "
          "opening {:.2f}, holding {}",
          stones[i].id, d, w.during, g.x(), g.y(), g.z(), heap.grapple_opening(),
          heap.held_stone() ? stones[*heap.held_stone()].id : "nothing");
    }
  }
  ++loop_cycle;
  close_contact_episodes(hal::to_seconds(heap.now()));
  // Let the arm come to rest and the last stone settle.
  runtime.begin_shutdown(heap.now());
  lidar.shutdown();
  for (int i = 0; i < 500 && !runtime.arm_at_rest(); ++i) {
    step();
    runtime.cycle(heap.now());
  }
  if (stop_reason.empty()) stop_reason = runtime.machine().done_reason();
  events.flush();

  // Outputs from the simulator's ground truth.
  planner::BuildReport report;
  report.site_name = site.name;
  report.seed = site.inventory.seed;
  report.stones_available = n;
  report.stop_reason = stop_reason.empty() ? "done" : stop_reason;
  std::vector<physics::PlacedStone> placed;
  std::vector<std::size_t> placed_index = truth.placed();
  for (std::size_t i : placed_index) placed.push_back({&stones[i], heap.stone_pose(i)});
  // Only records of stones the world counts as placed. A placed stone that left its place
  // after the release (rolled out of the target volume, or came to rest more than
  // kLeftItsPlaceM from where it was planned) is not counted as placed: it is listed in
  // fell_after_placement, as `drystone plan` does. It still lies where it went, so the measured
  // wall and the stability check keep it.
  // placement_error: how far each stone ended from where the planner put it (release,
  // settling, nudges), the fallen ones included.
  const planner::WallGeometry wall_volume(site.wall, terrain);
  double placement_error = 0.0;
  // A stone that fell off the wall, was found and placed again has a record per placement: the
  // last one is the placement that counts.
  std::map<std::string, std::size_t> last_record;
  for (std::size_t r = 0; r < records.size(); ++r) last_record[records[r].stone_id] = r;
  for (std::size_t r = 0; r < records.size(); ++r) {
    auto& rec = records[r];
    if (last_record.at(rec.stone_id) != r) continue;
    const auto i = truth.index_of(rec.stone_id);
    if (!i || !truth.is_placed(*i)) continue;
    const model::Vector3 at = heap.stone_pose(*i).translation();
    const double off_m = (at - rec.site_T_stone.translation()).norm();
    placement_error = std::max(placement_error, off_m);
    if (off_m > kLeftItsPlaceM || wall_volume.outside_distance(at) > 0.0) {
      spdlog::warn("{} left its place after its release: it lies {:.2f} m from its planned pose{}",
                   rec.stone_id, off_m,
                   wall_volume.outside_distance(at) > 0.0 ? ", outside the wall" : "");
      report.fell_after_placement.push_back(rec.stone_id);
      continue;
    }
    report.placements.push_back(rec);
  }
  // A stone the rescan found fallen off the wall and that was not placed again.
  for (const auto& [i, w] : past_wall_watch)
    if (!truth.is_placed(i) &&
        std::find(report.fell_after_placement.begin(), report.fell_after_placement.end(),
                  stones[i].id) == report.fell_after_placement.end())
      report.fell_after_placement.push_back(stones[i].id);
  double wall_shift = 0.0;
  Json wall_shifts = Json::array();  // stones that moved 2 cm or more after their placement
  const auto report_shift = [&](std::size_t i, const WallWatch& w, bool fell_off) {
    wall_shift = std::max(wall_shift, w.max_shift_m);
    if (w.max_shift_m >= 0.02)
      wall_shifts.push_back(
          {{"stone", stones[i].id},
           {"max_shift_m", w.max_shift_m},
           {"final_shift_m",
            fell_off ? w.final_shift_m
                     : (heap.stone_pose(i).translation() - w.at_placement.translation()).norm()},
           {"grew_last_at_s", w.t_s},
           {"during", w.during},
           {"pushed_by_the_machine_m", pushed_m[i]},
           {"fell_off_and_found", fell_off}});
  };
  for (const auto& [i, w] : wall_watch) report_shift(i, w, false);
  for (const auto& [i, w] : past_wall_watch) report_shift(i, w, true);
  spdlog::info("measuring the wall and simulating it for 5 s");
  report.stability = planner::check_stability(terrain, placed, report.stability_seconds,
                                              report.stability_threshold_m);
  report.metrics =
      planner::measure_wall(site.wall, target, terrain, placed, report.metrics_settings);
  std::vector<model::Stone> unplaced;
  for (std::size_t i = 0; i < n; ++i)
    if (!truth.is_placed(i)) unplaced.push_back(stones[i]);
  {
    // What the controller believed at the end, as a build directory of its own: the wall as
    // its rescans estimated it, with its models (reconstructions, or survey proxies), and the
    // models of the stones it had left. `drystone plan --continue OUT/controller_model` plans
    // on from what the controller knew (e.g. to rerun the step that stopped the build).
    const auto snap = truth.snapshot();
    std::vector<std::shared_ptr<const model::Stone>> models;
    std::vector<physics::PlacedStone> believed;
    std::vector<model::Stone> left;
    for (std::size_t i : placed_index) {
      if (truth.is_lost(i)) continue;
      models.push_back(truth.model(i));
      believed.push_back({models.back().get(), truth.believed_pose(i, snap)});
    }
    for (std::size_t i = 0; i < n; ++i)
      if (!truth.is_placed(i) && !truth.is_excluded(i)) left.push_back(*truth.model(i));
    const auto dir = std::filesystem::path(o.out) / "controller_model";
    planner::write_stones(dir, believed, left);
    planner::write_placements(dir, believed);
  }
  planner::write_build_outputs(o.out, target, placed, report, unplaced);

  std::size_t disturbed_count = 0;
  Json disturbed_ids = Json::array(), self_moved_ids = Json::array();
  for (std::size_t i = 0; i < n; ++i) {
    if (disturbed[i]) {
      ++disturbed_count;
      disturbed_ids.push_back(stones[i].id);
    }
    if (moved_by_itself[i]) self_moved_ids.push_back(stones[i].id);
  }
  const auto report_path = std::filesystem::path(o.out) / "report.json";
  Json doc;
  {
    std::ifstream in(report_path);
    doc = Json::parse(in);
  }
  doc["simulation"] =
      Json{{"simulated_s", hal::to_seconds(heap.now())},
           {"wall_clock_s", seconds_since(wall_start)},
           {"cycles", runtime.stats().cycles},
           {"alerts_total", runtime.stats().alerts},
           {"set_downs_ended_by_contact", runtime.stats().set_down_contacts},
           {"obstacle_contacts", runtime.stats().obstacle_contacts},
           {"transit_contacts", runtime.stats().transit_contacts},
           {"grasps_closed_at_contact", runtime.stats().grasp_contacts},
           {"placements_replanned", runtime.stats().placements_replanned},
           {"stones_set_aside", runtime.stats().stones_set_aside},
           {"mode", o.mode},
           {"machine", in_process ? "in-process simulator" : "heap-sim child process"},
           {"machine_link", in_process ? "inproc" : o.can},
           {"operator", script             ? "script"
                        : console_operator ? "console"
                                           : "simulated"},
           {"script_lines", script ? Json{{"issued", script->issued()},
                                          {"total", script->size()},
                                          {"rules_fired", script->rules_fired()}}
                                   : Json()},
           {"final_state", std::string(to_string(runtime.machine().state()))},
           {"flips", flips.size()},
           {"stones_moved_by_a_turn", flip_moved_others},
           {"safe_stop_resets", resets},
           {"disturbed_stones", disturbed_count},
           {"disturbed_ids", disturbed_ids},
           {"stones_moving_by_themselves", self_moved_ids},
           {"wall_max_shift_after_placement_m", wall_shift},
           {"wall_shifts", wall_shifts},
           {"max_placement_error_m", placement_error},
           {"max_release_error_m", release_error_max},
           {"max_shift_during_retreat_m", retreat_shift_max},
           {"held_stone_back_outs", grasp_motion.back_outs()},
           {"raised_releases", grasp_motion.raised_releases()},
           {"max_release_raise_m", grasp_motion.raised_release_max_m()},
           {"machine_contact_episodes", contact_episode_count},
           {"machine_pushes", pushes},
           {"max_push_m", max_push_m},
           {"ground_truth_steps", world.ground_truth_steps()},
           {"perception",
            perception_json(world.figures(), lidar, grasp_motion.corrected_places(),
                            grasp_motion.rejected_places(), grasp_motion.contact_transfers(),
                            grasp_motion.retimed_intervals(), grasp_motion.start_escapes(),
                            grasp_motion.retreat_lifts())}};
  model::write_file_atomically(report_path, doc.dump(2) + "\n");

  const auto& mt = report.metrics;
  std::cout << fmt::format(
      "placed {} of {} stones ({} more left their place after the release) in {:.0f} s "
      "simulated ({:.0f} s wall clock); {} alerts; {} stones disturbed; largest placement error "
      "{:.3f} m; wall height {:.2f} m; face deviation p95 {:.3f} m; stable {}; stop: {}; "
      "outputs in {}\n",
      report.placements.size(), n, report.fell_after_placement.size(),
      hal::to_seconds(heap.now()), seconds_since(wall_start), runtime.stats().alerts,
      disturbed_count, placement_error, mt.wall_height_m, mt.face_deviation_m.p95,
      report.stability.stable ? "yes" : "no", report.stop_reason, o.out);
}

}  // namespace

void add_simulate_command(CLI::App& app) {
  auto o = std::make_shared<SimulateOptions>();
  auto* cmd = app.add_subcommand(
      "simulate",
      "Build a wall end to end on the simulated HEAP (the controller drives `drystone heap-sim`, "
      "a child process, over cannelloni and UDP VLP-16 packets on loopback, in lockstep); writes "
      "the outputs of `plan` plus events.jsonl");
  cmd->add_option("--site", o->site, "Site file (YAML)")->required()->check(CLI::ExistingFile);
  cmd->add_option("--out", o->out, "Output directory")->required();
  cmd->add_option("--stones", o->stones, "Use this many stones (generated inventory: count)");
  cmd->add_option("--seed", o->seed, "Inventory seed (generated inventories)");
  cmd->add_option("--mode", o->mode,
                  "autonomous: the whole build without a person (a simulated operator answers "
                  "alerts unless --script is given); supervised: every step waits for the "
                  "operator's `step` (from --script, else from stdin)")
      ->check(CLI::IsMember({"autonomous", "supervised"}))
      ->capture_default_str();
  cmd->add_option("--script", o->script,
                  "Operator script: one command per line, `when STATE CMD`, `when pending CMD` "
                  "(see OperatorScript)")
      ->check(CLI::ExistingFile);
  cmd->add_option("--max-sim-time", o->max_sim_s,
                  "Stop after this much simulated time, s (default 600 s per stone)");
  cmd->add_option("--iterations", o->iterations, "OMPL iteration budget per query")
      ->capture_default_str();
  cmd->add_option("--release-height", o->release_height_m,
                  "Let go of a stone this far above its placement, m (default: the built-in "
                  "GraspMotionSettings::release_height_m)");
  cmd->add_option("--threads", o->threads, "Placement planner worker threads")
      ->capture_default_str();
  std::string keys;
  for (const auto& key : planner::planner_setting_keys()) keys += (keys.empty() ? "" : ", ") + key;
  cmd->add_option(
      "--planner-set", o->planner_set,
      "Override a planner setting, KEY=VALUE (repeatable; after the site file's "
      "planner: section; the controller's default differs from `plan` in "
      "robust_offset_m=0.03, robust_tilt_deg=4 and robust_min_stable_share=0.75). Keys: " +
          keys);
  std::string motion_keys;
  for (const auto& key : motion_setting_keys())
    motion_keys += (motion_keys.empty() ? "" : ", ") + key;
  cmd->add_option("--motion-set", o->motion_set,
                  "Override a grasp and motion setting (GraspMotionSettings, SI units), "
                  "KEY=VALUE (repeatable, after --release-height). Keys: " +
                      motion_keys);
  cmd->add_option("--can", o->can,
                  "The simulated HEAP's CAN link, the controller's end: "
                  "cannelloni:127.0.0.1:REMOTE_PORT:LOCAL_PORT starts `drystone heap-sim` as a "
                  "child process on it (port 0: a free one; its VLP-16 packets come over UDP on "
                  "loopback too); inproc runs the simulator in this process. Both in lockstep.")
      ->capture_default_str();
  cmd->add_option("--heap-sim-exe", o->heap_sim_exe,
                  "The drystone executable whose heap-sim the child runs (default: this one)")
      ->check(CLI::ExistingFile);
  cmd->add_option("--digitize", o->digitize,
                  "spin-scan: Digitize picks every surveyed stone up, spins it in front of the "
                  "LiDARs, reconstructs its mesh (Poisson) and sets it back down (paper 3.2); "
                  "simulator-mesh: the simulator's meshes stand in for that (ground truth, "
                  "quicker: no pick-up)")
      ->check(CLI::IsMember({"spin-scan", "simulator-mesh"}))
      ->capture_default_str();
  cmd->callback([cmd, o] { run_simulate(*cmd, *o); });
}

}  // namespace drystone::firmware_like
