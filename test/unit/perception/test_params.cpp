#include "drystone/model/errors.hpp"
#include "drystone/perception/params.hpp"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <filesystem>

namespace drystone::perception {
namespace {

using ::testing::HasSubstr;

TEST(PerceptionParams, DefaultsAreValid) {
  EXPECT_EQ(validate(PerceptionParams{}), "");
}

TEST(PerceptionParams, SiteFileWithoutSectionGivesDefaults) {
  const auto p = load_perception_params(std::filesystem::path(DRYSTONE_SOURCE_DIR) /
                                        "config/sites/paper-wall.yaml");
  EXPECT_DOUBLE_EQ(p.map.voxel_size_m, MapParams{}.voxel_size_m);
  EXPECT_DOUBLE_EQ(p.detection.tile_size_m, DetectionParams{}.tile_size_m);
}

TEST(PerceptionParams, ReadsEverySectionAndConvertsDegrees) {
  const auto p = parse_perception_params(R"(
name: x
perception:
  map: {voxel_size_m: 0.04, register_scans: false, max_correction_rotation_deg: 5}
  detection: {tile_size_m: 3.0, min_cluster_points: 10}
  reconstruction: {poisson_depth: 8, roi_center_grapple_m: [0, 0, -0.3], max_hole_edges: 8, poisson_retry_depths: [9, 6], trim_keep_near_grapple_m: 0.04, project_onto_grapple: true, project_onto_grapple_inset_m: 0.015}
  refinement: {correspondence_schedule_m: [0.2, 0.05], multistart_yaw_steps: 2, seed: 9, degenerate_min_eigenvalue: 0.02}
)",
                                         "inline.yaml");
  EXPECT_DOUBLE_EQ(p.map.voxel_size_m, 0.04);
  EXPECT_FALSE(p.map.register_scans);
  EXPECT_NEAR(p.map.max_correction_rotation_rad, 5.0 * M_PI / 180.0, 1e-12);
  EXPECT_DOUBLE_EQ(p.detection.tile_size_m, 3.0);
  EXPECT_EQ(p.detection.min_cluster_points, 10u);
  EXPECT_EQ(p.reconstruction.poisson_depth, 8);
  EXPECT_DOUBLE_EQ(p.reconstruction.roi_center_grapple_m.z(), -0.3);
  EXPECT_EQ(p.reconstruction.max_hole_edges, 8u);
  EXPECT_EQ(p.reconstruction.poisson_retry_depths, (std::vector<int>{9, 6}));
  EXPECT_EQ(p.refinement.correspondence_schedule_m.size(), 2u);
  EXPECT_EQ(p.refinement.multistart_yaw_steps, 2);
  EXPECT_EQ(p.refinement.seed, 9u);
  EXPECT_DOUBLE_EQ(p.reconstruction.trim_keep_near_grapple_m, 0.04);
  EXPECT_TRUE(p.reconstruction.project_onto_grapple);
  EXPECT_DOUBLE_EQ(p.reconstruction.project_onto_grapple_inset_m, 0.015);
  EXPECT_DOUBLE_EQ(p.refinement.degenerate_min_eigenvalue, 0.02);
}

TEST(PerceptionParams, UnknownKeyWrongTypeAndBadValueNameTheField) {
  try {
    parse_perception_params("perception:\n  map:\n    voxel_sise_m: 0.1\n", "site.yaml");
    FAIL();
  } catch (const InputError& e) {
    EXPECT_THAT(e.what(), HasSubstr("site.yaml: perception.map.voxel_sise_m: unknown key"));
  }
  try {
    parse_perception_params("perception:\n  detection:\n    tile_size_m: big\n", "site.yaml");
    FAIL();
  } catch (const InputError& e) {
    EXPECT_THAT(e.what(), HasSubstr("perception.detection.tile_size_m: wrong type"));
  }
  try {
    parse_perception_params("perception:\n  map:\n    voxel_size_m: -1\n", "site.yaml");
    FAIL();
  } catch (const InputError& e) {
    EXPECT_THAT(e.what(), HasSubstr("perception.map.voxel_size_m: must be > 0 (got -1)"));
  }
  try {
    parse_perception_params("perception:\n  reconstruction: {trim_keep_near_grapple_m: -0.1}\n",
                            "site.yaml");
    FAIL();
  } catch (const InputError& e) {
    EXPECT_THAT(e.what(), HasSubstr("perception.reconstruction.trim_keep_near_grapple_m: must be "
                                    ">= 0 (got -0.1)"));
  }
  try {  // the inset may not reach past the self filter's margin (0.03 m by default)
    parse_perception_params("perception:\n  reconstruction: {project_onto_grapple_inset_m: 0.05}\n",
                            "site.yaml");
    FAIL();
  } catch (const InputError& e) {
    EXPECT_THAT(e.what(), HasSubstr("perception.reconstruction.project_onto_grapple_inset_m: "
                                    "must be in [0, reconstruction.self_filter_margin_m = 0.03] "
                                    "(got 0.05)"));
  }
  try {
    parse_perception_params("perception:\n  reconstruction: {poisson_retry_depths: [8, 14]}\n",
                            "site.yaml");
    FAIL();
  } catch (const InputError& e) {
    EXPECT_THAT(
        e.what(),
        HasSubstr(
            "perception.reconstruction.poisson_retry_depths[1]: must be in [4, 11] (got 14)"));
  }
  EXPECT_THROW(parse_perception_params("perception:\n  reconstruction: {poisson_retry_depths: 8}\n",
                                       "s.yaml"),
               InputError);
  EXPECT_THROW(parse_perception_params("perception:\n  mapping: {}\n", "s.yaml"), InputError);
  EXPECT_THROW(parse_perception_params("perception: [1, 2\n", "s.yaml"), InputError);
  EXPECT_THROW(load_perception_params("/nonexistent/site.yaml"), InputError);
}

// A caller that applies only some sections (drystone simulate: reconstruction) reads them over its
// own settings and refuses any other section by name instead of ignoring it.
TEST(PerceptionParams, ACallerApplyingOneSectionReadsItOverItsOwnAndRefusesTheOthers) {
  PerceptionParams base;
  base.reconstruction.max_hole_edges = 96;
  const auto p =
      parse_perception_params("perception:\n  reconstruction: {project_onto_grapple: true}\n",
                              "site.yaml", base, {"reconstruction"}, "drystone simulate");
  EXPECT_TRUE(p.reconstruction.project_onto_grapple);
  EXPECT_EQ(p.reconstruction.max_hole_edges, 96u);  // kept: the file does not set it
  try {
    (void)parse_perception_params("perception:\n  map: {voxel_size_m: 0.04}\n", "site.yaml", base,
                                  {"reconstruction"}, "drystone simulate");
    FAIL() << "a map section was accepted by a caller that does not apply it";
  } catch (const InputError& e) {
    EXPECT_THAT(e.what(), HasSubstr("site.yaml: perception.map: not used by drystone simulate"));
  }
}

}  // namespace
}  // namespace drystone::perception
