// `drystone simulate` on the 2-stone paper-wall site (autonomous, the simulated operator): the
// planner asks for one stone to be turned over, the operator turns it sim-side, and the controller
// must find it again by itself (issue 7, paper 3.2): RelocalizeFlipped sweeps lidar_right's fan
// across where the stone lay and runs multi-start ICP on the returns; the grasp of that stone is
// then planned on the ICP estimate, not on the simulator's pose. Checks that the relocalisation
// ran on the LiDAR data (no longer a ground-truth step), that it found the stone within 5 cm /
// 5 deg of the simulator's truth, and that the turned stone was then placed.
#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "drystone/firmware_like/cli.hpp"

namespace fs = std::filesystem;

namespace {

int run(std::vector<std::string> args) {
  std::vector<char*> argv;
  for (auto& a : args) argv.push_back(a.data());
  return drystone::firmware_like::run_cli(static_cast<int>(argv.size()), argv.data());
}

}  // namespace

TEST(SimulateFlip, TurnedStoneIsFoundAgainByMultiStartIcp) {
  const fs::path out = fs::path(DRYSTONE_BINARY_DIR) / "test-out" / "simulate-flip";
  fs::remove_all(out);
  const std::string site = std::string(DRYSTONE_SOURCE_DIR) + "/config/sites/paper-wall.yaml";
  ASSERT_EQ(run({"drystone", "simulate", "--site", site, "--out", out.string(), "--stones", "2"}),
            0);
  std::ifstream in(out / "report.json");
  const auto report = nlohmann::json::parse(in);
  const auto& sim = report.at("simulation");
  const auto& perception = sim.at("perception");
  std::cout << "simulate --stones 2: perception " << perception.dump() << '\n';

  // The run turned a stone over (seeded site: the planner asks for one flip).
  ASSERT_GE(sim.at("flips").get<int>(), 1);
  const auto& steps = sim.at("ground_truth_steps");
  EXPECT_EQ(std::find(steps.begin(), steps.end(), "relocalize_stone"), steps.end());
  // Every "flipped" answer was followed by a relocalisation on the LiDAR data, each found the
  // stone on the sweep's returns, within 5 cm / 5 deg of the truth.
  const int attempts = perception.at("flipped_relocalize_attempts").get<int>();
  EXPECT_GE(attempts, 1);
  EXPECT_EQ(perception.at("flipped_relocalize_found").get<int>(), attempts);
  EXPECT_EQ(perception.at("flipped_relocalize_from_sweep").get<int>(), attempts);
  EXPECT_GE(perception.at("flipped_relocalize_starts").get<int>(), 24);
  EXPECT_LT(perception.at("flipped_relocalize_error_max_m").get<double>(), 0.05);
  EXPECT_LT(perception.at("flipped_relocalize_error_max_deg").get<double>(), 5.0);
  // ... and the turned stone was grasped on that estimate and placed.
  EXPECT_EQ(report.at("stones_placed").get<int>(), 2);
  EXPECT_EQ(sim.at("disturbed_stones").get<int>(), 0);
}
