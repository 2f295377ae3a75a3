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

// The range a key's value must lie in (checked on the whole settings after reading).
enum class Rule { kAny, kPositive, kNonNegative, kAtLeastOne, kCosine, kFraction };

// One key: how to read it into its field, and the field's value (in the key's unit) to check.
struct Field {
  Reader read;
  std::function<double()> value;
  Rule rule{Rule::kAny};
};

// Every key, bound to its field in `s`: the one table that names the keys and their ranges.
std::map<std::string, Field> fields(PlannerSettings& s) {
  std::map<std::string, Field> keys;
  using enum Rule;
  auto real = [&](const std::string& key, double& v, Rule rule) {
    keys[key] = {[&v](const YAML::Node& n, const std::string& w) {
                   v = scalar<double>(n, w);
                   if (!std::isfinite(v)) throw InputError(w + ": must be finite");
                 },
                 [&v] { return v; }, rule};
  };
  auto degrees = [&](const std::string& key, double& v, Rule rule) {
    keys[key] = {[&v](const YAML::Node& n, const std::string& w) {
                   const double d = scalar<double>(n, w);
                   if (!std::isfinite(d)) throw InputError(w + ": must be finite");
                   v = d * M_PI / 180.0;
                 },
                 [&v] { return v * 180.0 / M_PI; }, rule};
  };
  auto integer = [&](const std::string& key, int& v, Rule rule) {
    keys[key] = {[&v](const YAML::Node& n, const std::string& w) { v = scalar<int>(n, w); },
                 [&v] { return double(v); }, rule};
  };
  auto flag = [&](const std::string& key, bool& v) {
    keys[key] = {[&v](const YAML::Node& n, const std::string& w) { v = scalar<bool>(n, w); },
                 [&v] { return v ? 1.0 : 0.0; }, kAny};
  };
  integer("knn", s.knn, kAtLeastOne);
  real("min_horizontal_vertical_ratio", s.min_horizontal_vertical_ratio, kNonNegative);
  real("min_top_normal_up", s.min_top_normal_up, kCosine);
  real("min_top_normal_inward", s.min_top_normal_inward, kCosine);
  real("max_penetration_before_icp_m", s.max_penetration_before_icp_m, kNonNegative);
  real("max_penetration_m", s.max_penetration_m, kNonNegative);
  real("max_protrusion_m", s.max_protrusion_m, kNonNegative);
  real("max_end_protrusion_m", s.max_end_protrusion_m, kNonNegative);
  real("through_stone_tolerance_m", s.through_stone_tolerance_m, kNonNegative);
  real("min_opposite_slot_m", s.min_opposite_slot_m, kNonNegative);
  real("joint_tolerance_m", s.joint_tolerance_m, kNonNegative);
  real("min_joint_slot_m", s.min_joint_slot_m, kNonNegative);
  real("snug_joint_max_m", s.snug_joint_max_m, kNonNegative);
  real("covered_face_m", s.covered_face_m, kNonNegative);
  real("joint_neighbour_rise_m", s.joint_neighbour_rise_m, kNonNegative);
  real("face_inset_m", s.face_inset_m, kAny);  // < 0: proud of the face, checked below
  real("min_other_face_down", s.min_other_face_down, kCosine);
  flag("level_beds", s.level_beds);
  flag("course_poses", s.course_poses);
  real("course_candidate_spacing_m", s.course_candidate_spacing_m, kPositive);
  integer("max_icp_candidates", s.max_icp_candidates, kAtLeastOne);
  real("max_candidate_band_m", s.max_candidate_band_m, kNonNegative);
  integer("max_icp_per_stone", s.max_icp_per_stone, kAtLeastOne);
  real("max_slide_m", s.max_slide_m, kNonNegative);
  real("slide_step_m", s.slide_step_m, kPositive);
  real("max_inward_shift_m", s.max_inward_shift_m, kNonNegative);
  real("max_rise_m", s.max_rise_m, kNonNegative);
  integer("seat_tries", s.seat_tries, kAtLeastOne);
  real("seat_separation_m", s.seat_separation_m, kNonNegative);
  real("avoid_radius_m", s.avoid_radius_m, kNonNegative);
  flag("snug_seats", s.snug_seats);
  flag("fill_filled_slots", s.fill_filled_slots);
  flag("centre_through_stones", s.centre_through_stones);
  flag("balance_long_through_stones", s.balance_long_through_stones);
  flag("push_by_near_face", s.push_by_near_face);
  flag("relax_joint_rules_when_stuck", s.relax_joint_rules_when_stuck);
  flag("relax_slot_rule_when_stuck", s.relax_slot_rule_when_stuck);
  integer("stuck_search_factor", s.stuck_search_factor, kAtLeastOne);
  real("centred_through_max_gap_m", s.centred_through_max_gap_m, kNonNegative);
  real("snug_tolerance_m", s.snug_tolerance_m, kNonNegative);
  real("contact_band_m", s.contact_band_m, kNonNegative);
  real("support_margin_m", s.support_margin_m, kNonNegative);
  real("icp_max_correspondence_m", s.icp_max_correspondence_m, kPositive);
  integer("icp_iterations", s.icp_iterations, kAtLeastOne);
  real("min_icp_inlier_fraction", s.min_icp_inlier_fraction, kNonNegative);
  integer("max_physics_candidates", s.max_physics_candidates, kAtLeastOne);
  integer("physics_rounds", s.physics_rounds, kAtLeastOne);
  flag("reseat_in_physics", s.reseat_in_physics);
  real("whole_wall_check_s", s.whole_wall_check_s, kNonNegative);
  real("whole_wall_max_translation_m", s.whole_wall_max_translation_m, kNonNegative);
  real("whole_wall_max_late_translation_m", s.whole_wall_max_late_translation_m, kNonNegative);
  real("whole_wall_late_window_s", s.whole_wall_late_window_s, kPositive);
  real("reconcile_as_built_s", s.reconcile_as_built_s, kNonNegative);
  real("reconcile_hold_beyond_m", s.reconcile_hold_beyond_m, kNonNegative);
  flag("reconcile_resettle_after_hold", s.reconcile_resettle_after_hold);
  real("reconcile_hold_still_moving_m", s.reconcile_hold_still_moving_m, kNonNegative);
  real("reconcile_max_correcting_speed_m_s", s.reconcile_max_correcting_speed_m_s, kNonNegative);
  real("reconcile_linear_damping", s.reconcile_linear_damping, kFraction);
  real("reconcile_angular_damping", s.reconcile_angular_damping, kFraction);
  real("robust_offset_m", s.robust_offset_m, kNonNegative);
  real("robust_drop_m", s.robust_drop_m, kNonNegative);
  degrees("robust_tilt_deg", s.robust_tilt_rad, kNonNegative);
  flag("robust_required", s.robust_required);
  real("robust_min_stable_share", s.robust_min_stable_share, kFraction);
  real("max_reseat_translation_m", s.max_reseat_translation_m, kNonNegative);
  degrees("max_reseat_rotation_deg", s.max_reseat_rotation_rad, kNonNegative);
  real("weight_under_gap", s.weight_under_gap, kNonNegative);
  real("weight_face_gap", s.weight_face_gap, kNonNegative);
  real("weight_height", s.weight_height, kNonNegative);
  real("weight_course_step", s.weight_course_step, kNonNegative);
  real("weight_face_cover", s.weight_face_cover, kNonNegative);
  real("weight_pair_depth", s.weight_pair_depth, kNonNegative);
  real("scoring_cell_m", s.scoring_cell_m, kPositive);
  real("search.surface_cell_m", s.search.surface_cell_m, kPositive);
  real("search.rim_step_m", s.search.rim_step_m, kPositive);
  real("search.keypoint_window_m", s.search.keypoint_window_m, kNonNegative);
  real("search.low_band_m", s.search.low_band_m, kPositive);
  real("search.band_base_quantile", s.search.band_base_quantile, kFraction);
  real("search.candidate_spacing_m", s.search.candidate_spacing_m, kPositive);
  real("search.tangent_window_m", s.search.tangent_window_m, kNonNegative);
  degrees("search.max_tangent_slope_deg", s.search.max_tangent_slope_rad, kNonNegative);
  real("search.gap_closing_radius_m", s.search.gap_closing_radius_m, kNonNegative);
  real("gap_closing_inventory_fraction", s.gap_closing_inventory_fraction, kNonNegative);
  real("search.rim_depth_m", s.search.rim_depth_m, kNonNegative);
  real("settle.dynamic_radius_m", s.settle.dynamic_radius_m, kNonNegative);
  real("settle.static_margin_m", s.settle.static_margin_m, kNonNegative);
  real("settle.drop_height_m", s.settle.drop_height_m, kNonNegative);
  real("settle.max_time_s", s.settle.max_time_s, kPositive);
  real("settle.max_candidate_translation_m", s.settle.max_candidate_translation_m, kNonNegative);
  degrees("settle.max_candidate_rotation_deg", s.settle.max_candidate_rotation_rad, kNonNegative);
  real("settle.max_placed_translation_m", s.settle.max_placed_translation_m, kNonNegative);
  return keys;
}

std::string number(double v) {
  std::ostringstream out;
  out << v;
  return out.str();
}

void read_mapping(const YAML::Node& node, const std::string& prefix, const std::string& where,
                  std::map<std::string, Field>& keys) {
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
    it->second.read(kv.second, field);
  }
}

}  // namespace

void validate_planner_settings(const PlannerSettings& settings, const std::string& source) {
  PlannerSettings copy = settings;  // fields() binds to a mutable settings; nothing is written
  for (const auto& [key, field] : fields(copy)) {
    const double v = field.value();
    const char* broken = nullptr;
    switch (field.rule) {
      case Rule::kAny:
        break;
      case Rule::kPositive:
        if (!(v > 0.0)) broken = "must be > 0";
        break;
      case Rule::kNonNegative:
        if (!(v >= 0.0)) broken = "must be >= 0";
        break;
      case Rule::kAtLeastOne:
        if (!(v >= 1.0)) broken = "must be >= 1";
        break;
      case Rule::kCosine:
        if (!(v >= -1.0 && v <= 1.0)) broken = "must be in [-1, 1]";
        break;
      case Rule::kFraction:
        if (!(v >= 0.0 && v <= 1.0)) broken = "must be in [0, 1]";
        break;
    }
    if (broken)
      throw InputError(source + ": planner." + key + ": " + broken + " (got " + number(v) + ")");
  }
  // A stone set proud of the face must still pass the protrusion check it is posed for.
  if (!(settings.face_inset_m > -settings.max_protrusion_m))
    throw InputError(source + ": planner.face_inset_m: must be > -max_protrusion_m (" +
                     number(-settings.max_protrusion_m) + ") (got " +
                     number(settings.face_inset_m) + ")");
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
  auto keys = fields(updated);
  read_mapping(root["planner"], "", file + ": planner", keys);
  validate_planner_settings(updated, file);
  settings = updated;
}

void apply_planner_overrides(const std::vector<std::string>& assignments, const std::string& source,
                             PlannerSettings& settings) {
  PlannerSettings updated = settings;
  auto keys = fields(updated);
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
    it->second.read(value, source + " planner." + key);
  }
  validate_planner_settings(updated, source);
  settings = updated;
}

std::vector<std::string> planner_setting_keys() {
  PlannerSettings scratch;
  std::vector<std::string> names;
  for (const auto& [key, field] : fields(scratch)) names.push_back(key);
  return names;
}

}  // namespace drystone::planner
