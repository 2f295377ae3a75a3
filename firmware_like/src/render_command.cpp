// `drystone render`: headless PNG previews of meshes (a planned wall, target faces, stones).
#include "drystone/firmware_like/cli.hpp"

#include "drystone/model/mesh_io.hpp"
#include "drystone/model/render.hpp"

#include <spdlog/spdlog.h>
#include <nlohmann/json.hpp>

#include <array>
#include <charconv>
#include <chrono>
#include <filesystem>
#include <iostream>
#include <memory>

namespace drystone::firmware_like {
namespace {

struct RenderOptions {
  std::vector<std::string> meshes;
  std::string out;
  std::string view{"front"};
  int width{1024};
  int height{0};
  std::vector<std::string> colors;
  std::vector<double> opacities;
  bool components{false};
  bool grid{false};
  bool no_shadows{false};
  std::uint64_t seed{1};
};

// Defaults: closed solids (stones) opaque and stone-coloured; open surfaces (e.g. the target
// faces in target.ply) translucent blue with outlined edges so that they do not hide the wall.
constexpr model::Rgb kSolidColor{176, 160, 140};
constexpr model::Rgb kSurfaceColor{70, 130, 200};
constexpr double kSurfaceOpacity = 0.3;

model::Rgb parse_color(const std::string& text) {
  auto fail = [&] {
    throw BadInput("--color '" + text +
                   "': expected R,G,B with integers in [0, 255], e.g. 200,120,80");
  };
  std::array<int, 3> v{};
  const char* p = text.data();
  const char* const end = text.data() + text.size();
  for (int i = 0; i < 3; ++i) {
    const auto [next, ec] = std::from_chars(p, end, v[i]);
    if (ec != std::errc() || v[i] < 0 || v[i] > 255) fail();
    p = next;
    if (i < 2) {
      if (p == end || *p != ',') fail();
      ++p;
    }
  }
  if (p != end) fail();
  return {std::uint8_t(v[0]), std::uint8_t(v[1]), std::uint8_t(v[2])};
}

void run_render(const RenderOptions& o) {
  if (o.width < 1 || o.width > model::kMaxImageSide)
    throw BadInput(fmt::format("--width {}: must be in [1, {}] px", o.width, model::kMaxImageSide));
  if (o.height < 0 || o.height > model::kMaxImageSide)
    throw BadInput(fmt::format("--height {}: must be 0 (from the aspect ratio) or in [1, {}] px",
                               o.height, model::kMaxImageSide));
  model::RenderSettings settings;
  settings.view = model::parse_render_view(o.view);
  settings.width_px = o.width;
  settings.height_px = o.height;
  settings.ground_grid = o.grid;
  settings.shadows = !o.no_shadows;
  settings.palette_seed = o.seed;
  model::validate(settings);
  if (o.colors.size() > o.meshes.size())
    throw BadInput("--color given " + std::to_string(o.colors.size()) + " times for " +
                   std::to_string(o.meshes.size()) + " meshes (one per mesh, in order)");
  if (o.opacities.size() > o.meshes.size())
    throw BadInput("--opacity given " + std::to_string(o.opacities.size()) + " times for " +
                   std::to_string(o.meshes.size()) + " meshes (one per mesh, in order)");
  for (double a : o.opacities)
    if (!(a >= 0.0 && a <= 1.0)) throw BadInput(fmt::format("--opacity {}: must be in [0, 1]", a));
  const std::filesystem::path out(o.out);
  const auto parent = out.parent_path();
  if (!parent.empty() && !std::filesystem::is_directory(parent))
    throw BadInput("--out " + o.out + ": directory " + parent.string() + " does not exist");

  std::vector<model::RenderItem> items;
  nlohmann::json meshes = nlohmann::json::array();
  for (std::size_t i = 0; i < o.meshes.size(); ++i) {
    model::RenderItem item;
    item.mesh = model::read_mesh(o.meshes[i]);
    if (item.mesh.empty()) throw BadInput(o.meshes[i] + ": mesh has no faces, nothing to render");
    model::weld_vertices(item.mesh, 1e-9);
    const auto report = model::analyze_mesh(item.mesh);
    const bool surface = !report.closed();
    item.color = i < o.colors.size() ? parse_color(o.colors[i])
                 : surface           ? kSurfaceColor
                                     : kSolidColor;
    item.opacity = i < o.opacities.size() ? o.opacities[i] : surface ? kSurfaceOpacity : 1.0;
    item.outline = surface;
    // An explicit --color wins over --components for that mesh.
    item.color_components = o.components && i >= o.colors.size();
    meshes.push_back({{"file", o.meshes[i]},
                      {"faces", report.face_count},
                      {"components", report.components},
                      {"closed", report.closed()},
                      {"color", item.color_components
                                    ? nlohmann::json("palette")
                                    : nlohmann::json({item.color.r, item.color.g, item.color.b})},
                      {"opacity", item.opacity}});
    items.push_back(std::move(item));
  }

  const auto start = std::chrono::steady_clock::now();
  const auto result = model::render(items, settings);
  model::write_png(out, result.image);
  const double seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  spdlog::info("rendered {} mesh(es), view {}, {} x {} px in {:.2f} s -> {}", items.size(), o.view,
               result.image.width, result.image.height, seconds, o.out);
  const nlohmann::json summary = {{"file", o.out},
                                  {"view", o.view},
                                  {"width", result.image.width},
                                  {"height", result.image.height},
                                  {"meshes", meshes}};
  std::cout << summary.dump(2) << std::endl;
}

}  // namespace

void add_render_command(CLI::App& app) {
  auto o = std::make_shared<RenderOptions>();
  auto* render =
      app.add_subcommand("render",
                         "Render meshes (PLY/OBJ, one frame, metres) to a PNG preview by ray "
                         "casting. Closed meshes are "
                         "drawn opaque, open surfaces (e.g. target.ply) translucent with outlines");
  render->add_option("meshes", o->meshes, "Mesh files, drawn in one scene")
      ->required()
      ->check(CLI::ExistingFile);
  render->add_option("--out", o->out, "Output PNG file (written atomically)")->required();
  render
      ->add_option("--view", o->view,
                   "front (along +y), back, left (along +x), right, top (down -z) or iso")
      ->capture_default_str();
  render->add_option("--width", o->width, "Image width, px")->capture_default_str();
  render->add_option("--height", o->height, "Image height, px (0: from the framed aspect ratio)")
      ->capture_default_str();
  render->add_option("--color", o->colors, "R,G,B (0-255) for each mesh in order; repeat per mesh")
      ->expected(1)
      ->allow_extra_args(false)
      ->multi_option_policy(CLI::MultiOptionPolicy::TakeAll);
  render
      ->add_option("--opacity", o->opacities,
                   "Opacity in [0, 1] for each mesh in order; repeat per mesh")
      ->expected(1)
      ->allow_extra_args(false)
      ->multi_option_policy(CLI::MultiOptionPolicy::TakeAll);
  render->add_flag(
      "--components", o->components,
      "Colour every connected component (e.g. each stone) separately, in meshes without a --color");
  render->add_flag("--grid", o->grid, "Draw a ground plane with a grid under the meshes");
  render->add_flag("--no-shadows", o->no_shadows, "No shadow rays");
  render->add_option("--seed", o->seed, "Seed of the component palette")->capture_default_str();
  render->callback([o] { run_render(*o); });
}

}  // namespace drystone::firmware_like
