// `drystone simulate`: the whole construction on the simulated HEAP. The controller runtime
// (Runtime over the HEAP CAN driver) and the simulator (HeapSimulator) share an in-process CAN
// bus and one simulated clock: each 20 ms control cycle the simulator steps twice (its 10 ms
// period), publishes its ground truth for the services, and the runtime cycles; then the loop
// waits until no planning task is in flight, so planning takes no simulated time and the run is
// deterministic (no wall-clock sleeps). The world and grasp/motion services are
// sim_services.hpp's (placement planner, grasp planner, OMPL pick-and-place; perception steps
// stand in by the simulator's ground truth, see there). Without --script the simulated operator
// answers by itself: it turns a stone over when the flip alert comes (the sim-side flip, as a
// person with another machine would), acknowledges alerts, says "flipped", and after a safe
// stop caused by planning leaves the stone out and resets.
//
// Outputs as `drystone plan` (report.json, asbuilt.ply, target.ply, stones/, placements.json),
// from the simulator's ground truth after the run, plus events.jsonl; report.json also holds
// per-stone execution time and alert count, and a "simulation" section (simulated time, stones
// disturbed by a motion, the wall's largest shift after placement).
#include "drystone/firmware_like/cli.hpp"
#include "drystone/firmware_like/runtime.hpp"
#include "drystone/firmware_like/sim_services.hpp"

#include "drystone/hal/dbc.hpp"
#include "drystone/hal/heap_can_driver.hpp"
#include "drystone/hal/inproc_bus.hpp"
#include "drystone/model/errors.hpp"
#include "drystone/model/machine_model.hpp"
#include "drystone/model/mesh_io.hpp"
#include "drystone/model/site.hpp"
#include "drystone/planner/build_outputs.hpp"
#include "drystone/planner/wall_metrics.hpp"
#include "drystone/sim/heap_simulator.hpp"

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

using Json = nlohmann::ordered_json;

struct SimulateOptions {
  std::string site;
  std::string out;
  std::size_t stones{0};
  std::uint64_t seed{0};
  bool supervised{false};
  std::string script;
  double max_sim_s{0.0};
  unsigned iterations{20000};
  int threads{2};
};

double seconds_since(std::chrono::steady_clock::time_point start) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
}

void run_simulate(CLI::App& command, const SimulateOptions& o) {
  auto site = load_site_with_overrides(command, o.site, o.stones, o.seed);
  if (o.supervised && o.script.empty())
    throw BadInput("--supervised needs --script FILE (the interactive console is not wired yet)");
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
  const model::MachineModel machine = model::MachineModel::load(model::default_machine_urdf_path());
  const hal::Dbc dbc = hal::Dbc::from_file(hal::default_heap_dbc_path());
  const auto terrain = model::build_terrain(site.terrain);
  const auto target = model::build_target_wall(site.wall, terrain);

  hal::InprocNetwork net;
  auto machine_bus = net.open("can");
  auto controller_bus = net.open("can");
  sim::HeapSimConfig sim_config;
  sim_config.seed = site.inventory.seed;
  sim_config.lidars_enabled = false;  // no perception step consumes the LiDARs yet
  sim::HeapSimulator heap(site, machine, dbc, *machine_bus, sim_config);
  const std::size_t n = heap.stone_count();
  std::vector<model::Stone> stones;
  for (std::size_t i = 0; i < n; ++i) stones.push_back(heap.stone(i));
  spdlog::info("site '{}': {} stones on the simulated HEAP", site.name, n);

  SimGroundTruth truth(stones);
  const auto publish = [&] {
    SimGroundTruth::Snapshot s;
    for (std::size_t i = 0; i < n; ++i) s.site_T_stone.push_back(heap.stone_pose(i));
    s.held = heap.held_stone();
    truth.publish(std::move(s));
  };
  publish();
  planner::PlannerSettings planner_settings;
  planner_settings.threads = std::max(1, o.threads);
  SimWorldService world(truth, site, terrain, planner_settings);
  GraspMotionSettings gm_settings;
  gm_settings.budget = planner::PlanningBudget::of_iterations(o.iterations);
  PlannerGraspMotionService grasp_motion(truth, machine, site, terrain, gm_settings);

  hal::HeapDriverConfig dc;
  dc.joint_limits = machine.joint_limits();
  dc.protocol = hal::ProtocolConfig::from_dbc(dbc);
  hal::HeapCanDriver driver(*controller_bus, dbc, dc);
  auto link = make_driver_link(driver);
  tasks::ManualTime time;
  tasks::Executor executor(time, 2);
  std::filesystem::create_directories(o.out);
  std::ofstream events(std::filesystem::path(o.out) / "events.jsonl");
  if (!events) throw BadInput(o.out + ": cannot write events.jsonl");
  EventLog log(&events);
  RuntimeConfig config = RuntimeConfig::from_dbc(dbc);
  config.mode = o.supervised ? fsm::Mode::kSupervised : fsm::Mode::kAutonomous;
  Runtime runtime(*link, executor, world, grasp_motion, log, config);
  runtime.on_console = [](const std::string& line) { spdlog::info("console: {}", line); };

  const auto period = heap.control_period();
  const int steps_per_cycle = std::max<int>(1, static_cast<int>(config.cycle / period));
  const auto step = [&] {
    for (int k = 0; k < steps_per_cycle; ++k) heap.step();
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
  std::map<std::size_t, model::Transform> at_placement;
  fsm::State last_state = runtime.machine().state();
  std::size_t placed_count = 0;
  std::optional<hal::Time> execution_start;
  std::string current_stone;
  std::uint64_t alerts_at_start = 0;
  std::map<std::string, int> flips;
  int resets = 0;
  std::vector<planner::BuildRecord> records;
  std::string stop_reason;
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
    // Planning takes no simulated time: the machine holds still until the workers are done.
    while (executor.active_runs() > 0) std::this_thread::yield();
    if (auto h = heap.held_stone()) touched[*h] = true;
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
      }
      if (state == fsm::State::kGrasp && !execution_start) {
        execution_start = heap.now();  // from the first grasp move to the release
        alerts_at_start = runtime.stats().alerts;
        current_stone = selected_stone();
      }
      if (state == fsm::State::kAwaitFlip) {
        // The person with another machine turns the stone over where it lies (sim-side).
        const auto id = grasp_motion.last_flip_stone();
        const auto i = id ? truth.index_of(*id) : std::nullopt;
        if (i && heap.flip_stone(*i)) {
          touched[*i] = true;
          ++flips[*id];
          spdlog::info("simulated operator: stone {} turned over (flip {})", *id, flips[*id]);
        }
        if (!script) {
          for (std::uint16_t a : m.open_alerts()) runtime.post_command("ack " + std::to_string(a));
          runtime.post_command(i && flips[*id] <= 2 ? "flipped" : "skip");
        }
      }
      if (state == fsm::State::kSafeStop && !script) {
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
        execution_start.reset();
      }
      if (state == fsm::State::kSelect) execution_start.reset();  // skipped: start again
      last_state = state;
    }
    if (m.stones_placed() > placed_count) {
      placed_count = m.stones_placed();
      const std::string id = current_stone;
      planner::BuildRecord rec;
      rec.stone_id = id;
      if (const auto plan = world.last_plan(id)) {
        rec.site_T_stone = plan->placement.site_T_stone;
        rec.score = plan->placement.metrics.score;
        rec.score_terms = {{"under_gap_m", plan->placement.metrics.under_gap_m},
                           {"face_gap_m", plan->placement.metrics.face_gap_m},
                           {"height_m", plan->placement.metrics.height_m},
                           {"icp_fitness_m2", plan->placement.metrics.icp_fitness_m2}};
        for (const auto& [name, count] : plan->stage_counts)
          rec.candidates.push_back({name, count});
        rec.planning_s = plan->planning_s;
      }
      rec.execution_s = execution_start ? hal::to_seconds(heap.now() - *execution_start) : 0.0;
      rec.alert_count = static_cast<std::size_t>(runtime.stats().alerts - alerts_at_start);
      spdlog::info(
          "stone {} of {}: {} released; planning {:.1f} s placement + {:.1f} s grasp/motion "
          "(wall clock), execution {:.1f} s (simulated), {} alerts",
          placed_count, n, id, rec.planning_s, grasp_motion.planning_s(id), *rec.execution_s,
          *rec.alert_count);
      records.push_back(std::move(rec));
      execution_start.reset();
    }
    if (script)
      if (auto c = script->next(m)) runtime.post_command(*c);
    // Collision check on the ground truth: a stone that no one handled must not move.
    for (std::size_t i = 0; i < n; ++i) {
      if (touched[i] || truth.is_placed(i)) continue;
      if ((heap.stone_pose(i).translation() - initial[i].translation()).norm() > 0.03)
        disturbed[i] = true;
    }
    for (std::size_t i : truth.placed())
      if (!at_placement.count(i)) at_placement[i] = heap.stone_pose(i);
  }
  // Let the arm come to rest and the last stone settle.
  runtime.begin_shutdown(heap.now());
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
  for (auto& rec : records)  // keep only records of stones the world counts as placed
    if (auto i = truth.index_of(rec.stone_id); i && truth.is_placed(*i))
      report.placements.push_back(rec);
  // How far each stone ended from where the planner put it (release, settling, nudges).
  double placement_error = 0.0;
  for (const auto& rec : report.placements)
    if (auto i = truth.index_of(rec.stone_id))
      placement_error =
          std::max(placement_error,
                   (heap.stone_pose(*i).translation() - rec.site_T_stone.translation()).norm());
  double wall_shift = 0.0;
  for (const auto& [i, pose] : at_placement)
    wall_shift =
        std::max(wall_shift, (heap.stone_pose(i).translation() - pose.translation()).norm());
  spdlog::info("measuring the wall and simulating it for 5 s");
  report.stability = planner::check_stability(terrain, placed, report.stability_seconds,
                                              report.stability_threshold_m);
  report.metrics =
      planner::measure_wall(site.wall, target, terrain, placed, report.metrics_settings);
  std::vector<model::Stone> unplaced;
  for (std::size_t i = 0; i < n; ++i)
    if (!truth.is_placed(i)) unplaced.push_back(stones[i]);
  planner::write_build_outputs(o.out, target, placed, report, unplaced);

  std::size_t disturbed_count = 0;
  Json disturbed_ids = Json::array();
  for (std::size_t i = 0; i < n; ++i)
    if (disturbed[i]) {
      ++disturbed_count;
      disturbed_ids.push_back(stones[i].id);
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
           {"final_state", std::string(to_string(runtime.machine().state()))},
           {"flips", flips.size()},
           {"safe_stop_resets", resets},
           {"disturbed_stones", disturbed_count},
           {"disturbed_ids", disturbed_ids},
           {"wall_max_shift_after_placement_m", wall_shift},
           {"max_placement_error_m", placement_error},
           {"ground_truth_steps",
            {"survey", "digitize", "relocalize", "relocalize_stone", "localize_in_grapple"}}};
  model::write_file_atomically(report_path, doc.dump(2) + "\n");

  const auto& mt = report.metrics;
  std::cout << fmt::format(
      "placed {} of {} stones in {:.0f} s simulated ({:.0f} s wall clock); {} alerts; {} stones "
      "disturbed; largest placement error {:.3f} m; wall height {:.2f} m; face deviation p95 "
      "{:.3f} m; stable {}; stop: {}; "
      "outputs in {}\n",
      placed.size(), n, hal::to_seconds(heap.now()), seconds_since(wall_start),
      runtime.stats().alerts, disturbed_count, placement_error, mt.wall_height_m,
      mt.face_deviation_m.p95, report.stability.stable ? "yes" : "no", report.stop_reason, o.out);
}

}  // namespace

void add_simulate_command(CLI::App& app) {
  auto o = std::make_shared<SimulateOptions>();
  auto* cmd = app.add_subcommand(
      "simulate",
      "Build a wall end to end on the simulated HEAP (controller + simulator over an in-process "
      "CAN bus, lockstep); writes the outputs of `plan` plus events.jsonl");
  cmd->add_option("--site", o->site, "Site file (YAML)")->required()->check(CLI::ExistingFile);
  cmd->add_option("--out", o->out, "Output directory")->required();
  cmd->add_option("--stones", o->stones, "Use this many stones (generated inventory: count)");
  cmd->add_option("--seed", o->seed, "Inventory seed (generated inventories)");
  cmd->add_flag("--supervised", o->supervised, "Step-through supervised mode (needs --script)");
  cmd->add_option("--script", o->script, "Operator script (see OperatorScript)")
      ->check(CLI::ExistingFile);
  cmd->add_option("--max-sim-time", o->max_sim_s,
                  "Stop after this much simulated time, s (default 600 s per stone)");
  cmd->add_option("--iterations", o->iterations, "OMPL iteration budget per query")
      ->capture_default_str();
  cmd->add_option("--threads", o->threads, "Placement planner worker threads")
      ->capture_default_str();
  cmd->callback([cmd, o] { run_simulate(*cmd, *o); });
}

}  // namespace drystone::firmware_like
