// Physics throughput: simulated seconds per wall-clock second for a 40-stone world, and the time
// of one settle validation as the planner runs it. Stones are the model's generated boulders
// (230-1548 kg, 2562-vertex meshes), so hull sizes are realistic.
#include "physics_test_helpers.hpp"

#include "drystone/model/stone_generator.hpp"
#include "drystone/physics/settle.hpp"
#include "drystone/physics/world.hpp"

#include <benchmark/benchmark.h>

namespace drystone::physics {
namespace {

const std::vector<model::Stone>& inventory() {
  static const std::vector<model::Stone> stones = [] {
    model::StoneGeneratorSettings settings;
    settings.count = 40;
    settings.seed = 7;
    return model::generate_stones(settings);
  }();
  return stones;
}

const std::vector<ConvexHull>& hulls() {
  static const std::vector<ConvexHull> out = [] {
    std::vector<ConvexHull> h;
    for (const auto& s : inventory()) h.push_back(compute_simplified_hull(s.mesh.vertices, 3));
    return h;
  }();
  return out;
}

// 40 stones: two rows of 10 on the ground, a second course of 20 released just above them.
void populate(PhysicsWorld& world, const model::Heightfield& terrain) {
  world.set_terrain(terrain);
  for (std::size_t i = 0; i < inventory().size(); ++i) {
    const model::Stone& s = inventory()[i];
    const double x = -7.0 + 1.5 * static_cast<double>(i % 10);
    const double y = (i / 10) % 2 == 0 ? -0.7 : 0.7;
    const double z = (i < 20 ? 0.0 : 1.3) - s.mesh.bounds().min.z() + 0.01;
    world.add_convex(s.id, hulls()[i], s.mass_properties, test::at(x, y, z, 0, 0, 0.1 * i));
  }
}

void BM_World40Stones(benchmark::State& state) {
  const double simulated_s = 2.0;
  WorldSettings settings;
  settings.auto_disable.enabled = state.range(0) != 0;
  for (auto _ : state) {
    state.PauseTiming();
    PhysicsWorld world(settings);
    populate(world, test::flat_terrain(12.0, 0.25));
    state.ResumeTiming();
    world.advance(simulated_s);
    benchmark::DoNotOptimize(world.pose(BodyId{2}));
  }
  state.counters["sim_s_per_wall_s"] = benchmark::Counter(
      simulated_s * static_cast<double>(state.iterations()), benchmark::Counter::kIsRate);
}
BENCHMARK(BM_World40Stones)->Arg(1)->Arg(0)->ArgName("auto_disable")->Unit(benchmark::kMillisecond);

// The same world on the paper-wall site's ground (1.5 cm roughness, 10 cm cells), with each
// terrain contact model: ODE's heightfield collider (ode_terrain = 1, the simulator's) against
// our height-function collider (0, the planner's). On flat ground ODE takes a one-plane shortcut,
// so only rough ground shows what the terrain contacts cost.
void BM_World40StonesOnRoughGround(benchmark::State& state) {
  const double simulated_s = 2.0;
  WorldSettings settings;
  settings.terrain_contact = state.range(0) != 0 ? TerrainContactModel::kOdeHeightfield
                                                 : TerrainContactModel::kHeightFunction;
  const auto ground = model::Heightfield::rough_plane(Eigen::Vector2d(0, 0),
                                                      Eigen::Vector2d(26, 26), 0.1, 0.015, 2.0, 7);
  for (auto _ : state) {
    state.PauseTiming();
    PhysicsWorld world(settings);
    populate(world, ground);
    state.ResumeTiming();
    world.advance(simulated_s);
    benchmark::DoNotOptimize(world.pose(BodyId{2}));
  }
  state.counters["sim_s_per_wall_s"] = benchmark::Counter(
      simulated_s * static_cast<double>(state.iterations()), benchmark::Counter::kIsRate);
}
BENCHMARK(BM_World40StonesOnRoughGround)
    ->Arg(0)
    ->Arg(1)
    ->ArgName("ode_terrain")
    ->Unit(benchmark::kMillisecond);

void BM_SettleValidation(benchmark::State& state) {
  // Eight placed stones in a course, the candidate released 2 cm above one of them.
  std::vector<PlacedStone> placed;
  for (std::size_t i = 0; i < 8; ++i) {
    const model::Stone& s = inventory()[i];
    const double x = -5.0 + 1.5 * static_cast<double>(i);
    placed.push_back({&s, test::at(x, 0.0, -s.mesh.bounds().min.z())});
  }
  // Settle the course first: the planner validates against as-built (settled) poses.
  {
    PhysicsWorld world;
    world.set_terrain(test::flat_terrain(8.0, 0.25));
    std::vector<BodyId> ids;
    for (std::size_t i = 0; i < placed.size(); ++i) {
      ids.push_back(world.add_convex(placed[i].stone->id, hulls()[i],
                                     placed[i].stone->mass_properties, placed[i].site_T_stone));
    }
    world.run_until_rest(RestCriteria{.max_time_s = 10.0});
    for (std::size_t i = 0; i < placed.size(); ++i) placed[i].site_T_stone = world.pose(ids[i]);
  }
  const SettleScene scene(test::flat_terrain(8.0, 0.25), placed);
  const model::Stone& candidate = inventory()[20];
  const ConvexHull& hull = hulls()[20];
  // On top of placed stone 3 (its top at its canonical max z).
  const double top = inventory()[3].mesh.bounds().max.z() - inventory()[3].mesh.bounds().min.z();
  const Vector3 base = placed[3].site_T_stone.translation();
  const Transform pose =
      test::at(base.x(), base.y(), base.z() + top - candidate.mesh.bounds().min.z() + 0.005);
  SettleParameters params;
  params.drop_height_m = 0.02;
  SettleResult last;
  for (auto _ : state) {
    last = scene.validate(candidate, hull, pose, params);
    benchmark::DoNotOptimize(last);
  }
  state.counters["simulated_s"] = last.simulated_s;
  state.counters["dynamic_neighbours"] = static_cast<double>(last.dynamic_neighbours);
  state.SetLabel(to_string(last.status));
}
BENCHMARK(BM_SettleValidation)->Unit(benchmark::kMillisecond);

void BM_ConvexHullOfGeneratedStone(benchmark::State& state) {
  const model::Stone& s = inventory()[0];
  const int level = static_cast<int>(state.range(0));
  ConvexHull hull;
  for (auto _ : state) {
    hull = compute_simplified_hull(s.mesh.vertices, level);
    benchmark::DoNotOptimize(hull);
  }
  state.counters["hull_vertices"] = static_cast<double>(hull.vertices.size());
  state.counters["hull_faces"] = static_cast<double>(hull.faces.size());
}
BENCHMARK(BM_ConvexHullOfGeneratedStone)
    ->DenseRange(0, 3)
    ->ArgName("level")
    ->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace drystone::physics
