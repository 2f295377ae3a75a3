// `drystone stones generate|info`: the stone inventory from the command line.
#include "drystone/firmware_like/cli.hpp"

#include "drystone/model/mesh_io.hpp"
#include "drystone/model/site.hpp"
#include "drystone/model/stone_generator.hpp"
#include "drystone/perception/params.hpp"
#include "drystone/planner/build_outputs.hpp"
#include "drystone/planner/face_capacity.hpp"
#include "drystone/planner/placement_planner.hpp"
#include "drystone/planner/planner_settings_yaml.hpp"
#include "drystone/planner/wall_metrics.hpp"

#include <spdlog/spdlog.h>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <memory>
#include <thread>

namespace drystone::firmware_like {
namespace {

struct GenerateOptions {
  std::string site;
  std::size_t count{40};
  std::uint64_t seed{1};
  double mass_min_kg{230.0};
  double mass_max_kg{1548.0};
  double density_kg_m3{model::kGneissDensity_kg_m3};
  std::string out;
};

nlohmann::json inventory_summary(const std::vector<model::Stone>& stones) {
  double total = 0.0, volume = 0.0, lightest = 1e300, heaviest = 0.0, longest = 0.0;
  for (const auto& s : stones) {
    total += s.mass();
    volume += s.mass_properties.volume;
    lightest = std::min(lightest, s.mass());
    heaviest = std::max(heaviest, s.mass());
    longest = std::max(longest, s.extents().maxCoeff());
  }
  return {{"stones", stones.size()},
          {"mass_kg",
           {{"min", lightest},
            {"mean", total / double(stones.size())},
            {"max", heaviest},
            {"total", total}}},
          {"volume_m3_total", volume},
          {"longest_extent_m", longest}};
}

void run_generate(CLI::App& command, const GenerateOptions& o) {
  model::StoneGeneratorSettings settings;
  std::vector<model::Stone> stones;
  if (!o.site.empty()) {
    // The site's inventory section is the default; explicit flags override it.
    const auto site = model::load_site(o.site);
    if (site.inventory.kind == model::InventorySpec::Kind::kGenerated) {
      settings = model::generator_settings(site.inventory);
    } else {
      spdlog::info("site '{}' uses a mesh directory; loading it instead of generating", site.name);
      stones = model::build_inventory(site.inventory);
    }
  }
  if (command.count("--count")) settings.count = o.count;
  if (command.count("--seed")) settings.seed = o.seed;
  if (command.count("--mass-min")) settings.mass_min_kg = o.mass_min_kg;
  if (command.count("--mass-max")) settings.mass_max_kg = o.mass_max_kg;
  if (command.count("--density")) settings.density_kg_m3 = o.density_kg_m3;
  if (stones.empty()) {
    settings.validate();
    spdlog::info("generating {} stones (seed {}, {:.0f}-{:.0f} kg, {:.0f} kg/m3)", settings.count,
                 settings.seed, settings.mass_min_kg, settings.mass_max_kg, settings.density_kg_m3);
    for (std::size_t i = 0; i < settings.count; ++i) {
      // One at a time so that progress is visible on large inventories.
      stones.push_back(model::generate_stone_at(settings, i));
      if ((i + 1) % 10 == 0 || i + 1 == settings.count)
        spdlog::info("  stone {} of {}", i + 1, settings.count);
    }
  }
  const auto entries = model::write_inventory(o.out, stones);
  auto summary = inventory_summary(stones);
  summary["directory"] = o.out;
  summary["inventory"] = (std::filesystem::path(o.out) / "inventory.json").string();
  model::write_file_atomically(std::filesystem::path(o.out) / "summary.json",
                               summary.dump(2) + "\n");
  spdlog::info("wrote {} stones to {}", entries.size(), o.out);
  std::cout << summary.dump(2) << std::endl;
}

struct InfoOptions {
  std::vector<std::string> files;
  double scale{1.0};
  double density_kg_m3{model::kGneissDensity_kg_m3};
};

nlohmann::json stone_info(const std::string& file, const InfoOptions& o) {
  auto mesh = model::read_mesh(file);
  mesh.scale(o.scale);
  model::weld_vertices(mesh, 1e-9);
  const auto raw = model::analyze_mesh(mesh);
  nlohmann::json info = {{"file", file},
                         {"vertices", raw.vertex_count},
                         {"faces", raw.face_count},
                         {"closed", raw.closed()},
                         {"manifold", raw.manifold()},
                         {"consistently_oriented", raw.consistently_oriented()},
                         {"degenerate_faces", raw.degenerate_faces},
                         {"boundary_edges", raw.boundary_edges},
                         {"components", raw.components},
                         {"scale", o.scale}};
  // Attributes come from the cleaned stone (largest component, degenerate faces removed), as
  // the planner would use it; report null where the cleaned mesh still is no solid.
  try {
    const auto stone = model::make_stone(std::filesystem::path(file).stem().string(),
                                         std::move(mesh), o.density_kg_m3);
    const auto& p = stone.mass_properties;
    const Eigen::Vector3d e = stone.extents();
    const Eigen::Vector3d c = stone.canonical_T_source.inverse().translation();
    info["solid"] = true;
    info["volume_m3"] = p.volume;
    info["mass_kg"] = p.mass;
    info["density_kg_m3"] = o.density_kg_m3;
    info["extents_m"] = {e.x(), e.y(), e.z()};
    info["center_of_mass_m"] = {c.x(), c.y(), c.z()};
    info["inertia_kg_m2"] = {p.inertia(0, 0), p.inertia(1, 1), p.inertia(2, 2)};
    info["surface_area_m2"] = stone.mesh.surface_area();
  } catch (const std::invalid_argument& e) {
    info["solid"] = false;
    info["volume_m3"] = nullptr;
    info["mass_kg"] = nullptr;
    info["problem"] = e.what();
  }
  return info;
}

struct CapacityOptions {
  std::string site;
  std::string out;
  int threads{static_cast<int>(std::max(1u, std::thread::hardware_concurrency()))};
  double grid_m{0.02};
  int directions{300};
  double height_m{0.0};  // 0: the highest
  std::string plan;      // a plan output directory to compare with
  std::size_t stones{40};
  std::uint64_t seed{1};
};

nlohmann::json patch_json(const planner::FacePatch& p) {
  return {{"area_m2", p.area_m2},
          {"extent_m", p.extent_m},
          {"direction", {p.direction.x(), p.direction.y(), p.direction.z()}}};
}

// How much of each placed stone's bound a built wall uses: the wall of `dir`/placements.json
// is measured as report.json is (measure_wall) and each covered sample is put to the stone its
// ray hit.
nlohmann::json plan_use(const std::string& dir, const model::SiteSpec& site,
                        const std::vector<model::Stone>& stones, const model::TargetWall& target,
                        const model::Heightfield& terrain, const planner::HeightCapacity& bounds) {
  const auto entries =
      planner::read_placements_json((std::filesystem::path(dir) / "placements.json").string());
  std::vector<physics::PlacedStone> placed;
  std::vector<std::size_t> stone_of;
  for (const auto& e : entries) {
    const auto it = std::find_if(stones.begin(), stones.end(),
                                 [&](const model::Stone& s) { return s.id == e.id; });
    if (it == stones.end())
      throw InputError(dir + "/placements.json: stone '" + e.id +
                       "' is not in the inventory of site '" + site.name + "'");
    placed.push_back({&*it, e.site_T_stone});
    stone_of.push_back(static_cast<std::size_t>(it - stones.begin()));
  }
  planner::MetricsSettings metrics_settings;
  const auto metrics = planner::measure_wall(site.wall, target, terrain, placed, metrics_settings);
  const double cell = metrics_settings.face_grid_m * metrics_settings.face_grid_m;
  nlohmann::json rows = nlohmann::json::array();
  double cover_total = 0.0, bound_placed = 0.0, bound_left = 0.0;
  std::vector<bool> is_placed(stones.size(), false);
  for (std::size_t k = 0; k < placed.size(); ++k) {
    const auto& c = bounds.stones[stone_of[k]];
    is_placed[stone_of[k]] = true;
    const double cover = double(metrics.covered_samples_by_stone[k]) * cell;
    cover_total += cover;
    bound_placed += c.bound_m2();
    rows.push_back({{"id", c.id},
                    {"cover_m2", cover},
                    {"bound_m2", c.bound_m2()},
                    {"use", c.bound_m2() > 0.0 ? cover / c.bound_m2() : 0.0}});
  }
  for (std::size_t i = 0; i < stones.size(); ++i)
    if (!is_placed[i]) bound_left += bounds.stones[i].bound_m2();
  spdlog::info(
      "plan {}: {} stones cover {:.2f} m2 of face ({:.0f} % of their bound {:.2f} m2); "
      "wall height {:.2f} m; the {} stones left could add at most {:.2f} m2",
      dir, placed.size(), cover_total,
      bound_placed > 0.0 ? 100.0 * cover_total / bound_placed : 0.0, bound_placed,
      metrics.wall_height_m, stones.size() - placed.size(), bound_left);
  return {{"directory", dir},
          {"stones_placed", placed.size()},
          {"wall_height_m", metrics.wall_height_m},
          {"cover_m2", cover_total},
          {"bound_placed_m2", bound_placed},
          {"use", bound_placed > 0.0 ? cover_total / bound_placed : 0.0},
          {"bound_left_m2", bound_left},
          {"bounds_at_height_m", bounds.height_m},
          {"per_stone", rows}};
}

// A plan's stones are the site's inventory with the plan's --seed and --stones: report.json
// records both, and the bound is only meaningful for the stones the plan had.
void plan_inventory(const CLI::App& command, const CapacityOptions& o, model::SiteSpec& site) {
  const auto file = std::filesystem::path(o.plan) / "report.json";
  std::ifstream in(file);
  if (!in) {
    spdlog::warn("{}: not found; measuring the plan with the site's own inventory", file.string());
    return;
  }
  nlohmann::json report;
  try {
    report = nlohmann::json::parse(in);
  } catch (const std::exception& e) {
    throw BadInput(file.string() + ": not JSON: " + e.what());
  }
  if (!report.contains("seed") || !report["seed"].is_number_unsigned() ||
      !report.contains("stones_available") || !report["stones_available"].is_number_unsigned())
    throw BadInput(file.string() + ": seed and stones_available must be non-negative integers");
  const auto seed = report["seed"].get<std::uint64_t>();
  const auto count = report["stones_available"].get<std::size_t>();
  if (site.inventory.kind == model::InventorySpec::Kind::kGenerated) {
    if (command.count("--seed") && o.seed != seed)
      throw BadInput("--seed " + std::to_string(o.seed) + " disagrees with " + file.string() +
                     "'s seed " + std::to_string(seed));
    site.inventory.seed = seed;
  }
  if (command.count("--stones") && o.stones != count)
    throw BadInput("--stones " + std::to_string(o.stones) + " disagrees with " + file.string() +
                   "'s stones_available " + std::to_string(count));
  if (count > 0) site.inventory.count = count;
  spdlog::info("the plan's inventory ({}): seed {}, {} stones", file.string(), site.inventory.seed,
               site.inventory.count);
}

// The inventory's face-cover bound against the site's wall (planner/face_capacity.hpp).
void run_capacity(CLI::App& command, const CapacityOptions& o) {
  auto site = load_site_with_overrides(command, o.site, o.stones, o.seed);
  if (!o.plan.empty()) plan_inventory(command, o, site);
  // The planner's protrusion tolerance is part of the bound: read it as plan would.
  planner::PlannerSettings planner_settings;
  planner::apply_planner_yaml(site.planner_yaml, site.source, planner_settings);
  planner::FaceCapacitySettings settings;
  settings.grid_m = o.grid_m;
  settings.directions = o.directions;
  settings.threads = o.threads;
  settings.max_protrusion_m = planner_settings.max_protrusion_m;
  if (site.wall.kind == model::WallSpec::Kind::kParametric) settings.top_m = site.wall.height_m;
  settings.validate();
  const auto terrain = model::build_terrain(site.terrain);
  const auto target = model::build_target_wall(site.wall, terrain);
  const auto stones = model::build_inventory(site.inventory);
  spdlog::info(
      "face capacity of {} stones against '{}' (grid {:.3f} m, {} directions, slab "
      "{:.2f} m)",
      stones.size(), site.name, settings.grid_m, settings.directions, settings.slab_m());
  const auto capacity = planner::inventory_capacity(
      stones, target, terrain, settings, [](std::size_t done, std::size_t n) {
        if (done % 40 == 0 || done == n) spdlog::info("  {} of {} stone searches", done, n);
      });

  nlohmann::json heights = nlohmann::json::array();
  for (const auto& h : capacity.heights) {
    std::size_t through = 0;
    for (const auto& c : h.stones) through += c.through() ? 1 : 0;
    heights.push_back({{"height_m", h.height_m},
                       {"wall_width_m", {{"min", h.width_min_m}, {"max", h.width_max_m}}},
                       {"face_area_m2", h.face_area_m2},
                       {"cover_needed_m2", h.cover_needed_m2},
                       {"bound_m2", h.bound_m2},
                       {"bound_over_needed", h.bound_m2 / h.cover_needed_m2},
                       {"stones_best_as_through", through},
                       {"wall_volume_m3", h.wall_volume_m3}});
  }
  // Per stone at the asked height (default the highest): which pose gives the bound.
  const planner::HeightCapacity* detail = &capacity.heights.back();
  if (o.height_m > 0.0) {
    if (o.height_m < capacity.heights.front().height_m - 1e-9)
      throw BadInput("--height " + std::to_string(o.height_m) + ": below the first band top (" +
                     std::to_string(capacity.heights.front().height_m) + " m)");
    for (const auto& h : capacity.heights)
      if (h.height_m <= o.height_m + 1e-9) detail = &h;
  }
  nlohmann::json per_stone = nlohmann::json::array();
  for (const auto& c : detail->stones) {
    nlohmann::json entry = {{"id", c.id},
                            {"volume_m3", c.volume_m3},
                            {"bound_m2", c.bound_m2()},
                            {"best_as", c.through() ? "through" : "face"},
                            {"single", patch_json(c.single)}};
    if (c.through_near.area_m2 > 0.0) {
      entry["through"] = patch_json(c.through_near);
      entry["through"]["far_area_m2"] = c.through_far_m2;
    } else {
      entry["through"] = nullptr;
    }
    per_stone.push_back(entry);
  }
  nlohmann::json out = {{"site", o.site},
                        {"stones", stones.size()},
                        {"settings",
                         {{"grid_m", settings.grid_m},
                          {"directions", settings.directions},
                          {"slab_m", settings.slab_m()},
                          {"covered_within_m", settings.covered_within_m},
                          {"max_protrusion_m", settings.max_protrusion_m},
                          {"band_height_m", settings.band_height_m},
                          {"band_min_coverage", settings.band_min_coverage}}},
                        {"volume_m3", capacity.volume_m3},
                        {"height_bound_m", capacity.height_bound_m()},
                        {"height_at_void_0_4_m", capacity.height_at_void(0.4)},
                        {"heights", heights},
                        {"per_stone_height_m", detail->height_m},
                        {"per_stone", per_stone}};
  if (!o.plan.empty()) out["plan"] = plan_use(o.plan, site, stones, target, terrain, *detail);
  if (!o.out.empty()) {
    model::write_file_atomically(o.out, out.dump(2) + "\n");
    spdlog::info("wrote {}", o.out);
  }
  for (const auto& h : capacity.heights)
    spdlog::info("  up to {:.2f} m: bound {:.2f} m2, needed {:.2f} m2 ({:.2f}x)", h.height_m,
                 h.bound_m2, h.cover_needed_m2, h.bound_m2 / h.cover_needed_m2);
  spdlog::info(
      "the stones can cover a wall up to {:.2f} m at most; their volume ({:.2f} m3) "
      "fills {:.2f} m at 40 % voids",
      capacity.height_bound_m(), capacity.volume_m3, capacity.height_at_void(0.4));
  // The console gets the summary; the per-stone lists are in --out.
  out.erase("per_stone");
  if (out.contains("plan")) out["plan"].erase("per_stone");
  std::cout << out.dump(2) << std::endl;
}

}  // namespace

void add_stones_commands(CLI::App& app) {
  auto* stones = app.add_subcommand("stones", "Stone inventory: generate boulders, inspect meshes");
  stones->require_subcommand(1);

  auto generate_options = std::make_shared<GenerateOptions>();
  auto* generate = stones->add_subcommand(
      "generate", "Generate a deterministic inventory of quarry boulders (PLY + inventory.json)");
  generate
      ->add_option("--site", generate_options->site,
                   "Take the inventory settings from this site file (flags override)")
      ->check(CLI::ExistingFile);
  generate->add_option("--count", generate_options->count, "Number of stones")
      ->capture_default_str();
  generate->add_option("--seed", generate_options->seed, "Random seed")->capture_default_str();
  generate->add_option("--mass-min", generate_options->mass_min_kg, "Lightest stone, kg")
      ->capture_default_str();
  generate->add_option("--mass-max", generate_options->mass_max_kg, "Heaviest stone, kg")
      ->capture_default_str();
  generate->add_option("--density", generate_options->density_kg_m3, "Density, kg/m3 (gneiss 2700)")
      ->capture_default_str();
  generate->add_option("--out", generate_options->out, "Output directory")->required();
  generate->callback([generate, generate_options] { run_generate(*generate, *generate_options); });

  auto info_options = std::make_shared<InfoOptions>();
  auto* info = stones->add_subcommand("info", "Print a stone mesh's attributes (PLY/OBJ) as JSON");
  info->add_option("files", info_options->files, "Mesh files")
      ->required()
      ->check(CLI::ExistingFile);
  info->add_option("--scale", info_options->scale,
                   "Uniform scale applied before analysis (e.g. 10 for small meshes)")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  info->add_option("--density", info_options->density_kg_m3, "Density, kg/m3")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  info->callback([info_options] {
    nlohmann::json out = nlohmann::json::array();
    for (const auto& f : info_options->files) out.push_back(stone_info(f, *info_options));
    std::cout << (out.size() == 1 ? out[0] : out).dump(2) << std::endl;
  });

  auto capacity_options = std::make_shared<CapacityOptions>();
  auto* capacity = stones->add_subcommand(
      "capacity",
      "Upper bound of the target face the site's inventory can cover, and the wall height it "
      "allows (the report's coverage rule)");
  capacity->add_option("--site", capacity_options->site, "Site file (YAML)")
      ->required()
      ->check(CLI::ExistingFile);
  capacity->add_option("--out", capacity_options->out,
                       "Also write the JSON (with every stone) here");
  capacity->add_option("--threads", capacity_options->threads, "Stones measured in parallel")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  capacity->add_option("--grid", capacity_options->grid_m, "Ray spacing of a patch, m")
      ->capture_default_str()
      ->check(CLI::Range(0.001, 0.2));
  capacity->add_option("--directions", capacity_options->directions, "Coarse search directions")
      ->capture_default_str()
      ->check(CLI::Range(6, 100000));
  capacity
      ->add_option("--height", capacity_options->height_m,
                   "Per-stone detail for the wall up to this height, m (default: the top)")
      ->check(CLI::NonNegativeNumber);
  capacity
      ->add_option("--plan", capacity_options->plan,
                   "A plan output directory: how much of its stones' bounds the wall uses")
      ->check(CLI::ExistingDirectory);
  capacity->add_option("--stones", capacity_options->stones, "Use only the first N stones");
  capacity->add_option("--seed", capacity_options->seed, "Inventory seed (generated inventories)");
  capacity->callback([capacity, capacity_options] { run_capacity(*capacity, *capacity_options); });
}

void add_site_commands(CLI::App& app) {
  auto* site = app.add_subcommand("site", "Site files: validate and summarise");
  site->require_subcommand(1);
  auto path = std::make_shared<std::string>();
  auto* check =
      site->add_subcommand("check", "Load and validate a site file, print a summary as JSON");
  check->add_option("site", *path, "Site file (YAML)")->required()->check(CLI::ExistingFile);
  check->callback([path] {
    const auto spec = model::load_site(*path);
    // The sections other modules own are checked here too, as the commands that use them would.
    planner::PlannerSettings planner_settings;
    planner::apply_planner_yaml(spec.planner_yaml, spec.source, planner_settings);
    if (!spec.perception_yaml.empty())
      (void)perception::parse_perception_params(spec.perception_yaml, spec.source);
    const auto terrain = model::build_terrain(spec.terrain);
    const auto wall = model::build_target_wall(spec.wall, terrain);
    nlohmann::json out = {
        {"name", spec.name},
        {"file", *path},
        {"terrain_samples", terrain.heights().size()},
        {"wall_height_m", spec.wall.height_m},
        {"target_face_triangles", wall.faces[0].faces.size() + wall.faces[1].faces.size()},
        {"inventory_count", spec.inventory.count},
        {"planner_section", !spec.planner_yaml.empty()},
        {"perception_section", !spec.perception_yaml.empty()},
        {"valid", true}};
    std::cout << out.dump(2) << std::endl;
  });
}

}  // namespace drystone::firmware_like
