// The "Done when" measurements on the simulated paper-wall site with ground truth
// (label long). Each test prints its figures; assertions are the targets.
#include "drystone/model/stone_generator.hpp"
#include "drystone/perception/reconstruction.hpp"
#include "drystone/perception/refinement.hpp"
#include "perception_test_support.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <iostream>

namespace drystone::perception {
namespace {

using namespace drystone::perception::test;

constexpr int kSlewSteps = 36;  // 10 deg per scan over a full cabin revolution

TEST(Measurements, SceneMapErrorAfterAFullSlewWithPoseNoise) {
  const auto scene = testing::staging_scene(paper_wall(), 1, 40);
  const testing::SurfaceDistance truth(scene.ground_truth_mesh());
  const double sigma = scene.site.sensors.lidar_range_noise_m;
  MapParams without;
  without.register_scans = false;
  auto registered = build_map(scene, 0.0, 2.0 * M_PI, kSlewSteps, noise_for(scene), 7);
  auto accumulated = build_map(scene, 0.0, 2.0 * M_PI, kSlewSteps, noise_for(scene), 7, without);
  const double e_reg = truth.mean_distance(registered.map.cloud());
  const double e_acc = truth.mean_distance(accumulated.map.cloud());
  std::printf(
      "MEASURE map: full slew %d scans, range noise %.3f m, pose noise %.3f m / %.2f deg + drift\n",
      kSlewSteps, sigma, scene.site.sensors.pose_noise_position_m,
      scene.site.sensors.pose_noise_yaw_rad * 180 / M_PI);
  std::printf(
      "MEASURE map: registered %zu/%d, rejected %zu; mean point-to-surface error %.4f m (%.2f x "
      "noise); "
      "without registration %.4f m (%.2f x)\n",
      registered.registered, kSlewSteps, registered.rejected, e_reg, e_reg / sigma, e_acc,
      e_acc / sigma);
  EXPECT_LE(e_reg, 1.5 * sigma);
}

TEST(Measurements, DetectionOnThePaperWallSiteFiveSeeds) {
  int perfect = 0;
  for (std::uint64_t seed = 1; seed <= 5; ++seed) {
    const auto scene = testing::staging_scene(paper_wall(), seed, 40);
    const auto run = build_map(scene, 0.0, 2.0 * M_PI, kSlewSteps, noise_for(scene), seed);
    const auto result = detect_stones(run.map.cloud(), noisy_priors(scene, 0.1, seed));
    ASSERT_EQ(result.status, DetectionStatus::kOk) << result.message;
    const auto s = score_detections(scene, result);
    std::printf(
        "MEASURE detection seed %llu: %d stones, %d detected once, %d missed, %d splits, %d "
        "merges, %d ghosts, "
        "%d associated correctly (%zu detections)\n",
        (unsigned long long)seed, s.stones, s.detected_once, s.missed, s.splits, s.merges, s.ghosts,
        s.associated_correctly, result.detections.size());
    perfect += s.detected_once == 40 && s.missed + s.splits + s.merges + s.ghosts == 0;
    EXPECT_EQ(s.detected_once, 40);
    EXPECT_EQ(s.missed + s.splits + s.merges + s.ghosts, 0);
  }
  std::printf("MEASURE detection: %d of 5 seeds perfect\n", perfect);
}

TEST(Measurements, ReconstructionOfTwentyGeneratedStones) {
  model::StoneGeneratorSettings settings;
  settings.count = 20;
  settings.seed = 2024;
  const auto stones = model::generate_stones(settings);
  int ok = 0, retried = 0, filled = 0;
  double worst_distance = 0.0, worst_volume = 0.0;
  for (const auto& truth : stones) {
    const auto held = testing::hold_stone(truth);
    const auto scans =
        testing::spin_scans(held, testing::CabinRig::heap_like(), testing::LidarPattern{}, {}, 11);
    const auto r = reconstruct_held_stone(scans, held.grapple_geometry(), truth.id);
    double distance = 1e9, volume_error = 1e9;
    const bool closed = r.status == ReconstructionStatus::kOk && r.stone &&
                        model::analyze_mesh(r.stone->mesh).is_valid_solid();
    if (closed) {
      volume_error = std::abs(r.stone->mass_properties.volume / truth.mass_properties.volume - 1.0);
      distance = testing::mean_surface_distance(
          r.mesh_grapple, truth.mesh.transformed(held.grapple_T_stone), 20000);
    }
    std::printf(
        "MEASURE reconstruction %s %.0f kg: %s, closed %d, mean surface distance %.4f m, volume "
        "error %.2f%%, "
        "%zu points, trimmed %.1f%%, Poisson depth %d, %zu small holes filled (largest loop %zu "
        "edges)\n",
        truth.id.c_str(), truth.mass(), to_string(r.status), int(closed), distance,
        100 * volume_error, r.points_grapple.size(), 100 * r.trimmed_vertex_fraction,
        r.poisson_depth_used, r.holes_filled, r.largest_hole_edges);
    retried += r.poisson_depth_used != ReconstructionParams{}.poisson_depth;
    filled += r.holes_filled > 0;
    if (!closed) std::printf("  %s\n", r.message.c_str());
    ok += closed && distance <= 0.02 && volume_error <= 0.05;
    worst_distance = std::max(worst_distance, distance);
    worst_volume = std::max(worst_volume, volume_error);
  }
  std::printf(
      "MEASURE reconstruction: %d of 20 within targets; worst distance %.4f m, worst volume error "
      "%.2f%%; "
      "%d needed small-hole filling, %d a Poisson retry at another depth\n",
      ok, worst_distance, 100 * worst_volume, filled, retried);
  EXPECT_EQ(ok, 20);
}

// Quantile of a sample (nearest rank), for the fitness distributions.
double quantile(std::vector<double> v, double q) {
  if (v.empty()) return std::nan("");
  std::sort(v.begin(), v.end());
  return v[std::min(v.size() - 1, std::size_t(q * double(v.size() - 1) + 0.5))];
}

struct Tally {
  int trials{0}, ok{0}, ambiguous{0}, not_found{0};
  double worst_t{0}, worst_r{0};
  std::vector<double> fitness_right, fitness_wrong;  ///< by whether ICP ended at the true pose
  void add(const RefinementResult& r, const model::Transform& truth) {
    ++trials;
    (pose_ok(r.pose, truth) ? fitness_right : fitness_wrong).push_back(r.fitness);
    ok += r.ok() && pose_ok(r.pose, truth);
    ambiguous += r.status == RefinementStatus::kAmbiguous;
    not_found += r.status == RefinementStatus::kNotFound;
    worst_t = std::max(worst_t, (r.pose.translation() - truth.translation()).norm());
    worst_r = std::max(worst_r, model::rotation_angle_between(r.pose, truth) * 180 / M_PI);
  }
  void print(const char* what) const {
    std::printf(
        "MEASURE refinement %s: %d/%d within 2 cm / 2 deg (%.1f%%), %d ambiguous, %d not found, "
        "worst %.3f m / %.1f deg\n",
        what, ok, trials, 100.0 * ok / std::max(1, trials), ambiguous, not_found, worst_t, worst_r);
    std::printf(
        "MEASURE fitness %s: at the true pose n=%zu min %.3f p05 %.3f median %.3f; elsewhere n=%zu "
        "max %.3f "
        "median %.3f\n",
        what, fitness_right.size(), quantile(fitness_right, 0.0), quantile(fitness_right, 0.05),
        quantile(fitness_right, 0.5), fitness_wrong.size(), quantile(fitness_wrong, 1.0),
        quantile(fitness_wrong, 0.5));
  }
};

TEST(Measurements, RefinementOnTerrainAndInsideAPartlyBuiltWall) {
  std::vector<double> wrong_fitness;  // the wrong stone at a stone's place (see below)
  std::mt19937_64 rng(99);
  Tally terrain, wall, flipped;
  const double max_t = 0.2, max_r = 20.0 * M_PI / 180.0;
  const auto cube = cube_rotations();
  std::uniform_int_distribution<std::size_t> pick_cube(1, cube.size() - 1);  // not the identity
  {
    const auto scene = testing::staging_scene(paper_wall(), 1, 40);
    const auto run = build_map(scene, 0.0, 2.0 * M_PI, kSlewSteps, noise_for(scene), 1);
    const auto map = run.map.cloud();
    for (int t = 0; t < 100; ++t) {
      const std::size_t i = t % scene.stones.size();
      const auto prior = perturb(scene.poses[i], max_t, max_r, rng);
      terrain.add(refine_in_map(scene.stones[i], prior, map, {}, OrientationPrior::kKnown),
                  scene.poses[i]);
    }
    for (int t = 0; t < 30; ++t) {
      const std::size_t i = t % scene.stones.size();
      model::Transform wrong = scene.poses[i];
      wrong.linear() = scene.poses[i].linear() * cube[pick_cube(rng)].transpose();
      const auto prior = perturb(wrong, max_t, max_r, rng);
      flipped.add(refine_in_map(scene.stones[i], prior, map, {}, OrientationPrior::kUnknown),
                  scene.poses[i]);
    }
    // The wrong stone at a stone's place (what min_fitness must reject): stone i's mesh refined
    // from a perturbed prior at stone j's pose, known and unknown orientation. Own RNG, so the
    // trials above keep their sequence.
    std::mt19937_64 rng_wrong(7);
    int wrong_accepted = 0;
    for (int t = 0; t < 40; ++t) {
      const std::size_t j = t % scene.stones.size(), i = (j + 1 + t / 2) % scene.stones.size();
      const auto prior = perturb(scene.poses[j], max_t, max_r, rng_wrong);
      const auto r = refine_in_map(scene.stones[i], prior, map, {},
                                   t % 2 ? OrientationPrior::kUnknown : OrientationPrior::kKnown);
      wrong_fitness.push_back(r.fitness);
      wrong_accepted += r.ok();
    }
    std::printf(
        "MEASURE fitness wrong stone: n=%zu min %.3f median %.3f p95 %.3f max %.3f; accepted (not "
        "not_found) "
        "%d at min_fitness %.2f\n",
        wrong_fitness.size(), quantile(wrong_fitness, 0.0), quantile(wrong_fitness, 0.5),
        quantile(wrong_fitness, 0.95), quantile(wrong_fitness, 1.0), wrong_accepted,
        RefinementParams{}.min_fitness);
  }
  {
    // The wall seen from the machine while the cabin sweeps across it; every other stone of the
    // wall counts as already refined (its points are removed before ICP).
    const auto scene = testing::wall_scene(paper_wall(), 3);
    const auto run =
        build_map(scene, -70.0 * M_PI / 180.0, 70.0 * M_PI / 180.0, 15, noise_for(scene), 2);
    const auto map = run.map.cloud();
    std::printf("MEASURE wall: %zu stones in course 1, %zu in course 2\n",
                scene.first_course.size(), scene.second_course.size());
    for (int t = 0; t < 100; ++t) {
      const std::size_t i = t % scene.stones.size();
      std::vector<KnownStonePose> refined;
      for (std::size_t j = 0; j < scene.stones.size(); ++j)
        if (j != i) refined.push_back({&scene.stones[j], scene.poses[j]});
      const auto prior = perturb(scene.poses[i], max_t, max_r, rng);
      wall.add(refine_in_map(scene.stones[i], prior, map, refined, OrientationPrior::kKnown),
               scene.poses[i]);
    }
    for (int t = 0; t < 20; ++t) {
      const std::size_t i = t % scene.stones.size();
      std::vector<KnownStonePose> refined;
      for (std::size_t j = 0; j < scene.stones.size(); ++j)
        if (j != i) refined.push_back({&scene.stones[j], scene.poses[j]});
      model::Transform wrong = scene.poses[i];
      wrong.linear() = scene.poses[i].linear() * cube[pick_cube(rng)].transpose();
      const auto prior = perturb(wrong, max_t, max_r, rng);
      flipped.add(refine_in_map(scene.stones[i], prior, map, refined, OrientationPrior::kUnknown),
                  scene.poses[i]);
    }
  }
  terrain.print("on terrain");
  wall.print("in the wall");
  const int ok = terrain.ok + wall.ok, trials = terrain.trials + wall.trials;
  std::printf("MEASURE refinement total: %d/%d (%.1f%%)\n", ok, trials, 100.0 * ok / trials);
  flipped.print("multi-start, overturned");
  // How a min_fitness threshold splits them: true poses it would reject vs wrong stones it accepts.
  std::vector<double> right;
  for (const Tally* t : {&terrain, &wall, &flipped})
    right.insert(right.end(), t->fitness_right.begin(), t->fitness_right.end());
  for (const double threshold : {0.55, 0.65, 0.7, 0.75, 0.8, 0.85}) {
    const auto below =
        std::count_if(right.begin(), right.end(), [&](double f) { return f < threshold; });
    const auto above = std::count_if(wrong_fitness.begin(), wrong_fitness.end(),
                                     [&](double f) { return f >= threshold; });
    std::printf(
        "MEASURE min_fitness %.2f: rejects %ld of %zu true poses, accepts %ld of %zu wrong "
        "stones\n",
        threshold, long(below), right.size(), long(above), wrong_fitness.size());
  }
  EXPECT_GE(ok, int(0.95 * trials));
  EXPECT_GE(flipped.ok, int(std::ceil(0.9 * flipped.trials)));
}

}  // namespace
}  // namespace drystone::perception
