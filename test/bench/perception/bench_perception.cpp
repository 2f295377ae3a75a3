// Time of each perception step on the simulated paper-wall site (40 stones, two VLP-16-like
// scanners, 1 cm range noise): map update per scan, detection, reconstruction of one held stone,
// one refinement, one multi-start refinement.
#include "drystone/model/stone_generator.hpp"
#include "drystone/perception/detection.hpp"
#include "drystone/perception/reconstruction.hpp"
#include "drystone/perception/refinement.hpp"
#include "drystone/perception/scene_map.hpp"
#include "drystone/perception/testing/scenes.hpp"

#include <benchmark/benchmark.h>

#include <random>

namespace {

using namespace drystone;
using namespace drystone::perception;

struct Site {
  testing::Scene scene = testing::staging_scene(std::filesystem::path(DRYSTONE_SOURCE_DIR) / "config/sites/paper-wall.yaml", 1, 40);
  std::vector<testing::SlewScan> scans = testing::slew_scans(scene, testing::CabinRig::heap_like(), testing::LidarPattern{},
                                                             0.0, 2.0 * M_PI, 36, testing::PoseNoise{}, 1);
  model::PointCloud map = [this] {
    SceneMap m;
    for (const auto& s : scans) (void)m.insert(s.points_site, s.origin_site);
    return m.cloud();
  }();
};

Site& site() {
  static Site s;
  return s;
}

void BM_MapUpdatePerScan(benchmark::State& state) {
  auto& s = site();
  std::size_t i = 0;
  SceneMap map;
  for (int k = 0; k < 12; ++k) (void)map.insert(s.scans[k].points_site, s.scans[k].origin_site);
  for (auto _ : state) {
    const auto& scan = s.scans[12 + (i++ % 24)];
    benchmark::DoNotOptimize(map.insert(scan.points_site, scan.origin_site));
  }
  state.counters["map_points"] = double(map.size());
}
BENCHMARK(BM_MapUpdatePerScan)->Unit(benchmark::kMillisecond)->Iterations(24);

void BM_DetectionFortyStones(benchmark::State& state) {
  auto& s = site();
  std::vector<InventoryPrior> priors;
  for (std::size_t i = 0; i < s.scene.stones.size(); ++i)
    priors.push_back({s.scene.stones[i].id, s.scene.poses[i], s.scene.stones[i].extents()});
  for (auto _ : state) benchmark::DoNotOptimize(detect_stones(s.map, priors));
  state.counters["map_points"] = double(s.map.size());
}
BENCHMARK(BM_DetectionFortyStones)->Unit(benchmark::kMillisecond)->Iterations(5);

void BM_ReconstructionOneStone(benchmark::State& state) {
  const auto held = testing::hold_stone(model::generate_stone("b", 760.0, 3, model::kGneissDensity_kg_m3));
  const auto scans = testing::spin_scans(held, testing::CabinRig::heap_like(), testing::LidarPattern{}, {}, 1);
  const auto geometry = held.grapple_geometry();
  for (auto _ : state) benchmark::DoNotOptimize(reconstruct_held_stone(scans, geometry, "b"));
}
BENCHMARK(BM_ReconstructionOneStone)->Unit(benchmark::kMillisecond)->Iterations(3);

model::Transform perturbed(const model::Transform& t, std::mt19937_64& rng) {
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  return t * model::make_transform({0.1 * u(rng), 0.1 * u(rng), 0.05 * u(rng)}, 0.1 * u(rng), 0.1 * u(rng), 0.3 * u(rng));
}

void BM_RefinementOne(benchmark::State& state) {
  auto& s = site();
  std::mt19937_64 rng(1);
  std::size_t i = 0;
  for (auto _ : state) {
    const std::size_t k = i++ % s.scene.stones.size();
    benchmark::DoNotOptimize(
        refine_in_map(s.scene.stones[k], perturbed(s.scene.poses[k], rng), s.map, {}, OrientationPrior::kKnown));
  }
}
BENCHMARK(BM_RefinementOne)->Unit(benchmark::kMillisecond)->Iterations(20);

void BM_RefinementMultiStart(benchmark::State& state) {
  auto& s = site();
  std::mt19937_64 rng(2);
  std::size_t i = 0;
  for (auto _ : state) {
    const std::size_t k = i++ % s.scene.stones.size();
    benchmark::DoNotOptimize(
        refine_in_map(s.scene.stones[k], perturbed(s.scene.poses[k], rng), s.map, {}, OrientationPrior::kUnknown));
  }
}
BENCHMARK(BM_RefinementMultiStart)->Unit(benchmark::kMillisecond)->Iterations(5);

}  // namespace
