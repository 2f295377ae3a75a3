// The `planner:` section of a site file and --planner-set: values reach the settings, and every
// bad value is an error naming the file and the dotted field.
#include "drystone/model/errors.hpp"
#include "drystone/model/site.hpp"
#include "drystone/planner/planner_settings_yaml.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>

namespace drystone::planner {
namespace {

std::string error_of(const std::string& yaml) {
  PlannerSettings settings;
  try {
    apply_planner_yaml(yaml, "site.yaml", settings);
  } catch (const InputError& e) {
    return e.what();
  }
  return "";
}

TEST(PlannerSettingsYaml, ValuesReachTheSettings) {
  PlannerSettings settings;
  apply_planner_yaml(R"(
planner:
  seat_tries: 4
  weight_height: 0.5
  course_poses: false
  max_reseat_rotation_deg: 30
  stuck_search_factor: 3
  whole_wall_max_late_translation_m: 0.005
  whole_wall_late_window_s: 0.4
  search:
    low_band_m: 0.4
  settle:
    max_time_s: 2.5
)",
                     "site.yaml", settings);
  EXPECT_EQ(settings.seat_tries, 4);
  EXPECT_DOUBLE_EQ(settings.weight_height, 0.5);
  EXPECT_FALSE(settings.course_poses);
  EXPECT_NEAR(settings.max_reseat_rotation_rad, 30.0 * M_PI / 180.0, 1e-12);
  EXPECT_EQ(settings.stuck_search_factor, 3);
  EXPECT_DOUBLE_EQ(settings.whole_wall_max_late_translation_m, 0.005);
  EXPECT_DOUBLE_EQ(settings.whole_wall_late_window_s, 0.4);
  EXPECT_DOUBLE_EQ(settings.search.low_band_m, 0.4);
  EXPECT_DOUBLE_EQ(settings.settle.max_time_s, 2.5);
}

TEST(PlannerSettingsYaml, NoSectionChangesNothing) {
  PlannerSettings settings;
  apply_planner_yaml("", "site.yaml", settings);
  EXPECT_EQ(settings.seat_tries, PlannerSettings{}.seat_tries);
}

TEST(PlannerSettingsYaml, BadValuesNameFileAndField) {
  EXPECT_NE(
      error_of("planner:\n  seat_trys: 3\n").find("site.yaml: planner.seat_trys: unknown key"),
      std::string::npos);
  EXPECT_NE(error_of("planner:\n  search:\n    low_band: 1\n").find("planner.search.low_band"),
            std::string::npos);
  EXPECT_NE(error_of("planner:\n  weight_height: high\n").find("planner.weight_height: wrong type"),
            std::string::npos);
  EXPECT_NE(
      error_of("planner:\n  seat_tries: 0\n").find("planner.seat_tries: must be >= 1 (got 0)"),
      std::string::npos);
  EXPECT_NE(error_of("planner:\n  max_penetration_m: -0.1\n").find("must be >= 0"),
            std::string::npos);
  EXPECT_NE(error_of("planner:\n  search:\n    band_base_quantile: 1.5\n")
                .find("planner.search.band_base_quantile: must be in [0, 1] (got 1.5)"),
            std::string::npos);
  EXPECT_NE(error_of("planner:\n  stuck_search_factor: 0\n")
                .find("planner.stuck_search_factor: must be >= 1 (got 0)"),
            std::string::npos);
  EXPECT_NE(error_of("planner:\n  whole_wall_late_window_s: 0\n")
                .find("planner.whole_wall_late_window_s"),
            std::string::npos);
  EXPECT_NE(error_of("planner: 3\n").find("expected a mapping"), std::string::npos);
}

TEST(PlannerSettingsYaml, AStoneMayBeSetProudOfTheFaceOnlyWithinTheProtrusionTolerance) {
  EXPECT_EQ(error_of("planner:\n  face_inset_m: -0.025\n"), "");  // max_protrusion_m 0.04
  EXPECT_NE(error_of("planner:\n  face_inset_m: -0.05\n")
                .find("planner.face_inset_m: must be > -max_protrusion_m (-0.04) (got -0.05)"),
            std::string::npos);
  EXPECT_EQ(error_of("planner:\n  face_inset_m: -0.05\n  max_protrusion_m: 0.06\n"), "");
}

TEST(PlannerSettingsYaml, AllOrNothing) {
  PlannerSettings settings;
  EXPECT_THROW(apply_planner_yaml("planner:\n  seat_tries: 5\n  knn: 0\n", "site.yaml", settings),
               InputError);
  EXPECT_EQ(settings.seat_tries, PlannerSettings{}.seat_tries);
}

TEST(PlannerSettingsYaml, CommandLineOverrides) {
  PlannerSettings settings;
  apply_planner_overrides({"seat_tries=3", "search.low_band_m=0.5"}, "--planner-set", settings);
  EXPECT_EQ(settings.seat_tries, 3);
  EXPECT_DOUBLE_EQ(settings.search.low_band_m, 0.5);
  for (const char* bad : {"seat_tries", "=3", "nope=1", "seat_tries=many"}) {
    PlannerSettings untouched;
    EXPECT_THROW(apply_planner_overrides({bad}, "--planner-set", untouched), InputError) << bad;
  }
}

TEST(PlannerSettingsYaml, SiteFileCarriesTheSection) {
  std::ifstream in(std::filesystem::path(DRYSTONE_SOURCE_DIR) / "config/sites/paper-wall.yaml");
  const std::string paper_wall((std::istreambuf_iterator<char>(in)), {});
  const auto site = model::parse_site(paper_wall + "planner:\n  seat_tries: 2\n", "t.yaml");
  PlannerSettings settings;
  apply_planner_yaml(site.planner_yaml, site.source, settings);
  EXPECT_EQ(settings.seat_tries, 2);
}

}  // namespace
}  // namespace drystone::planner
