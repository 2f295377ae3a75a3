// `drystone grasp-plan`: grasp and pick-and-place motion planning (paper 3.4) for a site state:
// the site file's terrain, inventory and staging poses, plus placements (placements.json as
// `drystone plan` writes it, taken in their `index` order, each stone planned with the earlier
// ones already in the wall) or one stone and a target pose. Writes DIR/grasp_plan.json (statuses,
// checked grasps, flip advice) and DIR/trajectories/ID.csv (joint samples with times). Planning
// time is measured here, in the runtime layer; the planner itself reads no clock.
#include "drystone/firmware_like/cli.hpp"

#include "drystone/model/machine_model.hpp"
#include "drystone/model/mesh_io.hpp"
#include "drystone/model/site.hpp"
#include "drystone/planner/arm_kinematics.hpp"
#include "drystone/planner/build_outputs.hpp"
#include "drystone/planner/grasp_planner.hpp"
#include "drystone/planner/motion_planner.hpp"
#include "drystone/planner/planning_scene.hpp"

#include <spdlog/spdlog.h>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <chrono>
#include <fstream>
#include <iostream>
#include <memory>
#include <sstream>

namespace drystone::firmware_like {
namespace {

using Json = nlohmann::ordered_json;

struct GraspPlanOptions {
  std::string site;
  std::string placements;
  std::string stone;
  std::vector<double> place;  // x, y, z, roll_deg, pitch_deg, yaw_deg
  std::string out;
  std::uint32_t seed{1};
  unsigned iterations{20000};
  double time_budget_s{0.0};
  double sample_dt_s{0.05};
};

Json matrix_json(const model::Transform& t) {
  Json m = Json::array();
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) m.push_back(t.matrix()(r, c));
  return m;
}

Json joints_json(const model::JointVector& q) {
  Json j = Json::object();
  for (std::size_t i = 0; i < model::kJointCount; ++i) j[std::string(model::kJointNames[i])] = q[i];
  return j;
}

Json grasp_json(const planner::Grasp& g) {
  return Json{{"stone_T_grapple", matrix_json(g.stone_T_grapple)},
              {"contact_width_m", g.contact_width},
              {"open_width_m", g.open_width},
              {"score", g.score},
              {"align", g.align},
              {"encompass", g.encompass},
              {"com", g.com},
              {"friction_angle_rad", g.friction_angle_used_rad},
              {"q_pick", joints_json(g.q_pick)},
              {"q_place", joints_json(g.q_place)}};
}

std::string trajectory_csv(const planner::Trajectory& t, double dt) {
  std::ostringstream out;
  out.precision(9);
  out << "t_s,segment";
  for (auto n : model::kJointNames) out << ",q_" << n;
  for (auto n : model::kJointNames) out << ",qd_" << n;
  out << ",opening_m\n";
  for (const auto& s : t.samples(dt)) {
    out << s.t << ',' << t.segments[s.segment].name;
    for (double v : s.q) out << ',' << v;
    for (double v : s.qd) out << ',' << v;
    out << ',' << s.opening << '\n';
  }
  return out.str();
}

void run_grasp_plan(const GraspPlanOptions& o) {
  const auto site = model::load_site(o.site);
  const auto terrain = model::build_terrain(site.terrain);
  const auto stones = model::build_inventory(site.inventory);
  const auto staging = model::staging_poses(site, stones, terrain);
  const auto machine = model::MachineModel::load(model::default_machine_urdf_path());
  const planner::ArmKinematics kinematics(machine);

  std::vector<planner::PlacementEntry> placements;
  if (!o.placements.empty()) {
    placements = planner::read_placements_json(o.placements);
  } else {
    if (o.stone.empty() || o.place.size() != 6)
      throw BadInput(
          "give --placements FILE, or --stone ID with --place X,Y,Z,ROLL_DEG,PITCH_DEG,YAW_DEG");
    const double d = M_PI / 180.0;
    placements.push_back(
        {o.stone, model::make_transform({o.place[0], o.place[1], o.place[2]}, o.place[3] * d,
                                        o.place[4] * d, o.place[5] * d)});
  }
  std::map<std::string, std::size_t> index_of;
  for (std::size_t i = 0; i < stones.size(); ++i) index_of[stones[i].id] = i;
  for (const auto& p : placements)
    if (!index_of.count(p.id))
      throw BadInput("stone '" + p.id + "' is not in the inventory of site '" + site.name + "'");

  const std::filesystem::path out_dir(o.out);
  std::filesystem::create_directories(out_dir / "trajectories");
  planner::MotionSettings motion_settings;
  motion_settings.seed = o.seed;
  const auto budget = o.time_budget_s > 0.0 ? planner::PlanningBudget::of_seconds(o.time_budget_s)
                                            : planner::PlanningBudget::of_iterations(o.iterations);
  // Stones start where the site stages them; each planned placement then moves into the wall.
  std::vector<model::Transform> poses = staging;
  std::vector<bool> in_wall(stones.size(), false);
  const auto start = planner::default_start_configuration(machine);
  Json results = Json::array();
  std::size_t exact = 0, flips = 0;
  for (std::size_t k = 0; k < placements.size(); ++k) {
    const auto& p = placements[k];
    planner::SiteState state;
    state.site_T_base = site.machine.site_T_base();
    state.terrain = terrain;
    for (std::size_t i = 0; i < stones.size(); ++i)
      state.stones.push_back(
          {stones[i].id, stones[i].mesh, poses[i], stones[i].density_kg_m3, bool(in_wall[i])});
    const auto t0 = std::chrono::steady_clock::now();
    const planner::PlanningScene scene(machine, std::move(state));
    const auto result = planner::plan_pick_and_place(
        scene, kinematics, {p.id, p.site_T_stone, start, budget, std::nullopt}, {},
        motion_settings);
    const double seconds =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    Json r{{"index", k},
           {"stone_id", p.id},
           {"status", planner::to_string(result.status)},
           {"grasp_status", planner::to_string(result.grasps.status)},
           {"message", result.message},
           {"planning_s", seconds},
           {"site_T_pick", matrix_json(poses[index_of[p.id]])},
           {"site_T_place", matrix_json(p.site_T_stone)}};
    Json grasps = Json::array();
    for (const auto& g : result.grasps.grasps) grasps.push_back(grasp_json(g));
    r["grasps"] = grasps;
    r["grasp_hypotheses"] = result.grasps.hypotheses;
    r["grasp_rejections"] = result.grasps.rejections;
    if (result.grasp) r["grasp_used"] = *result.grasp;
    if (result.grasps.flip) {
      const auto& f = *result.grasps.flip;
      r["flip"] = Json{{"face_down", f.face},
                       {"face_down_stone",
                        {f.face_down_stone.x(), f.face_down_stone.y(), f.face_down_stone.z()}},
                       {"site_T_resting", matrix_json(f.site_T_resting)},
                       {"grasp", grasp_json(f.grasp)}};
      ++flips;
    }
    if (result.status == planner::MotionStatus::kExact) {
      ++exact;
      const auto& a = result.approach_direction;
      r["approach_direction"] = {a.x(), a.y(), a.z()};
      r["approach_clearance_m"] = result.approach_clearance_m;
      r["duration_s"] = result.trajectory.duration();
      Json segs = Json::array();
      for (const auto& s : result.trajectory.segments)
        segs.push_back(Json{{"name", s.name},
                            {"t0_s", s.t0},
                            {"duration_s", s.duration},
                            {"waypoints", s.spline.points.size()},
                            {"polyline_fallback", s.fallback_polyline}});
      r["segments"] = segs;
      const auto file = out_dir / "trajectories" / (p.id + ".csv");
      model::write_file_atomically(file, trajectory_csv(result.trajectory, o.sample_dt_s));
      r["trajectory_csv"] = file.string();
    }
    spdlog::info("[{}/{}] {}: {} ({}) in {:.2f} s: {}", k + 1, placements.size(), p.id,
                 planner::to_string(result.status), planner::to_string(result.grasps.status),
                 seconds, result.message);
    results.push_back(r);
    // The stone is in the wall from now on (also when planning failed: the plan says it goes
    // there).
    poses[index_of[p.id]] = p.site_T_stone;
    in_wall[index_of[p.id]] = true;
  }
  Json doc{{"site", site.name},
           {"frame", "site (poses), base (joint configurations via the machine model)"},
           {"seed", o.seed},
           {"budget", o.time_budget_s > 0.0 ? Json{{"seconds", o.time_budget_s}}
                                            : Json{{"iterations", o.iterations}}},
           {"placements", placements.size()},
           {"exact", exact},
           {"flip_required", flips},
           {"results", results}};
  model::write_file_atomically(out_dir / "grasp_plan.json", doc.dump(2) + "\n");
  std::cout << Json{{"placements", placements.size()},
                    {"exact", exact},
                    {"flip_required", flips},
                    {"out", (out_dir / "grasp_plan.json").string()}}
                   .dump()
            << '\n';
}

}  // namespace

void add_grasp_plan_command(CLI::App& app) {
  auto o = std::make_shared<GraspPlanOptions>();
  auto* cmd = app.add_subcommand(
      "grasp-plan",
      "Plan grasps and pick-and-place arm motions (OMPL) for placements on a site; "
      "writes grasp_plan.json and trajectories/ID.csv");
  cmd->add_option("--site", o->site, "Site file (YAML)")->required()->check(CLI::ExistingFile);
  cmd->add_option("--placements", o->placements, "placements.json (as `drystone plan` writes it)")
      ->check(CLI::ExistingFile);
  cmd->add_option("--stone", o->stone, "One stone id (with --place)");
  cmd->add_option("--place", o->place,
                  "Target pose of --stone: X,Y,Z,ROLL_DEG,PITCH_DEG,YAW_DEG (site frame)")
      ->delimiter(',')
      ->expected(6);
  cmd->add_option("--out", o->out, "Output directory")->required();
  cmd->add_option("--seed", o->seed, "OMPL and shortcutting seed")->capture_default_str();
  cmd->add_option("--iterations", o->iterations, "Iteration budget per OMPL query")
      ->capture_default_str();
  cmd->add_option("--time-budget", o->time_budget_s,
                  "Time budget per OMPL query, s (overrides --iterations)");
  cmd->add_option("--dt", o->sample_dt_s, "Trajectory sample interval in the CSV, s")
      ->capture_default_str();
  cmd->callback([o] {
    if (o->sample_dt_s <= 0.0) throw BadInput("--dt must be > 0");
    if (o->iterations == 0) throw BadInput("--iterations must be >= 1");
    run_grasp_plan(*o);
  });
}

}  // namespace drystone::firmware_like
