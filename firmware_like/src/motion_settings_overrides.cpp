// `drystone simulate --motion-set KEY=VALUE`: GraspMotionSettings' numeric fields (and the
// planner motion settings' transit_margin_m) by name, so a run can change a clearance or a speed
// without a rebuild, and a typo is refused by name instead of falling back to a default.
#include "drystone/firmware_like/sim_services.hpp"
#include "drystone/model/errors.hpp"

#include <fmt/format.h>
#include <fmt/ranges.h>

#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <map>

namespace drystone::firmware_like {

namespace {

struct Field {
  double& (*member)(GraspMotionSettings&);  // the field in the settings
  double min, max;                          // inclusive
};

// A field of GraspMotionSettings, or of the planner's motion settings it holds.
template <double GraspMotionSettings::*M>
double& own(GraspMotionSettings& s) {
  return s.*M;
}
template <double planner::MotionSettings::*M>
double& motion(GraspMotionSettings& s) {
  return s.motion.*M;
}

const std::map<std::string, Field>& fields() {
  static const std::map<std::string, Field> table{
      {"escape_lift_m", {own<&GraspMotionSettings::escape_lift_m>, 0.0, 2.0}},
      {"contact_back_out_min_m", {own<&GraspMotionSettings::contact_back_out_min_m>, 0.0, 2.0}},
      {"survey_hull_grasp_clearance_m",
       {own<&GraspMotionSettings::survey_hull_grasp_clearance_m>, 0.0, 0.4}},
      {"survey_hull_grasp_clearance_step_m",
       {own<&GraspMotionSettings::survey_hull_grasp_clearance_step_m>, 0.0, 0.3}},
      {"sample_dt_s", {own<&GraspMotionSettings::sample_dt_s>, 0.01, 0.5}},
      {"start_tolerance", {own<&GraspMotionSettings::start_tolerance>, 0.0, 1.0}},
      {"time_scale", {own<&GraspMotionSettings::time_scale>, 1.0, 20.0}},
      {"max_velocity_fraction", {own<&GraspMotionSettings::max_velocity_fraction>, 0.05, 1.0}},
      {"scan_reach_m", {own<&GraspMotionSettings::scan_reach_m>, 2.0, 8.0}},
      {"scan_height_m", {own<&GraspMotionSettings::scan_height_m>, 0.5, 6.0}},
      {"regrasp_m", {own<&GraspMotionSettings::regrasp_m>, 0.0, 0.5}},
      {"regrasp_deg", {own<&GraspMotionSettings::regrasp_deg>, 0.0, 45.0}},
      {"release_height_m", {own<&GraspMotionSettings::release_height_m>, 0.0, 0.3}},
      {"set_down_from_m", {own<&GraspMotionSettings::set_down_from_m>, 0.05, 1.5}},
      {"set_down_overtravel_m", {own<&GraspMotionSettings::set_down_overtravel_m>, 0.0, 0.2}},
      {"set_down_overtravel_speed_m_s",
       {own<&GraspMotionSettings::set_down_overtravel_speed_m_s>, 0.005, 0.5}},
      {"set_down_raise_max_m", {own<&GraspMotionSettings::set_down_raise_max_m>, 0.0, 0.5}},
      {"transfer_contact_tolerance_m",
       {own<&GraspMotionSettings::transfer_contact_tolerance_m>, -0.3, 0.05}},
      {"rescan_sweep_rad", {own<&GraspMotionSettings::rescan_sweep_rad>, 0.0, 3.2}},
      {"stone_sweep_rad", {own<&GraspMotionSettings::stone_sweep_rad>, 0.0, 3.2}},
      {"stone_sweep_opening_m", {own<&GraspMotionSettings::stone_sweep_opening_m>, 0.0, 2.0}},
      {"survey_sweep_rad", {own<&GraspMotionSettings::survey_sweep_rad>, 0.0, 6.3}},
      {"survey_reach_m", {own<&GraspMotionSettings::survey_reach_m>, 2.0, 8.0}},
      {"survey_height_m", {own<&GraspMotionSettings::survey_height_m>, 0.5, 6.0}},
      {"transit_margin_m", {motion<&planner::MotionSettings::transit_margin_m>, 0.0, 0.5}},
  };
  return table;
}

}  // namespace

void apply_motion_overrides(const std::vector<std::string>& assignments, const std::string& source,
                            GraspMotionSettings& settings) {
  GraspMotionSettings updated = settings;  // all or nothing
  for (const auto& assignment : assignments) {
    const auto equals = assignment.find('=');
    if (equals == std::string::npos || equals == 0)
      throw InputError(source + " '" + assignment + "': expected KEY=VALUE");
    const std::string key = assignment.substr(0, equals);
    const std::string text = assignment.substr(equals + 1);
    const auto it = fields().find(key);
    if (it == fields().end())
      throw InputError(source + " '" + assignment + "': unknown motion setting '" + key +
                       "' (keys: " + fmt::format("{}", fmt::join(motion_setting_keys(), ", ")) +
                       ")");
    char* end = nullptr;
    errno = 0;
    const double value = std::strtod(text.c_str(), &end);
    if (text.empty() || end != text.c_str() + text.size() || errno == ERANGE ||
        !std::isfinite(value))
      throw InputError(source + " '" + assignment + "': " + key + " must be a number (got '" +
                       text + "')");
    const Field& field = it->second;
    if (value < field.min || value > field.max)
      throw InputError(fmt::format("{} '{}': {} must be in [{}, {}] (got {})", source, assignment,
                                   key, field.min, field.max, value));
    field.member(updated) = value;
  }
  settings = updated;
}

std::vector<std::string> motion_setting_keys() {
  std::vector<std::string> names;
  for (const auto& [key, field] : fields()) names.push_back(key);
  return names;
}

}  // namespace drystone::firmware_like
