// The `planner:` section of a site file and --planner-set overrides. Strict like the site
// loader: one table names every key, so a typo is an error naming the file and field, never a
// silently kept default.
#include "drystone/planner/planner_settings_yaml.hpp"

#include "drystone/model/errors.hpp"

#include <yaml-cpp/yaml.h>

#include <cmath>
#include <functional>
#include <map>
#include <sstream>

namespace drystone::planner {
namespace {

using Reader = std::function<void(const YAML::Node&, const std::string& where)>;

template <typename T>
T scalar(const YAML::Node& node, const std::string& where) {
  if (!node.IsScalar()) throw InputError(where + ": expected a scalar");
  try {
    return node.as<T>();
  } catch (const YAML::Exception&) {
    throw InputError(where + ": wrong type (got '" + node.Scalar() + "')");
  }
}

// Every key, bound to its field in `s`.
std::map<std::string, Reader> readers(PlannerSettings& s) {
  std::map<std::string, Reader> keys;
  auto real = [&](const std::string& key, double& v) {
    keys[key] = [&v](const YAML::Node& n, const std::string& w) {
      v = scalar<double>(n, w);
      if (!std::isfinite(v)) throw InputError(w + ": must be finite");
    };
  };
  auto degrees = [&](const std::string& key, double& v) {
    keys[key] = [&v](const YAML::Node& n, const std::string& w) {
      const double d = scalar<double>(n, w);
      if (!std::isfinite(d)) throw InputError(w + ": must be finite");
      v = d * M_PI / 180.0;
    };
  };
  auto integer = [&](const std::string& key, int& v) {
    keys[key] = [&v](const YAML::Node& n, const std::string& w) { v = scalar<int>(n, w); };
  };
  auto flag = [&](const std::string& key, bool& v) {
    keys[key] = [&v](const YAML::Node& n, const std::string& w) { v = scalar<bool>(n, w); };
  };
  integer("knn", s.knn);
  real("min_horizontal_vertical_ratio", s.min_horizontal_vertical_ratio);
  real("min_top_normal_up", s.min_top_normal_up);
  real("min_top_normal_inward", s.min_top_normal_inward);
  real("max_penetration_before_icp_m", s.max_penetration_before_icp_m);
  real("max_penetration_m", s.max_penetration_m);
  real("max_protrusion_m", s.max_protrusion_m);
  real("max_end_protrusion_m", s.max_end_protrusion_m);
  real("through_stone_tolerance_m", s.through_stone_tolerance_m);
  real("min_opposite_slot_m", s.min_opposite_slot_m);
  real("joint_tolerance_m", s.joint_tolerance_m);
  real("min_joint_slot_m", s.min_joint_slot_m);
  real("covered_face_m", s.covered_face_m);
  real("joint_neighbour_rise_m", s.joint_neighbour_rise_m);
  real("face_inset_m", s.face_inset_m);
  real("min_other_face_down", s.min_other_face_down);
  flag("level_beds", s.level_beds);
  flag("course_poses", s.course_poses);
  real("course_candidate_spacing_m", s.course_candidate_spacing_m);
  integer("max_icp_candidates", s.max_icp_candidates);
  real("max_candidate_band_m", s.max_candidate_band_m);
  integer("max_icp_per_stone", s.max_icp_per_stone);
  real("max_slide_m", s.max_slide_m);
  real("slide_step_m", s.slide_step_m);
  real("max_inward_shift_m", s.max_inward_shift_m);
  real("max_rise_m", s.max_rise_m);
  integer("seat_tries", s.seat_tries);
  real("seat_separation_m", s.seat_separation_m);
  flag("snug_seats", s.snug_seats);
  real("snug_tolerance_m", s.snug_tolerance_m);
  real("contact_band_m", s.contact_band_m);
  real("support_margin_m", s.support_margin_m);
  real("icp_max_correspondence_m", s.icp_max_correspondence_m);
  integer("icp_iterations", s.icp_iterations);
  real("min_icp_inlier_fraction", s.min_icp_inlier_fraction);
  integer("max_physics_candidates", s.max_physics_candidates);
  flag("reseat_in_physics", s.reseat_in_physics);
  real("max_reseat_translation_m", s.max_reseat_translation_m);
  degrees("max_reseat_rotation_deg", s.max_reseat_rotation_rad);
  real("weight_under_gap", s.weight_under_gap);
  real("weight_face_gap", s.weight_face_gap);
  real("weight_height", s.weight_height);
  real("weight_course_step", s.weight_course_step);
  real("scoring_cell_m", s.scoring_cell_m);
  real("search.surface_cell_m", s.search.surface_cell_m);
  real("search.rim_step_m", s.search.rim_step_m);
  real("search.keypoint_window_m", s.search.keypoint_window_m);
  real("search.low_band_m", s.search.low_band_m);
  real("search.candidate_spacing_m", s.search.candidate_spacing_m);
  real("search.tangent_window_m", s.search.tangent_window_m);
  degrees("search.max_tangent_slope_deg", s.search.max_tangent_slope_rad);
  real("search.gap_closing_radius_m", s.search.gap_closing_radius_m);
  real("search.rim_depth_m", s.search.rim_depth_m);
  real("settle.dynamic_radius_m", s.settle.dynamic_radius_m);
  real("settle.static_margin_m", s.settle.static_margin_m);
  real("settle.drop_height_m", s.settle.drop_height_m);
  real("settle.max_time_s", s.settle.max_time_s);
  real("settle.max_candidate_translation_m", s.settle.max_candidate_translation_m);
  degrees("settle.max_candidate_rotation_deg", s.settle.max_candidate_rotation_rad);
  real("settle.max_placed_translation_m", s.settle.max_placed_translation_m);
  return keys;
}

std::string number(double v) {
  std::ostringstream out;
  out << v;
  return out.str();
}

void read_mapping(const YAML::Node& node, const std::string& prefix, const std::string& where,
                  std::map<std::string, Reader>& keys) {
  if (!node.IsMap()) throw InputError(where + ": expected a mapping");
  for (const auto& kv : node) {
    const auto key = prefix + kv.first.as<std::string>();
    const std::string field = where + "." + kv.first.as<std::string>();
    if (kv.second.IsMap()) {
      read_mapping(kv.second, key + ".", field, keys);
      continue;
    }
    const auto it = keys.find(key);
    if (it == keys.end())
      throw InputError(field + ": unknown key (misspelt? see `drystone plan --help`)");
    it->second(kv.second, field);
  }
}

}  // namespace

void validate_planner_settings(const PlannerSettings& s, const std::string& source) {
  auto fail = [&](const std::string& key, const std::string& rule, double got) {
    throw InputError(source + ": planner." + key + ": " + rule + " (got " + number(got) + ")");
  };
  auto positive = [&](const char* key, double v) {
    if (!(v > 0.0)) fail(key, "must be > 0", v);
  };
  auto non_negative = [&](const char* key, double v) {
    if (!(v >= 0.0)) fail(key, "must be >= 0", v);
  };
  auto at_least_one = [&](const char* key, int v) {
    if (v < 1) fail(key, "must be >= 1", v);
  };
  at_least_one("knn", s.knn);
  at_least_one("max_icp_candidates", s.max_icp_candidates);
  at_least_one("max_icp_per_stone", s.max_icp_per_stone);
  at_least_one("seat_tries", s.seat_tries);
  at_least_one("icp_iterations", s.icp_iterations);
  at_least_one("max_physics_candidates", s.max_physics_candidates);
  positive("course_candidate_spacing_m", s.course_candidate_spacing_m);
  positive("slide_step_m", s.slide_step_m);
  positive("scoring_cell_m", s.scoring_cell_m);
  positive("icp_max_correspondence_m", s.icp_max_correspondence_m);
  positive("search.surface_cell_m", s.search.surface_cell_m);
  positive("search.rim_step_m", s.search.rim_step_m);
  positive("search.low_band_m", s.search.low_band_m);
  positive("search.candidate_spacing_m", s.search.candidate_spacing_m);
  positive("settle.max_time_s", s.settle.max_time_s);
  for (const auto& [key, v] : std::map<std::string, double>{
           {"min_horizontal_vertical_ratio", s.min_horizontal_vertical_ratio},
           {"max_penetration_before_icp_m", s.max_penetration_before_icp_m},
           {"max_penetration_m", s.max_penetration_m},
           {"max_protrusion_m", s.max_protrusion_m},
           {"max_end_protrusion_m", s.max_end_protrusion_m},
           {"through_stone_tolerance_m", s.through_stone_tolerance_m},
           {"min_opposite_slot_m", s.min_opposite_slot_m},
           {"face_inset_m", s.face_inset_m},
           {"joint_tolerance_m", s.joint_tolerance_m},
           {"min_joint_slot_m", s.min_joint_slot_m},
           {"covered_face_m", s.covered_face_m},
           {"joint_neighbour_rise_m", s.joint_neighbour_rise_m},
           {"max_slide_m", s.max_slide_m},
           {"max_candidate_band_m", s.max_candidate_band_m},
           {"max_inward_shift_m", s.max_inward_shift_m},
           {"max_rise_m", s.max_rise_m},
           {"seat_separation_m", s.seat_separation_m},
           {"snug_tolerance_m", s.snug_tolerance_m},
           {"contact_band_m", s.contact_band_m},
           {"support_margin_m", s.support_margin_m},
           {"min_icp_inlier_fraction", s.min_icp_inlier_fraction},
           {"max_reseat_translation_m", s.max_reseat_translation_m},
           {"weight_under_gap", s.weight_under_gap},
           {"weight_face_gap", s.weight_face_gap},
           {"weight_height", s.weight_height},
           {"weight_course_step", s.weight_course_step},
           {"search.gap_closing_radius_m", s.search.gap_closing_radius_m},
           {"search.rim_depth_m", s.search.rim_depth_m},
           {"settle.drop_height_m", s.settle.drop_height_m},
           {"settle.dynamic_radius_m", s.settle.dynamic_radius_m},
           {"settle.static_margin_m", s.settle.static_margin_m},
           {"settle.max_candidate_translation_m", s.settle.max_candidate_translation_m},
           {"settle.max_placed_translation_m", s.settle.max_placed_translation_m}})
    non_negative(key.c_str(), v);
  if (s.min_top_normal_up < -1.0 || s.min_top_normal_up > 1.0)
    fail("min_top_normal_up", "must be in [-1, 1]", s.min_top_normal_up);
  if (s.min_top_normal_inward < -1.0 || s.min_top_normal_inward > 1.0)
    fail("min_top_normal_inward", "must be in [-1, 1]", s.min_top_normal_inward);
  if (s.min_other_face_down < -1.0 || s.min_other_face_down > 1.0)
    fail("min_other_face_down", "must be in [-1, 1]", s.min_other_face_down);
}

void apply_planner_yaml(const std::string& yaml_text, const std::filesystem::path& name,
                        PlannerSettings& settings) {
  const std::string file = name.string();
  YAML::Node root;
  try {
    root = YAML::Load(yaml_text);
  } catch (const YAML::Exception& e) {
    throw InputError(file + ": not valid YAML: " + e.what());
  }
  if (!root.IsMap() || !root["planner"]) return;
  PlannerSettings updated = settings;  // all or nothing
  auto keys = readers(updated);
  read_mapping(root["planner"], "", file + ": planner", keys);
  validate_planner_settings(updated, file);
  settings = updated;
}

void apply_planner_overrides(const std::vector<std::string>& assignments, const std::string& source,
                             PlannerSettings& settings) {
  PlannerSettings updated = settings;
  auto keys = readers(updated);
  for (const auto& assignment : assignments) {
    const auto equals = assignment.find('=');
    if (equals == std::string::npos || equals == 0)
      throw InputError(source + " '" + assignment + "': expected KEY=VALUE");
    const std::string key = assignment.substr(0, equals);
    const auto it = keys.find(key);
    if (it == keys.end())
      throw InputError(source + " '" + assignment + "': unknown planner setting '" + key + "'");
    YAML::Node value;
    try {
      value = YAML::Load(assignment.substr(equals + 1));
    } catch (const YAML::Exception& e) {
      throw InputError(source + " '" + assignment + "': not a value: " + e.what());
    }
    it->second(value, source + " planner." + key);
  }
  validate_planner_settings(updated, source);
  settings = updated;
}

std::vector<std::string> planner_setting_keys() {
  PlannerSettings scratch;
  std::vector<std::string> names;
  for (const auto& [key, reader] : readers(scratch)) names.push_back(key);
  return names;
}

}  // namespace drystone::planner
