#pragma once
/// @file planner_settings_yaml.hpp
/// The optional `planner:` section of a site file (model::SiteSpec::planner_yaml) and
/// `drystone plan --planner-set KEY=VALUE` overrides: PlannerSettings field names as keys, SI
/// units, angles in degrees where the key ends in `_deg`. Nested keys `search.*` and `settle.*`
/// reach SearchSpaceSettings and physics::SettleParameters.
///
/// Errors: not valid YAML, an unknown key, a wrong type or a value out of range throws
/// InputError naming the file and the dotted field (e.g. `site.yaml: planner.seat_tries:
/// must be >= 1 (got 0)`), so a typo never silently falls back to a default.
/// Thread-safety: reentrant.

#include "drystone/planner/placement_planner.hpp"

#include <filesystem>
#include <string>
#include <vector>

namespace drystone::planner {

/// Applies the `planner:` mapping of `yaml_text` (a document whose top level holds `planner`,
/// as SiteSpec::planner_yaml does) to `settings`; text without a `planner` key changes nothing.
void apply_planner_yaml(const std::string& yaml_text, const std::filesystem::path& name,
                        PlannerSettings& settings);

/// Applies `KEY=VALUE` overrides (e.g. from the command line) in order; `source` names them in
/// errors (e.g. "--planner-set").
void apply_planner_overrides(const std::vector<std::string>& assignments, const std::string& source,
                             PlannerSettings& settings);

/// Range checks on a whole PlannerSettings; throws InputError naming `source` and the
/// field.
void validate_planner_settings(const PlannerSettings& settings, const std::string& source);

/// Every key apply_planner_yaml accepts, sorted (for help texts and error messages).
std::vector<std::string> planner_setting_keys();

}  // namespace drystone::planner
