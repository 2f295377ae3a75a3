// Planning time of the geometric planner per stone, and how it grows with the inventory
// (issue 5): the paper-wall site with 10, 40 and 160 generated stones in the inventory, planning
// the next stone on a wall that already holds its first stones (planned, settled poses). Each
// iteration is one full PlacementPlanner::plan() call (rim, matching, heuristics, ICP, ODE,
// scoring) on both cores. Run: build/bench-bin/bench_placement
// (--benchmark_repetitions=N for spread; the per-stone median and p95 of a whole 40-stone build
// are in `drystone plan`'s report.json under planning_s).
#include "drystone/model/site.hpp"
#include "drystone/planner/placement_planner.hpp"

#include <benchmark/benchmark.h>

#include <map>
#include <memory>
#include <stdexcept>

namespace {

using namespace drystone;

struct Fixture {
  model::SiteSpec site;
  model::Heightfield terrain;
  std::unique_ptr<planner::WallGeometry> wall;
  std::vector<model::Stone> stones;
  std::vector<planner::StoneAttributes> attributes;
  std::vector<physics::PlacedStone> placed;
  std::vector<std::size_t> available;
  std::unique_ptr<planner::PlacementPlanner> planner;
};

// One fixture per inventory size, built on first use: attributes of every stone, then the first
// `kWallStones` stones planned and kept at their settled poses, so the timed call plans on a
// partly built wall as in the middle of a build.
constexpr int kWallStones = 4;

Fixture& fixture(std::size_t inventory) {
  static std::map<std::size_t, std::unique_ptr<Fixture>> cache;
  auto& slot = cache[inventory];
  if (slot) return *slot;
  slot = std::make_unique<Fixture>();
  Fixture& f = *slot;
  f.site = model::load_site(DRYSTONE_SOURCE_DIR "/config/sites/paper-wall.yaml");
  f.site.inventory.count = inventory;
  f.terrain = model::build_terrain(f.site.terrain);
  f.wall = std::make_unique<planner::WallGeometry>(f.site.wall, f.terrain);
  f.stones = model::build_inventory(f.site.inventory);
  for (const auto& stone : f.stones)
    f.attributes.push_back(planner::compute_stone_attributes(stone));
  for (std::size_t i = 0; i < f.stones.size(); ++i) f.available.push_back(i);
  planner::PlannerSettings settings;
  settings.threads = 2;
  f.planner = std::make_unique<planner::PlacementPlanner>(*f.wall, f.terrain, settings);
  for (int k = 0; k < kWallStones; ++k) {
    const auto result = f.planner->plan(f.attributes, f.available, f.placed);
    if (result.status != planner::PlanStatus::kPlaced)
      throw std::runtime_error("fixture: " + result.reason);
    const auto& best = result.ranked.front();
    f.placed.push_back({&f.stones[best.stone_index], best.settled_site_T_stone});
    std::erase(f.available, best.stone_index);
  }
  return f;
}

void BM_PlanNextStone(benchmark::State& state) {
  Fixture& f = fixture(static_cast<std::size_t>(state.range(0)));
  std::size_t poses = 0;
  for (auto _ : state) {
    const auto result = f.planner->plan(f.attributes, f.available, f.placed);
    benchmark::DoNotOptimize(result.status);
    for (const auto& [name, count] : result.stage_counts)
      if (name == "poses") poses = count;
  }
  state.counters["inventory"] = double(state.range(0));
  state.counters["wall_stones"] = kWallStones;
  state.counters["poses"] = double(poses);
}
BENCHMARK(BM_PlanNextStone)
    ->Arg(10)
    ->Arg(40)
    ->Arg(160)
    ->Unit(benchmark::kSecond)
    ->Iterations(3)
    ->UseRealTime();

}  // namespace
