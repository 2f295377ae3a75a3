// `drystone simulate` end to end on a small paper-wall site: the controller runtime and the
// simulated HEAP (`drystone heap-sim`, a child process) in lockstep over cannelloni and UDP
// VLP-16 packets on loopback, the real placement, grasp and motion
// planners, the survey (sweep, detection), Digitize (each stone picked up on its survey hull,
// spun in front of the LiDARs, Poisson-reconstructed, set back down and found again by ICP),
// in-grapple ICP, the wall rescan and the turned stones' multi-start ICP on the simulated
// LiDARs. Checks that stones get placed, that no motion disturbed a stone nobody handled nor
// pushed any stone (the simulator's machine contacts) nor shifted one in the wall, that every stone was reconstructed within 5 % of its volume and found
// again within 5 cm / 5 deg where it was set down, that every turned stone was found again
// within 5 cm / 5 deg, that no released stone was dragged off its seat by the retreat, and that
// every output exists.
#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "../run_drystone.hpp"

namespace fs = std::filesystem;

using drystone::testing::run_drystone;

TEST(Simulate, SmallSitePlacesStonesWithoutCollisionAndWritesTheOutputs) {
  const fs::path out =
      fs::path(DRYSTONE_BINARY_DIR) / "test-out" / "simulate-" DRYSTONE_SIMULATE_STONES;
  fs::remove_all(out);
  const std::string site = std::string(DRYSTONE_SOURCE_DIR) + "/config/sites/paper-wall.yaml";
  // The machine is `drystone heap-sim` as a child process (the default link: cannelloni and
  // VLP-16 packets over loopback UDP, lockstep).
  ASSERT_EQ(run_drystone({"drystone", "simulate", "--site", site, "--out", out.string(), "--stones",
                          DRYSTONE_SIMULATE_STONES, "--heap-sim-exe",
                          std::string(DRYSTONE_BINARY_DIR) + "/bin/drystone"}),
            0);
  for (const char* f :
       {"report.json", "asbuilt.ply", "target.ply", "placements.json", "events.jsonl"})
    EXPECT_TRUE(fs::exists(out / f)) << f;
  EXPECT_TRUE(fs::is_directory(out / "stones"));

  std::ifstream in(out / "report.json");
  const auto report = nlohmann::json::parse(in);
  EXPECT_GE(report.at("stones_placed").get<int>(), 1);
  const auto& sim = report.at("simulation");
  EXPECT_EQ(sim.at("machine").get<std::string>(), "heap-sim child process");
  std::cout << "simulate: " << DRYSTONE_SIMULATE_STONES << " stones: " << sim.dump() << '\n';
  EXPECT_GE(report.at("stones_placed").get<int>(), DRYSTONE_SIMULATE_MIN_PLACED);
  // No motion moved a stone nobody handled.
  EXPECT_EQ(sim.at("disturbed_stones").get<int>(), 0);
  // Nor did the grapple or the held stone push any stone 2 cm or more while touching it (the
  // simulator's contacts, report.json's machine_pushes): the collision figure itself, which
  // tells a push from a wall stone settling by itself.
  EXPECT_TRUE(sim.at("machine_pushes").empty()) << sim.at("machine_pushes").dump(1);
  if (DRYSTONE_SIMULATE_CHECK_WALL_SHIFT) {  // nor a stone already in the wall
    EXPECT_LT(sim.at("wall_max_shift_after_placement_m").get<double>(), 0.05);
  }
  // The jaws open wide before the retreat: no released stone is dragged off its seat (jaws left
  // at the pick opening dragged one 0.64 m; with the wide release, 5.5 cm at most, by a stone
  // still settling).
  EXPECT_LT(sim.at("max_shift_during_retreat_m").get<double>(), 0.15);
  for (const auto& p : report.at("placements")) {
    EXPECT_TRUE(p.contains("execution_s"));
    EXPECT_GT(p.at("execution_s").get<double>(), 0.0);
    EXPECT_TRUE(p.contains("alert_count"));
  }
  // A stone the simulated operator turned over was found again by multi-start ICP on the LiDAR
  // data (issue 7; relocalize_stone is no ground-truth step): every attempt on a scan sweep's
  // returns, accepted, within 5 cm / 5 deg of the simulator's pose (the grasp is planned there).
  const auto& perception = sim.at("perception");
  const auto& steps = sim.at("ground_truth_steps");
  EXPECT_EQ(std::find(steps.begin(), steps.end(), "relocalize_stone"), steps.end());
  EXPECT_EQ(std::find(steps.begin(), steps.end(), "survey"), steps.end());
  // The survey: one sweep, every stone detected.
  EXPECT_TRUE(perception.at("survey_from_sweep").get<bool>());
  EXPECT_EQ(perception.at("survey_stones_missed").get<int>(), 0);
  // Digitize: every stone spin-scanned and reconstructed (a closed mesh within 5 % of the true
  // volume), set back down and found there again within 5 cm / 5 deg; the planners use those
  // meshes and poses (no simulator mesh stands in).
  EXPECT_EQ(
      std::find(steps.begin(), steps.end(), "digitize (the mesh of the stone at each detection)"),
      steps.end());
  const int stones = report.at("stones_available").get<int>();
  EXPECT_EQ(perception.at("digitize_spin_scans").get<int>(), stones);
  EXPECT_EQ(perception.at("digitize_reconstructed").get<int>(), stones);
  EXPECT_EQ(perception.at("digitize_located").get<int>(), stones);
  EXPECT_LT(perception.at("digitize_volume_error_max").get<double>(), 0.05);
  EXPECT_LT(perception.at("digitize_locate_error_max_m").get<double>(), 0.05);
  EXPECT_LT(perception.at("digitize_locate_error_max_deg").get<double>(), 5.0);
  const int attempts = perception.at("flipped_relocalize_attempts").get<int>();
  if (sim.at("flips").get<int>() > 0) {
    EXPECT_GE(attempts, 1);
  }
  EXPECT_EQ(perception.at("flipped_relocalize_found").get<int>(), attempts);
  EXPECT_EQ(perception.at("flipped_relocalize_from_sweep").get<int>(), attempts);
  EXPECT_LT(perception.at("flipped_relocalize_error_max_m").get<double>(), 0.05);
  EXPECT_LT(perception.at("flipped_relocalize_error_max_deg").get<double>(), 5.0);
  // Every placement reached the event log.
  std::ifstream events(out / "events.jsonl");
  std::string line;
  int placements = 0;
  while (std::getline(events, line))
    if (line.find("\"type\":\"placement\"") != std::string::npos) ++placements;
  EXPECT_GE(placements, report.at("stones_placed").get<int>());
}
