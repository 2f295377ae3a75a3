// `drystone stones generate|info`: the stone inventory from the command line.
#include "drystone/firmware_like/cli.hpp"

#include "drystone/model/mesh_io.hpp"
#include "drystone/model/site.hpp"
#include "drystone/model/stone_generator.hpp"
#include "drystone/perception/params.hpp"
#include "drystone/planner/planner_settings_yaml.hpp"

#include <spdlog/spdlog.h>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <iostream>
#include <memory>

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
