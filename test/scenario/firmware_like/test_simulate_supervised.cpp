// `drystone simulate --mode supervised --script FILE` end to end on a 2-stone paper-wall site:
// every transition waits for the operator's `step`, and in the first Select the operator takes
// the second-best solution (`pick 1`), as in the paper's interface. The script is the whole
// operator: no simulated operator answers for it (its standing rules step every transition and
// answer the flip alert). Checks that the run completes (both stones
// placed, every script line issued, Done), that the pick was accepted and executed (the placement
// record of rank 1), and that no motion disturbed a stone nobody handled. It runs the simulator
// in this process (`--can inproc`), the other of simulate's two machines (test_scenario_simulate
// runs the heap-sim child).
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <iostream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "../run_drystone.hpp"

namespace fs = std::filesystem;
using drystone::testing::run_drystone;

namespace {

// The operator steps every gated transition, turns a stone over when the flip alert asks (the
// loop's sim-side flip does the turning), and in the first Select takes the second-best solution.
constexpr const char* kScript = R"(# an operator stepping a 2-stone build
on pending step             # every transition waits for this
on AwaitFlip flipped        # the stone was turned over (by the person with another machine)
when pending Select pick 1  # the first Select: the second-best solution instead of the best
)";

}  // namespace

TEST(SimulateSupervised, ScriptedOperatorStepsThroughAndPicksTheSecondBestSolution) {
  const fs::path out = fs::path(DRYSTONE_BINARY_DIR) / "test-out" / "simulate-supervised";
  fs::remove_all(out);
  fs::create_directories(out);
  const fs::path script = out / "operator.script";
  std::ofstream(script) << kScript;
  const std::string site = std::string(DRYSTONE_SOURCE_DIR) + "/config/sites/paper-wall.yaml";
  ASSERT_EQ(
      run_drystone({"drystone", "simulate", "--site", site, "--out", out.string(), "--stones", "2",
                    "--mode", "supervised", "--script", script.string(), "--can", "inproc"}),
      0);

  std::ifstream in(out / "report.json");
  const auto report = nlohmann::json::parse(in);
  const auto& sim = report.at("simulation");
  std::cout << "simulate --mode supervised: " << sim.dump() << '\n';
  EXPECT_EQ(sim.at("mode"), "supervised");
  EXPECT_EQ(sim.at("operator"), "script");
  EXPECT_EQ(sim.at("final_state"), "Done");
  EXPECT_EQ(report.at("stop_reason"), "inventory used");
  EXPECT_EQ(report.at("stones_placed").get<int>(), 2);
  EXPECT_EQ(sim.at("script_lines").at("issued"), sim.at("script_lines").at("total"));
  EXPECT_GE(sim.at("script_lines").at("rules_fired").get<int>(), 14);
  EXPECT_EQ(sim.at("disturbed_stones").get<int>(), 0);

  // The event log: the gated transitions were shown and stepped (at least 3 before the build,
  // 5 per stone, 1 to Done), the pick was accepted, and the first stone placed was the rank-1
  // solution of the first Select.
  std::ifstream events(out / "events.jsonl");
  std::string line;
  int pending = 0, steps = 0, picks = 0;
  std::vector<nlohmann::json> placements;
  while (std::getline(events, line)) {
    const auto e = nlohmann::json::parse(line);
    const std::string type = e.at("type");
    if (type == "pending") ++pending;
    if (type == "operator" && e.value("command", "") == "step" && e.value("accepted", false))
      ++steps;
    if (type == "operator" && e.value("command", "") == "pick 1" && e.value("accepted", false))
      ++picks;
    if (type == "placement") placements.push_back(e);
  }
  EXPECT_GE(steps, 3 + 5 * 2 + 1);
  EXPECT_GE(pending, steps);
  EXPECT_EQ(picks, 1);
  ASSERT_EQ(placements.size(), 2U);
  EXPECT_EQ(placements[0].at("rank").get<int>(), 1);
  EXPECT_EQ(placements[1].at("rank").get<int>(), 0);
}
