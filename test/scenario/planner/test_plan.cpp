// `drystone plan` end to end (the README's main job, on a small paper-wall inventory): the
// virtual build plans stone by stone, settles each stone in ODE and writes the outputs.
// Checks the report's fields and their ranges, one placement record per placed stone with its
// candidate counts, a mesh per placed stone, the as-built and target meshes, and that the
// small wall stands (every stone placed on an empty site goes on the first course).
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "../run_drystone.hpp"

namespace fs = std::filesystem;

using drystone::testing::run_drystone;

TEST(Plan, ASmallInventoryIsBuiltVirtuallyAndEveryOutputIsWritten) {
  const fs::path out = fs::path(DRYSTONE_BINARY_DIR) / "test-out" / "plan-4";
  fs::remove_all(out);
  const std::string site = std::string(DRYSTONE_SOURCE_DIR) + "/config/sites/paper-wall.yaml";
  ASSERT_EQ(run_drystone({"drystone", "plan", "--site", site, "--out", out.string(), "--stones",
                          "4", "--threads", "2"}),
            0);
  for (const char* f :
       {"report.json", "asbuilt.ply", "target.ply", "placements.json", "face_coverage.txt"})
    EXPECT_TRUE(fs::exists(out / f)) << f;

  std::ifstream in(out / "report.json");
  const auto report = nlohmann::json::parse(in);
  EXPECT_EQ(report.at("stones_available").get<int>(), 4);
  const int placed = report.at("stones_placed").get<int>();
  EXPECT_GE(placed, 3);
  EXPECT_TRUE(report.at("stable").get<bool>());
  EXPECT_LE(report.at("max_settle_displacement_m").get<double>(), 0.02);
  for (const char* k : {"wall_height_m", "face_coverage", "void_fraction"})
    EXPECT_TRUE(report.at(k).is_number()) << k;
  for (const char* k : {"p50", "p95", "max"})
    EXPECT_TRUE(report.at("face_deviation_m").at(k).is_number()) << k;
  for (const char* k : {"median", "p95", "total"})
    EXPECT_GT(report.at("planning_s").at(k).get<double>(), 0.0) << k;
  const auto& placements = report.at("placements");
  ASSERT_EQ(static_cast<int>(placements.size()), placed);
  for (const auto& p : placements) {
    const auto id = p.at("stone_id").get<std::string>();
    EXPECT_TRUE(fs::exists(out / "stones" / (id + ".ply"))) << id;
    EXPECT_EQ(p.at("pose").at("position_m").size(), 3u);
    EXPECT_TRUE(p.at("score").is_number());
    EXPECT_GT(p.at("candidates").at("poses").get<int>(), 0) << id;
    EXPECT_GE(p.at("candidates").at("stable").get<int>(), 1) << id;
    EXPECT_GT(p.at("planning_s").get<double>(), 0.0);
    // On the first course: the stone's centre below 1 m.
    EXPECT_LT(p.at("pose").at("position_m").at(2).get<double>(), 1.0) << id;
  }
  std::ifstream pin(out / "placements.json");
  const auto placements_file = nlohmann::json::parse(pin);
  EXPECT_EQ(placements_file.at("frame").get<std::string>(), "site");
  ASSERT_EQ(static_cast<int>(placements_file.at("placements").size()), placed);
  for (const auto& p : placements)
    EXPECT_TRUE(placements_file.at("placements").contains(p.at("stone_id").get<std::string>()));
}
