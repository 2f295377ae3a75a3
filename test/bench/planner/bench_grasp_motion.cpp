// bench_grasp_motion: grasp planning and motion planning time per pick-and-place (median, p95)
// on the paper-wall site's 40 hand-made placements (test/unit/planner/grasp_scenes.hpp), each
// planned with the earlier stones in the wall. Motion time = plan_pick_and_place (which plans the
// grasps again, then the motions) minus the grasp time of the same placement. Iteration budget
// 20000 per OMPL query, seed 1.
#include "grasp_scenes.hpp"

#include <benchmark/benchmark.h>

#include <algorithm>
#include <chrono>
#include <cstdio>

namespace {

using namespace drystone;
using Clock = std::chrono::steady_clock;

double percentile(std::vector<double> v, double p) {
  if (v.empty()) return 0.0;
  std::sort(v.begin(), v.end());
  const double pos = p * double(v.size() - 1);
  const auto lo = std::size_t(pos);
  const std::size_t hi = std::min(lo + 1, v.size() - 1);
  return v[lo] + (pos - double(lo)) * (v[hi] - v[lo]);
}

const planner::testing::PaperWallJob& job() {
  static const auto j = planner::testing::paper_wall_job(
      std::filesystem::path(DRYSTONE_SOURCE_DIR) / "config/sites/paper-wall.yaml");
  return j;
}

void BM_PaperWallPickAndPlace(benchmark::State& state) {
  const auto& machine = planner::testing::machine();
  const planner::ArmKinematics kin(machine);
  const auto start = planner::testing::PaperWallJob::start();
  std::vector<double> grasp_s, motion_s, scene_s;
  std::size_t exact = 0, total = 0;
  for (auto _ : state) {
    for (std::size_t k = 0; k < job().order.size(); ++k) {
      const std::size_t i = job().order[k];
      const auto t0 = Clock::now();
      const planner::PlanningScene scene(machine, job().state_before(k));
      const auto t1 = Clock::now();
      const auto grasps =
          planner::plan_grasps(scene, kin, {job().stones[i].id, job().place[i], start, true});
      const auto t2 = Clock::now();
      const auto result = planner::plan_pick_and_place(
          scene, kin,
          {job().stones[i].id, job().place[i], start, planner::PlanningBudget::of_iterations(20000),
           std::nullopt});
      const auto t3 = Clock::now();
      benchmark::DoNotOptimize(grasps.grasps.size());
      const double g = std::chrono::duration<double>(t2 - t1).count();
      scene_s.push_back(std::chrono::duration<double>(t1 - t0).count());
      grasp_s.push_back(g);
      motion_s.push_back(std::max(0.0, std::chrono::duration<double>(t3 - t2).count() - g));
      exact += result.status == planner::MotionStatus::kExact;
      ++total;
    }
  }
  state.counters["grasp_median_s"] = percentile(grasp_s, 0.5);
  state.counters["grasp_p95_s"] = percentile(grasp_s, 0.95);
  state.counters["motion_median_s"] = percentile(motion_s, 0.5);
  state.counters["motion_p95_s"] = percentile(motion_s, 0.95);
  state.counters["scene_median_s"] = percentile(scene_s, 0.5);
  state.counters["exact_fraction"] = double(exact) / double(std::max<std::size_t>(1, total));
  std::printf(
      "pick-and-place over %zu placements: grasp planning median %.3f s p95 %.3f s; motion "
      "planning median "
      "%.3f s p95 %.3f s; scene build median %.3f s; exact %zu\n",
      total, percentile(grasp_s, 0.5), percentile(grasp_s, 0.95), percentile(motion_s, 0.5),
      percentile(motion_s, 0.95), percentile(scene_s, 0.5), exact);
}
BENCHMARK(BM_PaperWallPickAndPlace)->Unit(benchmark::kSecond)->Iterations(1);

}  // namespace
