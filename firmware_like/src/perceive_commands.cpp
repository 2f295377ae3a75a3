// `drystone perceive ...`: perception on clouds and meshes read from files.
#include "drystone/firmware_like/perceive_commands.hpp"

#include "drystone/firmware_like/cli.hpp"
#include "drystone/model/mesh_io.hpp"
#include "drystone/perception/cloud_io.hpp"
#include "drystone/perception/detection.hpp"
#include "drystone/perception/params.hpp"
#include "drystone/perception/reconstruction.hpp"
#include "drystone/perception/refinement.hpp"
#include "drystone/perception/scene_map.hpp"

#include <nlohmann/json.hpp>
#include <spdlog/spdlog.h>

#include <filesystem>
#include <fstream>
#include <iostream>
#include <memory>

namespace drystone::firmware_like {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

json to_json(const Eigen::Vector3d& v) { return {v.x(), v.y(), v.z()}; }

json pose_json(const model::Transform& t) {
  const Eigen::Quaterniond q(t.linear());
  const model::Vector3 rpy = model::roll_pitch_yaw(t.linear()) * (180.0 / M_PI);
  return {{"translation_m", to_json(t.translation())},
          {"quaternion_wxyz", {q.w(), q.x(), q.y(), q.z()}},
          {"roll_pitch_yaw_deg", to_json(rpy)}};
}

perception::PerceptionParams params_from(const std::string& file) {
  return file.empty() ? perception::PerceptionParams{} : perception::load_perception_params(file);
}

// "x,y,z,roll_deg,pitch_deg,yaw_deg"
model::Transform parse_pose(const std::vector<double>& v, const char* option) {
  if (v.size() != 6) throw BadInput(std::string(option) + ": expected x,y,z,roll_deg,pitch_deg,yaw_deg");
  return model::make_transform({v[0], v[1], v[2]}, v[3] * M_PI / 180.0, v[4] * M_PI / 180.0, v[5] * M_PI / 180.0);
}

struct Common {
  std::string params;
  std::string out;
};

void run_map(const Common& c, const std::vector<std::string>& scans, const std::vector<double>& origin, bool no_register) {
  auto params = params_from(c.params);
  if (no_register) params.map.register_scans = false;
  if (origin.size() != 3) throw BadInput("--origin: expected x,y,z");
  perception::SceneMap map(params.map);
  json updates = json::array();
  for (const auto& file : scans) {
    const auto cloud = perception::read_cloud(file);
    const auto u = map.insert(cloud, {origin[0], origin[1], origin[2]});
    spdlog::info("{}: {}", file, u.message);
    updates.push_back({{"file", file},
                       {"status", perception::to_string(u.status)},
                       {"overlap", u.overlap_fraction},
                       {"rmse_m", u.rmse_m},
                       {"inserted_points", u.inserted_points},
                       {"dropped_non_finite", u.dropped_non_finite},
                       {"correction", pose_json(u.correction)},
                       {"message", u.message}});
  }
  const auto cloud = map.cloud();
  perception::write_cloud(c.out, cloud);
  std::cout << json{{"map", c.out}, {"points", cloud.size()}, {"scans", updates}}.dump(2) << '\n';
}

void run_detect(const Common& c, const std::string& map_file, const std::string& inventory_file) {
  const auto params = params_from(c.params);
  const auto cloud = perception::read_cloud(map_file);
  std::vector<perception::InventoryPrior> priors;
  if (!inventory_file.empty()) {
    // [{"id": "...", "pose": [x, y, z, roll_deg, pitch_deg, yaw_deg], "extents_m": [ex, ey, ez]}, ...]
    std::ifstream in(inventory_file);
    if (!in) throw BadInput(inventory_file + ": cannot open file");
    json j;
    try {
      in >> j;
      for (std::size_t i = 0; i < j.size(); ++i) {
        const auto& e = j.at(i);
        const auto ext = e.at("extents_m").get<std::vector<double>>();
        if (ext.size() != 3) throw BadInput(inventory_file + ": [" + std::to_string(i) + "].extents_m: expected 3 values");
        priors.push_back({e.at("id").get<std::string>(), parse_pose(e.at("pose").get<std::vector<double>>(), "pose"),
                          {ext[0], ext[1], ext[2]}});
      }
    } catch (const json::exception& e) {
      throw BadInput(inventory_file + ": " + e.what());
    }
  }
  const auto r = perception::detect_stones(cloud, priors, params.detection);
  spdlog::info("{}", r.message);
  json detections = json::array();
  if (!c.out.empty()) fs::create_directories(c.out);
  for (std::size_t i = 0; i < r.detections.size(); ++i) {
    const auto& d = r.detections[i];
    json e{{"index", i},
           {"points", d.points.size()},
           {"centroid_m", to_json(d.centroid)},
           {"box", {{"pose", pose_json(d.box.pose)}, {"extents_m", to_json(d.box.extents())}}},
           {"height_above_ground_m", d.height_above_ground_m},
           {"ground_z_m", d.ground_z_m},
           {"stone_id", d.stone_id ? json(*d.stone_id) : json(nullptr)}};
    if (!c.out.empty()) {
      const auto file = fs::path(c.out) / ("detection_" + std::to_string(i) + ".pcd");
      perception::write_cloud(file, d.points);
      e["file"] = file.string();
    }
    detections.push_back(e);
  }
  json out{{"status", perception::to_string(r.status)},
           {"message", r.message},
           {"detections", detections},
           {"unmatched_stones", r.unmatched_stones},
           {"ground_points", r.ground_points},
           {"object_points", r.object_points}};
  if (!c.out.empty()) model::write_file_atomically(fs::path(c.out) / "detections.json", out.dump(2) + "\n");
  std::cout << out.dump(2) << '\n';
}

void run_reconstruct(const Common& c, const std::string& cloud_file, const std::string& id,
                     const std::vector<double>& boxes) {
  const auto params = params_from(c.params);
  const auto cloud = perception::read_cloud(cloud_file);
  if (boxes.size() % 6 != 0) throw BadInput("--grapple-box: expected groups of cx,cy,cz,hx,hy,hz");
  std::vector<perception::ConvexPolytope> grapple;
  for (std::size_t i = 0; i + 5 < boxes.size(); i += 6) {
    model::OrientedBox b;
    b.pose = model::Transform(Eigen::Translation3d(boxes[i], boxes[i + 1], boxes[i + 2]));
    b.half_extents = {boxes[i + 3], boxes[i + 4], boxes[i + 5]};
    grapple.push_back(perception::ConvexPolytope::from_box(b));
  }
  const auto r = perception::reconstruct_from_cloud(cloud, grapple, id, params.reconstruction);
  spdlog::info("{}", r.message);
  json out{{"status", perception::to_string(r.status)}, {"message", r.message}, {"points", r.points_grapple.size()}};
  if (r.stone) {
    model::write_mesh(c.out, r.stone->mesh);  // canonical frame, like the inventory's meshes
    out["mesh"] = c.out;
    out["volume_m3"] = r.stone->mass_properties.volume;
    out["mass_kg"] = r.stone->mass();
    out["extents_m"] = to_json(r.stone->extents());
    out["grapple_T_stone"] = pose_json(r.grapple_T_stone);
  }
  std::cout << out.dump(2) << '\n';
}

void run_refine(const Common& c, const std::string& mesh_file, const std::string& cloud_file,
                const std::vector<double>& prior_v, bool unknown, bool in_grapple) {
  const auto params = params_from(c.params);
  const model::Stone stone = model::make_stone(fs::path(mesh_file).stem().string(), model::read_mesh(mesh_file));
  const auto cloud = perception::read_cloud(cloud_file);
  const auto prior = parse_pose(prior_v, "--prior");
  const auto orientation = unknown ? perception::OrientationPrior::kUnknown : perception::OrientationPrior::kKnown;
  const auto r = in_grapple ? perception::refine_in_cloud(stone, prior, cloud, orientation, params.refinement)
                            : perception::refine_in_map(stone, prior, cloud, {}, orientation, params.refinement);
  spdlog::info("{}", r.message);
  json out{{"status", perception::to_string(r.status)},
           {"message", r.message},
           {"pose", pose_json(r.pose)},
           {"fitness", r.fitness},
           {"rmse_m", r.rmse_m},
           {"runner_up_fitness", r.runner_up_fitness},
           {"scene_points", r.scene_points},
           {"starts", r.starts}};
  if (!c.out.empty()) model::write_file_atomically(c.out, out.dump(2) + "\n");
  std::cout << out.dump(2) << '\n';
}

}  // namespace

void add_perceive_commands(CLI::App& app) {
  auto* perceive = app.add_subcommand("perceive", "Perception on PCD/PLY clouds: map, detect, reconstruct, refine");
  perceive->require_subcommand(1);
  auto common = std::make_shared<Common>();

  auto* map = perceive->add_subcommand("map", "Accumulate and register scans (site frame) into a voxel map");
  auto scans = std::make_shared<std::vector<std::string>>();
  auto origin = std::make_shared<std::vector<double>>(std::vector<double>{0.0, 0.0, 3.0});
  auto no_register = std::make_shared<bool>(false);
  map->add_option("scans", *scans, "Scan clouds in the site frame (prior pose applied), in order")->required();
  map->add_option("--origin", *origin, "Sensor position for the range gate, x,y,z (m)")->delimiter(',');
  map->add_flag("--no-register", *no_register, "Accumulate at the given poses without ICP");
  map->add_option("--out", common->out, "Output map cloud (.pcd or .ply)")->required();
  map->add_option("--params", common->params, "YAML file with a perception: section (e.g. the site file)");
  map->callback([=] { run_map(*common, *scans, *origin, *no_register); });

  auto* detect = perceive->add_subcommand("detect", "Detect loose stones in a map cloud (site frame)");
  auto map_file = std::make_shared<std::string>();
  auto inventory = std::make_shared<std::string>();
  detect->add_option("map", *map_file, "Map cloud (.pcd or .ply)")->required();
  detect->add_option("--inventory", *inventory, "JSON priors [{id, pose: [x,y,z,r,p,y deg], extents_m}] to associate");
  detect->add_option("--out", common->out, "Directory for detections.json and one PCD per detection");
  detect->add_option("--params", common->params, "YAML file with a perception: section");
  detect->callback([=] { run_detect(*common, *map_file, *inventory); });

  auto* reconstruct = perceive->add_subcommand("reconstruct", "Poisson-reconstruct a held stone from a grapple-frame cloud");
  auto cloud_file = std::make_shared<std::string>();
  auto id = std::make_shared<std::string>("reconstructed");
  auto boxes = std::make_shared<std::vector<double>>();
  reconstruct->add_option("cloud", *cloud_file, "Accumulated cloud in the grapple frame")->required();
  reconstruct->add_option("--id", *id, "Stone id");
  reconstruct->add_option("--grapple-box", *boxes, "Grapple solid to filter: cx,cy,cz,hx,hy,hz (repeatable)")
      ->delimiter(',');
  reconstruct->add_option("--out", common->out, "Output mesh (.ply or .obj), canonical frame")->required();
  reconstruct->add_option("--params", common->params, "YAML file with a perception: section");
  reconstruct->callback([=] { run_reconstruct(*common, *cloud_file, *id, *boxes); });

  auto* refine = perceive->add_subcommand("refine", "ICP-refine a known stone's pose in a map or grapple cloud");
  auto mesh = std::make_shared<std::string>();
  auto cloud = std::make_shared<std::string>();
  auto prior = std::make_shared<std::vector<double>>();
  auto unknown = std::make_shared<bool>(false);
  auto in_grapple = std::make_shared<bool>(false);
  refine->add_option("--mesh", *mesh, "Stone mesh (.ply/.obj); poses refer to its canonical frame")->required();
  refine->add_option("--cloud", *cloud, "Map (site frame) or grapple cloud")->required();
  refine->add_option("--prior", *prior, "Prior pose x,y,z,roll_deg,pitch_deg,yaw_deg")->delimiter(',')->required();
  refine->add_flag("--unknown-orientation", *unknown, "Multi-start over 24 orientations (stone overturned)");
  refine->add_flag("--in-grapple", *in_grapple, "The cloud is the grapple cloud (no ground removal)");
  refine->add_option("--out", common->out, "Also write the JSON result here");
  refine->add_option("--params", common->params, "YAML file with a perception: section");
  refine->callback([=] { run_refine(*common, *mesh, *cloud, *prior, *unknown, *in_grapple); });
}

}  // namespace drystone::firmware_like
