// `drystone plan` end to end (the README's main job, on a small paper-wall inventory): the
// virtual build plans stone by stone, settles each stone in ODE and writes the issue's outputs.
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

// `drystone stones capacity --plan`: the bound of the plan's stones against the paper-wall, and
// how much of it they use.
TEST(Plan, TheCapacityBoundComparesAPlansStonesWithTheirBest) {
  const fs::path out = fs::path(DRYSTONE_BINARY_DIR) / "test-out" / "plan-capacity";
  fs::remove_all(out);
  const std::string site = std::string(DRYSTONE_SOURCE_DIR) + "/config/sites/paper-wall.yaml";
  ASSERT_EQ(run_drystone({"drystone", "plan", "--site", site, "--out", out.string(), "--stones",
                          "3", "--threads", "2"}),
            0);
  const fs::path capacity = out / "capacity.json";
  ASSERT_EQ(run_drystone({"drystone", "stones", "capacity", "--site", site, "--plan", out.string(),
                          "--out", capacity.string(), "--directions", "60", "--grid", "0.04",
                          "--height", "2"}),
            0);
  std::ifstream in(capacity);
  const auto c = nlohmann::json::parse(in);
  // The plan's inventory (its report.json's seed and stone count), not the site's 40 stones:
  // three boulders cover the lowest band at most, nothing near 2 m.
  EXPECT_EQ(c.at("stones").get<int>(), 3);
  EXPECT_LE(c.at("height_bound_m").get<double>(), 0.5);
  EXPECT_EQ(c.at("per_stone").size(), 3u);
  EXPECT_DOUBLE_EQ(c.at("per_stone_height_m").get<double>(), 2.0);
  const auto& heights = c.at("heights");
  ASSERT_EQ(heights.size(), 12u);  // 0.25 .. 3 m
  for (std::size_t j = 1; j < heights.size(); ++j)
    EXPECT_GT(heights[j].at("cover_needed_m2").get<double>(),
              heights[j - 1].at("cover_needed_m2").get<double>());
  const auto& plan = c.at("plan");
  const int placed = plan.at("stones_placed").get<int>();
  EXPECT_GE(placed, 2);
  ASSERT_EQ(static_cast<int>(plan.at("per_stone").size()), placed);
  // Every placed stone covers some face, and no more than its bound (within the two grids).
  for (const auto& s : plan.at("per_stone")) {
    EXPECT_GT(s.at("cover_m2").get<double>(), 0.0) << s.at("id");
    EXPECT_LE(s.at("use").get<double>(), 1.15) << s.at("id");
  }
  // The report's own per-stone cover agrees with the capacity command's measurement.
  std::ifstream rin(out / "report.json");
  const auto report = nlohmann::json::parse(rin);
  double report_cover = 0.0;
  for (const auto& [id, m2] : report.at("face_cover_m2_by_stone").items())
    report_cover += m2.get<double>();
  EXPECT_NEAR(report_cover, plan.at("cover_m2").get<double>(), 1e-9);

  // A --seed that is not the plan's is refused.
  EXPECT_EQ(run_drystone({"drystone", "stones", "capacity", "--site", site, "--plan", out.string(),
                          "--seed", "7", "--directions", "20", "--grid", "0.05"}),
            2);

  // A placements.json naming a stone the site does not have is refused, and nothing is written.
  const fs::path bad = out / "bad";
  fs::create_directories(bad);
  std::ofstream(bad / "placements.json")
      << R"({"placements": {"no_such_stone": {"index": 0, "matrix": [1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,1]}}})";
  const fs::path bad_out = bad / "capacity.json";
  EXPECT_EQ(run_drystone({"drystone", "stones", "capacity", "--site", site, "--plan", bad.string(),
                          "--out", bad_out.string(), "--directions", "20", "--grid", "0.05"}),
            2);
  EXPECT_FALSE(fs::exists(bad_out));
}

// `drystone plan --continue DIR`: a designer builds on an earlier wall. The earlier build's
// placements.json is cut back to its first stone, so the stones it placed after that are
// stones/ meshes again, the inventory the continued build plans with.
TEST(Plan, ABuildContinuesOnTheWallOfAnEarlierOne) {
  const fs::path root = fs::path(DRYSTONE_BINARY_DIR) / "test-out" / "plan-continue";
  fs::remove_all(root);
  const fs::path first = root / "first", cut = root / "cut", next = root / "next";
  const std::string site = std::string(DRYSTONE_SOURCE_DIR) + "/config/sites/paper-wall.yaml";
  ASSERT_EQ(run_drystone({"drystone", "plan", "--site", site, "--out", first.string(), "--stones",
                          "3", "--threads", "2"}),
            0);
  fs::create_directories(cut);
  fs::copy(first / "stones", cut / "stones", fs::copy_options::recursive);
  nlohmann::json placements;
  {
    std::ifstream in(first / "placements.json");
    placements = nlohmann::json::parse(in);
  }
  ASSERT_GE(placements.at("placements").size(), 2u);
  std::string kept;
  for (const auto& [id, entry] : placements.at("placements").items())
    if (entry.at("index").get<int>() == 0) kept = id;
  ASSERT_FALSE(kept.empty());
  nlohmann::json one = placements;
  one["placements"] = nlohmann::json::object({{kept, placements["placements"][kept]}});
  std::ofstream(cut / "placements.json") << one.dump(2);

  ASSERT_EQ(run_drystone({"drystone", "plan", "--site", site, "--continue", cut.string(), "--out",
                          next.string(), "--threads", "2"}),
            0);
  std::ifstream rin(next / "report.json");
  const auto report = nlohmann::json::parse(rin);
  EXPECT_EQ(report.at("continued_from").get<std::string>(), cut.string());
  EXPECT_EQ(report.at("stones_in_wall_at_start").get<int>(), 1);
  EXPECT_EQ(report.at("stones_available").get<int>(), 3);
  const int placed = report.at("stones_placed").get<int>();
  EXPECT_GE(placed, 2);
  ASSERT_EQ(static_cast<int>(report.at("placements").size()), placed - 1);
  EXPECT_EQ(report.at("placements")[0].at("index").get<int>(), 1);
  for (const auto& p : report.at("placements"))
    EXPECT_NE(p.at("stone_id").get<std::string>(), kept);
  EXPECT_TRUE(report.at("stable").get<bool>());
  // The wall it started from is where the earlier build left it.
  std::ifstream pin(next / "placements.json");
  const auto after = nlohmann::json::parse(pin).at("placements");
  ASSERT_TRUE(after.contains(kept));
  EXPECT_EQ(after.at(kept).at("index").get<int>(), 0);
  for (int k = 0; k < 3; ++k)
    EXPECT_NEAR(after.at(kept).at("position_m")[k].get<double>(),
                placements["placements"][kept]["position_m"][k].get<double>(), 0.02)
        << k;

  // --stones does not apply to a continued build, and a build is never written over the one
  // it continues.
  EXPECT_EQ(run_drystone({"drystone", "plan", "--site", site, "--continue", cut.string(), "--out",
                          (root / "refused").string(), "--stones", "2"}),
            2);
  EXPECT_FALSE(fs::exists(root / "refused"));
  EXPECT_EQ(run_drystone({"drystone", "plan", "--site", site, "--continue", cut.string(), "--out",
                          cut.string()}),
            2);
  EXPECT_FALSE(fs::exists(cut / "report.json"));
}

// `drystone plan --beam-width 2 --branching 2`: the build searches over partial walls and says
// so in report.json; a beam of 0 is refused before any work.
TEST(Plan, ABeamSearchBuildsTheWallAndItsReportSaysHowItSearched) {
  const fs::path root = fs::path(DRYSTONE_BINARY_DIR) / "test-out" / "plan-beam";
  fs::remove_all(root);
  const std::string site = std::string(DRYSTONE_SOURCE_DIR) + "/config/sites/paper-wall.yaml";
  ASSERT_EQ(
      run_drystone({"drystone", "plan", "--site", site, "--out", (root / "beam").string(),
                    "--stones", "3", "--threads", "2", "--beam-width", "2", "--branching", "2"}),
      0);
  std::ifstream in(root / "beam" / "report.json");
  const auto report = nlohmann::json::parse(in);
  EXPECT_EQ(report.at("search").at("beam_width").get<int>(), 2);
  EXPECT_EQ(report.at("search").at("branching").get<int>(), 2);
  EXPECT_GE(report.at("search").at("plans").get<int>(), 4);
  const int placed = report.at("stones_placed").get<int>();
  EXPECT_GE(placed, 2);
  ASSERT_EQ(static_cast<int>(report.at("placements").size()), placed);
  for (const auto& p : report.at("placements"))
    EXPECT_TRUE(p.at("candidates").contains("search_rank")) << p.dump();
  EXPECT_TRUE(report.at("stable").get<bool>());

  EXPECT_NE(run_drystone({"drystone", "plan", "--site", site, "--out", (root / "zero").string(),
                          "--stones", "3", "--beam-width", "0"}),
            0);
  EXPECT_FALSE(fs::exists(root / "zero"));
}
