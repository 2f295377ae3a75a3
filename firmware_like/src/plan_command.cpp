// `drystone plan`: builds a whole wall virtually, stone by stone (paper Fig. 11): plan the next
// stone, place it in the ODE world, let it settle, update the as-built model from the settled
// poses, repeat until the inventory is used or nothing fits. Planning time is measured here, in
// the runtime layer: the planner itself never reads a clock.
#include "drystone/firmware_like/cli.hpp"

#include "drystone/model/site.hpp"
#include "drystone/physics/world.hpp"
#include "drystone/planner/build_outputs.hpp"
#include "drystone/planner/placement_planner.hpp"
#include "drystone/planner/planner_settings_yaml.hpp"
#include "drystone/planner/wall_metrics.hpp"

#include <spdlog/spdlog.h>

#include <chrono>
#include <filesystem>
#include <iostream>
#include <memory>
#include <thread>

namespace drystone::firmware_like {
namespace {

struct PlanOptions {
  std::string site;
  std::string out;
  std::size_t stones{0};
  std::uint64_t seed{0};
  bool seed_given{false};
  int threads{0};
  std::vector<std::string> planner_set;  // KEY=VALUE overrides of the site's planner settings
  std::string continue_from;             // an earlier build directory to build on
};

// A stone that moves more than this when settled in the whole wall has left its place.
constexpr double kMaxSettleInWall_m = 0.15;

double seconds_since(std::chrono::steady_clock::time_point start) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
}

}  // namespace

model::SiteSpec load_site_with_overrides(const CLI::App& command, const std::string& site_file,
                                         std::size_t stones, std::uint64_t seed) {
  auto site = model::load_site(site_file);
  if (command.count("--seed")) {
    if (site.inventory.kind != model::InventorySpec::Kind::kGenerated)
      throw BadInput("--seed applies to generated inventories; site '" + site.name +
                     "' loads meshes from a directory");
    site.inventory.seed = seed;
  }
  if (command.count("--stones")) {
    if (stones == 0) throw BadInput("--stones must be at least 1");
    site.inventory.count = stones;
  }
  return site;
}

namespace {

void run_plan(CLI::App& command, const PlanOptions& o) {
  auto site = load_site_with_overrides(command, o.site, o.stones, o.seed);
  // Planner settings: the virtual build's defaults, then the site's `planner:` section, then
  // --planner-set; all checked before any work starts. The virtual build sets its stones 2 cm
  // proud of the face (more of each rounded face within the report's 10 cm "covered" band),
  // checks the whole wall for every placement (3 s; session 7), lays its face stones snug
  // against a neighbour or the wall end on one side (within 15 cm) leaving the other side
  // closed or at least 45 cm open, and favours stones that cover new target face (0.5 per
  // m^2; session 11): paper-wall seeds 1-3 then place 26 / 21 / 21, all stable, wall height
  // 0.75 / 0.75 / 0.5 m, face deviation p95 0.13 / 0.14 / 0.08 m below it; seed 1 without the
  // joint rules and the cover term: 20 placed, 0 m (docs/status.md). The controller keeps the
  // library defaults (its 6-stone run placed 5 of 6 with the first two, 6 of 6 without).
  planner::PlannerSettings settings;
  settings.face_inset_m = -0.02;
  settings.whole_wall_check_s = 3.0;
  settings.snug_joint_max_m = 0.15;
  settings.min_joint_slot_m = 0.45;
  settings.weight_face_cover = 0.5;
  // Session 14: a step stuck on the joint rules is planned again without them: 29 / 23 / 29
  // placed on seeds 1-3 (26 / 21 / 21 without), all stable, 0.75 m on all three.
  settings.relax_joint_rules_when_stuck = true;
  // Session 16: and then without the opposite-face slot rule: 28 / 25 / 31 placed (28 / 24 /
  // 31 without), the walls otherwise the same.
  settings.relax_slot_rule_when_stuck = true;
  // Session 17: the push onto the face measures the rim's own face (a bug fix); seeds 1-3
  // placed exactly the same walls with it.
  settings.push_by_near_face = true;
  planner::apply_planner_yaml(site.planner_yaml, site.source, settings);
  planner::apply_planner_overrides(o.planner_set, "--planner-set", settings);
  const auto terrain = model::build_terrain(site.terrain);
  const auto target = model::build_target_wall(site.wall, terrain);
  const planner::WallGeometry wall(site.wall, terrain);
  // A continued build: the earlier directory's wall first (placed), then the stones it left,
  // all from its stones/ meshes; otherwise the site's inventory.
  std::vector<model::Stone> stones;
  std::vector<model::Transform> wall_poses;
  if (!o.continue_from.empty()) {
    if (command.count("--stones") || command.count("--seed"))
      throw BadInput("--continue takes its stones from " + o.continue_from +
                     "/stones; --stones and --seed do not apply");
    std::error_code ec;
    if (std::filesystem::equivalent(o.continue_from, o.out, ec))
      throw BadInput("--out " + o.out + " is the build being continued; give another directory");
    auto built = planner::read_built_wall(o.continue_from, site.inventory.density_kg_m3);
    stones = std::move(built.wall);
    wall_poses = std::move(built.site_T_wall);
    for (auto& s : built.unplaced) stones.push_back(std::move(s));
    spdlog::info("continuing {}: {} stones in its wall, {} left to place", o.continue_from,
                 wall_poses.size(), stones.size() - wall_poses.size());
  } else {
    stones = model::build_inventory(site.inventory);
  }
  const std::size_t in_wall_at_start = wall_poses.size();
  spdlog::info("site '{}': {} stones, wall {:.1f} m long x {:.1f} m high", site.name, stones.size(),
               wall.length(), wall.height());

  settings.threads =
      o.threads > 0 ? o.threads : std::max(1, int(std::thread::hardware_concurrency()));
  planner::AttributeSettings attribute_settings;
  attribute_settings.fpfh_radius_m = settings.fpfh_radius_m;
  const auto start_attributes = std::chrono::steady_clock::now();
  std::vector<planner::StoneAttributes> attributes(stones.size());
  for (std::size_t i = in_wall_at_start; i < stones.size(); ++i) {
    attributes[i] = planner::compute_stone_attributes(stones[i], attribute_settings);
    const std::size_t done = i + 1 - in_wall_at_start, all = stones.size() - in_wall_at_start;
    if (done % 10 == 0 || done == all)
      spdlog::info("stone attributes: {} of {} ({:.1f} s)", done, all,
                   seconds_since(start_attributes));
  }
  const planner::PlacementPlanner placement_planner(wall, terrain, settings);

  // The as-built wall lives in one persistent ODE world: each placed stone settles there and
  // nudges its neighbours, and the next plan starts from those settled poses.
  physics::PhysicsWorld world;
  world.set_terrain(terrain);
  std::vector<physics::BodyId> bodies;
  std::vector<physics::PlacedStone> placed;
  std::vector<std::size_t> fallen;  // accepted by the planner, rolled off in the whole wall
  std::vector<std::size_t> available;
  for (std::size_t i = in_wall_at_start; i < stones.size(); ++i) available.push_back(i);
  // The earlier wall joins this world where the directory puts it. It is not settled first:
  // its first plan sees the poses as given (a `drystone plan` wall was at rest already; a
  // controller's model is planned on as the controller measured it, the planner's as-built
  // reconciliation included), and it settles with the first stone placed on it.
  for (std::size_t k = 0; k < in_wall_at_start; ++k) {
    bodies.push_back(world.add_stone(stones[k], wall_poses[k], physics::Motion::kDynamic));
    placed.push_back({&stones[k], wall_poses[k]});
  }

  planner::BuildReport report;
  report.site_name = site.name;
  report.seed = site.inventory.seed;
  report.stones_available = stones.size();
  report.continued_from = o.continue_from;
  report.stones_in_wall_at_start = in_wall_at_start;
  report.stop_reason = "inventory_used";
  while (!available.empty()) {
    const auto started = std::chrono::steady_clock::now();
    const auto result = placement_planner.plan(attributes, available, placed);
    const double planning_s = seconds_since(started);
    if (result.status != planner::PlanStatus::kPlaced) {
      report.stop_reason = planner::to_string(result.status);
      spdlog::info("stone {} of {}: {} ({}) after {:.1f} s [{}]", placed.size() + 1, stones.size(),
                   planner::to_string(result.status), result.reason, planning_s,
                   planner::stage_summary(result));
      break;
    }
    const auto& best = result.ranked.front();
    const auto& stone = stones[best.stone_index];
    const physics::BodyId body =
        world.add_stone(stone, best.settled_site_T_stone, physics::Motion::kDynamic);
    physics::RestCriteria rest;
    rest.max_time_s = 3.0;
    world.run_until_rest(rest);
    available.erase(std::find(available.begin(), available.end(), best.stone_index));
    // The planner validates a candidate among its neighbours only; in the whole wall it can
    // still roll off. Such a stone is taken out (of the wall and of the inventory) and reported.
    const model::Transform rest_pose = world.pose(body);
    const double moved = (rest_pose.translation() - best.settled_site_T_stone.translation()).norm();
    if (moved > kMaxSettleInWall_m || wall.outside_distance(rest_pose.translation()) > 0.0) {
      spdlog::warn(
          "stone {} of {}: {} left its place when settled in the wall (moved {:.2f} m); "
          "taken out [{}]",
          placed.size() + 1, stones.size(), stone.id, moved, planner::stage_summary(result));
      world.remove_body(body);
      world.run_until_rest(rest);
      for (std::size_t k = 0; k < placed.size(); ++k)
        placed[k].site_T_stone = world.pose(bodies[k]);
      report.fell_after_placement.push_back(stone.id);
      fallen.push_back(best.stone_index);
      continue;
    }
    bodies.push_back(body);
    placed.push_back({&stone, {}});
    for (std::size_t k = 0; k < placed.size(); ++k) placed[k].site_T_stone = world.pose(bodies[k]);

    planner::BuildRecord record;
    record.stone_id = stone.id;
    record.site_T_stone = best.site_T_stone;
    record.score = best.metrics.score;
    record.score_terms = {{"under_gap_m", best.metrics.under_gap_m},
                          {"face_gap_m", best.metrics.face_gap_m},
                          {"height_m", best.metrics.height_m},
                          {"course_step_m", best.metrics.course_step_m},
                          {"face_cover_m2", best.metrics.face_cover_m2},
                          {"pair_depth_mismatch_m", best.metrics.pair_depth_mismatch_m},
                          {"icp_fitness_m2", best.metrics.icp_fitness_m2}};
    for (const auto& [name, count] : result.stage_counts)
      record.candidates.push_back({name, count});
    record.planning_s = planning_s;
    report.placements.push_back(record);
    const auto& p = placed.back().site_T_stone.translation();
    spdlog::info(
        "stone {} of {}: {} ({:.0f} kg) at ({:.2f}, {:.2f}, {:.2f}) score {:.3f}, {:.1f} s [{}]",
        placed.size(), stones.size(), stone.id, stone.mass(), p.x(), p.y(), p.z(),
        best.metrics.score, planning_s, planner::stage_summary(result));
  }

  spdlog::info("measuring the wall and simulating it for 5 s");
  report.stability = planner::check_stability(terrain, placed, report.stability_seconds,
                                              report.stability_threshold_m);
  report.metrics =
      planner::measure_wall(site.wall, target, terrain, placed, report.metrics_settings);
  // Unplaced and fallen stones keep their meshes in stones/, so a designer can continue.
  std::vector<model::Stone> unplaced;
  for (auto i : available) unplaced.push_back(stones[i]);
  for (auto i : fallen) unplaced.push_back(stones[i]);
  planner::write_build_outputs(o.out, target, placed, report, unplaced);
  const auto& m = report.metrics;
  std::cout << fmt::format(
      "placed {} of {} stones; wall height {:.2f} m; face deviation p50 {:.3f} p95 {:.3f} max "
      "{:.3f} m; "
      "coverage {:.2f}; void fraction {:.2f}; stable {} (max settle {:.3f} m); outputs in {}\n",
      placed.size(), stones.size(), m.wall_height_m, m.face_deviation_m.p50, m.face_deviation_m.p95,
      m.face_deviation_m.max, m.face_coverage, m.void_fraction,
      report.stability.stable ? "yes" : "no", report.stability.max_settle_displacement_m, o.out);
}

}  // namespace

void add_plan_command(CLI::App& app) {
  auto options = std::make_shared<PlanOptions>();
  auto* plan = app.add_subcommand(
      "plan",
      "Plan and virtually build a whole wall on a site (ODE-settled), write report and meshes");
  plan->add_option("--site", options->site, "Site file (YAML)")
      ->required()
      ->check(CLI::ExistingFile);
  plan->add_option("--out", options->out, "Output directory")->required();
  plan->add_option("--stones", options->stones,
                   "Use this many stones (generated inventory: count; directory: first N)");
  plan->add_option("--seed", options->seed, "Inventory seed (generated inventories)");
  plan->add_option("--continue", options->continue_from,
                   "Build on the wall of an earlier build directory (its placements.json and "
                   "stones/): its wall stones are placed, the stones it left are the inventory; "
                   "add more stone meshes to its stones/ to continue with them")
      ->check(CLI::ExistingDirectory);
  plan->add_option("--threads", options->threads,
                   "Worker threads for candidate evaluation (default: all cores)");
  std::string keys;
  for (const auto& key : planner::planner_setting_keys()) keys += (keys.empty() ? "" : ", ") + key;
  plan->add_option("--planner-set", options->planner_set,
                   "Override a planner setting, KEY=VALUE (repeatable; after the site file's "
                   "planner: section; plan's defaults differ from the library's in "
                   "face_inset_m=-0.02, whole_wall_check_s=3, snug_joint_max_m=0.15, "
                   "min_joint_slot_m=0.45, weight_face_cover=0.5, "
                   "relax_joint_rules_when_stuck=true, relax_slot_rule_when_stuck=true and "
                   "push_by_near_face=true). "
                   "Keys: " +
                       keys);
  plan->callback([plan, options] { run_plan(*plan, *options); });
}

}  // namespace drystone::firmware_like
