// `drystone plan`: builds a whole wall virtually, stone by stone (paper Fig. 11): plan the next
// stone, place it in the ODE world, let it settle, update the as-built model from the settled
// poses, repeat until the inventory is used or nothing fits; by default keeping the best three
// partial walls (planner::search_build). Planning time is measured here, in the runtime layer:
// the planner itself never reads a clock.
#include "drystone/firmware_like/cli.hpp"

#include "drystone/model/site.hpp"
#include "drystone/planner/build_outputs.hpp"
#include "drystone/planner/build_search.hpp"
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
  // The build search (session 27): 3 x 3 built higher walls than the greedy build on all three
  // paper-wall seeds (1.0 / 0.75 / 0.75 m against 0.75 / 0.5 / 0.5 m) at about 5 times the time;
  // on the rigid terrain contacts of session 28, 0.75 / 0.75 / 0.5 m in 15-24 min.
  int beam_width{3};  // partial walls the build search keeps (1: greedy)
  int branching{3};   // placements it tries for each (1 with beam 1: the paper's greedy build)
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
  // Planner settings: the wall-building ones (planner::wall_building_settings: the library's
  // defaults and the measured additions), then the site's `planner:` section, then
  // --planner-set; all checked before any work starts.
  planner::PlannerSettings settings = planner::wall_building_settings();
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

  // The virtual build: a beam search over partial walls by default, greedy (plan, settle in the
  // whole wall in ODE, repeat) with --beam-width 1 --branching 1 (planner/build_search.hpp).
  planner::BuildState start;
  for (std::size_t k = 0; k < in_wall_at_start; ++k) {
    start.wall.push_back(k);
    start.site_T_wall.push_back(wall_poses[k]);
  }
  for (std::size_t i = in_wall_at_start; i < stones.size(); ++i) start.available.push_back(i);
  planner::BuildSearchSettings search;
  search.beam_width = o.beam_width;
  search.branching = o.branching;
  search.max_settle_in_wall_m = kMaxSettleInWall_m;
  planner::validate(search);
  const bool searching = search.beam_width > 1 || search.branching > 1;
  if (searching)
    spdlog::info("build search: {} partial walls kept, {} placements tried for each",
                 search.beam_width, search.branching);
  const auto build_started = std::chrono::steady_clock::now();
  const planner::BuildSearchInputs inputs{
      .planner = placement_planner,
      .wall = wall,
      .stones = stones,
      .attributes = attributes,
      .terrain = terrain,
      .wall_spec = site.wall,
      .target = target,
      .seconds_now = [build_started] { return seconds_since(build_started); },
      .progress =
          [&](const planner::BuildSearchProgress& p) {
            if (!p.best) return;
            const auto& best = *p.best;
            if (!p.best_plan) {  // the best wall's last try left its place
              spdlog::warn("stone {} of {}: {} left its place when settled in the wall; taken out",
                           best.wall.size() + 1, stones.size(), stones[best.fallen.back()].id);
              return;
            }
            if (best.records.empty()) return;
            const auto& record = best.records.back();
            const auto& pose = best.site_T_wall.back().translation();
            const std::string search_text =
                searching ? fmt::format(
                                " (best of {} walls: value {:.2f}, height {:.2f} m; {} plans, {} "
                                "ended)",
                                p.beam, p.best_value, p.best_wall_height_m, p.plans, p.ended)
                          : std::string();
            spdlog::info(
                "stone {} of {}: {} ({:.0f} kg) at ({:.2f}, {:.2f}, {:.2f}) score {:.3f}, {:.1f} "
                "s{} [{}]",
                best.wall.size(), stones.size(), record.stone_id, stones[best.wall.back()].mass(),
                pose.x(), pose.y(), pose.z(), record.score, record.planning_s, search_text,
                p.best_plan ? planner::stage_summary(*p.best_plan) : std::string());
          },
  };
  const planner::BuildSearchResult built = planner::search_build(inputs, std::move(start), search);
  const planner::BuildState& wall_built = built.best;
  spdlog::info("stone {} of {}: {} ({}) after {:.1f} s of building{}", wall_built.wall.size() + 1,
               stones.size(), wall_built.stop_reason,
               wall_built.stop_detail.empty() ? "every stone placed" : wall_built.stop_detail,
               seconds_since(build_started),
               searching ? fmt::format("; the search ran {} plans, settled {} placements, {} walls "
                                       "ended",
                                       built.plans, built.placements, built.walls_ended)
                         : std::string());
  if (searching && !built.greedy.stop_reason.empty())
    spdlog::info(
        "the greedy build's wall: {} stones, {:.2f} m high ({}); the search's: {} stones, "
        "{:.2f} m high{}",
        built.greedy.wall.size(), built.greedy.wall_height_m, built.greedy.stop_reason,
        wall_built.wall.size(), wall_built.wall_height_m,
        wall_built.greedy ? " (the greedy wall)" : "");
  std::vector<physics::PlacedStone> placed;
  for (std::size_t k = 0; k < wall_built.wall.size(); ++k)
    placed.push_back({&stones[wall_built.wall[k]], wall_built.site_T_wall[k]});
  const std::vector<std::size_t>& available = wall_built.available;
  const std::vector<std::size_t>& fallen = wall_built.fallen;

  planner::BuildReport report;
  report.site_name = site.name;
  report.seed = site.inventory.seed;
  report.stones_available = stones.size();
  report.continued_from = o.continue_from;
  report.stones_in_wall_at_start = in_wall_at_start;
  report.stop_reason = wall_built.stop_reason;
  report.placements = wall_built.records;
  for (auto i : fallen) report.fell_after_placement.push_back(stones[i].id);
  report.search_beam_width = search.beam_width;
  report.search_branching = search.branching;
  report.search_plans = built.plans;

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
  plan->add_option("--beam-width", options->beam_width,
                   "Partial walls the virtual build keeps at each stone (default 3; 1 with "
                   "--branching 1: the paper's greedy build; more: a beam search ranked by how "
                   "much of both faces each covers)")
      ->check(CLI::Range(1, 100));
  plan->add_option("--branching", options->branching,
                   "Placements tried for each partial wall (default 3): the planner's best, "
                   "then its ranked alternatives of other stones or places")
      ->check(CLI::Range(1, 100));
  plan->add_option("--threads", options->threads,
                   "Worker threads for candidate evaluation (default: all cores)");
  std::string keys;
  for (const auto& key : planner::planner_setting_keys()) keys += (keys.empty() ? "" : ", ") + key;
  plan->add_option("--planner-set", options->planner_set,
                   "Override a planner setting, KEY=VALUE (repeatable; after the site file's "
                   "planner: section; plan's defaults differ from the library's in "
                   "face_inset_m=-0.02, whole_wall_check_s=3, snug_joint_max_m=0.15, "
                   "min_joint_slot_m=0.45, weight_face_cover=0.5, "
                   "relax_joint_rules_when_stuck=true, relax_slot_rule_when_stuck=true, "
                   "push_by_near_face=true and gap_closing_inventory_fraction=0.9). "
                   "Keys: " +
                       keys);
  plan->callback([plan, options] { run_plan(*plan, *options); });
}

}  // namespace drystone::firmware_like
