#pragma once
// Shared helpers of the perception tests: scene paths, maps from simulated slews, ground-truth
// scoring of detections and poses.
#include "drystone/model/geometry.hpp"
#include "drystone/perception/detection.hpp"
#include "drystone/perception/scene_map.hpp"
#include "drystone/perception/testing/scenes.hpp"
#include "drystone/perception/testing/surface_distance.hpp"

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <random>

namespace drystone::perception::test {

inline std::filesystem::path paper_wall() {
  return std::filesystem::path(DRYSTONE_SOURCE_DIR) / "config/sites/paper-wall.yaml";
}

inline testing::LidarPattern pattern_for(const testing::Scene& scene) {
  testing::LidarPattern p;
  p.range_noise_m = scene.site.sensors.lidar_range_noise_m;
  return p;
}

inline testing::PoseNoise noise_for(const testing::Scene& scene, double drift_scale = 1.0) {
  testing::PoseNoise n;
  n.position_sigma_m = scene.site.sensors.pose_noise_position_m;
  n.yaw_sigma_rad = scene.site.sensors.pose_noise_yaw_rad;
  // A slowly drifting bias on top (what the graph SLAM of the paper corrects).
  n.drift_position_m_per_scan = 0.002 * drift_scale;
  n.drift_yaw_rad_per_scan = 0.02 * M_PI / 180.0 * drift_scale;
  return n;
}

struct MapRun {
  SceneMap map;
  std::size_t registered{0}, rejected{0}, inserted{0};
};

inline MapRun build_map(const testing::Scene& scene, double slew_from, double slew_to, int steps,
                        const testing::PoseNoise& noise, std::uint64_t seed, MapParams params = {}) {
  MapRun run{SceneMap(params)};
  const auto scans = testing::slew_scans(scene, testing::CabinRig::heap_like(), pattern_for(scene), slew_from, slew_to,
                                         steps, noise, seed);
  for (const auto& s : scans) {
    const auto u = run.map.insert(s.points_site, s.origin_site);
    run.registered += u.status == MapStatus::kRegistered;
    run.rejected += u.status == MapStatus::kRegistrationRejected;
    run.inserted += u.inserted();
    if (std::getenv("DRYSTONE_DEBUG_MAP")) {
      const model::Transform err = (u.correction * s.prior_site_T_base) * s.true_site_T_base.inverse();
      std::printf("%s | residual pose error %.4f m %.3f deg\n", u.message.c_str(), err.translation().norm(),
                  Eigen::AngleAxisd(err.linear()).angle() * 180 / M_PI);
    }
  }
  return run;
}

/// Detection scoring against ground truth: each point is labelled with the stone whose true
/// surface it lies on (within 5 cm), else -1 (ground/ghost).
struct DetectionScore {
  int stones{0}, detected_once{0}, missed{0}, splits{0}, merges{0}, ghosts{0}, associated_correctly{0};
};

inline DetectionScore score_detections(const testing::Scene& scene, const DetectionResult& result) {
  std::vector<std::unique_ptr<testing::SurfaceDistance>> surfaces;
  for (std::size_t i = 0; i < scene.stones.size(); ++i)
    surfaces.push_back(std::make_unique<testing::SurfaceDistance>(scene.stones[i].mesh.transformed(scene.poses[i])));
  DetectionScore s;
  s.stones = int(scene.stones.size());
  std::vector<int> hits(scene.stones.size(), 0);
  for (const auto& d : result.detections) {
    std::vector<int> votes(scene.stones.size() + 1, 0);
    for (const auto& q : d.points) {
      int label = -1;
      for (std::size_t i = 0; i < scene.stones.size(); ++i) {
        if ((q.as_vector() - scene.poses[i].translation()).norm() > scene.stones[i].extents().maxCoeff() + 0.1) continue;
        if (surfaces[i]->distance(q.as_vector()) < 0.05) label = int(i);
      }
      ++votes[label + 1];
    }
    const int total = int(d.points.size());
    if (std::getenv("DRYSTONE_DEBUG_SCORE")) {
      std::printf("votes:");
      for (int v : votes) std::printf(" %d", v);
      std::printf(" (of %d)\n", total);
    }
    const auto best = std::max_element(votes.begin() + 1, votes.end());
    if (best == votes.end() || *best < total / 2) {
      ++s.ghosts;
      continue;
    }
    const int label = int(best - votes.begin()) - 1;
    int others = 0;
    for (std::size_t i = 1; i < votes.size(); ++i)
      if (int(i) - 1 != label) others += votes[i] * (i == 0 ? 0 : 1);
    if (others > total / 10) ++s.merges;
    ++hits[label];
    if (d.stone_id && *d.stone_id == scene.stones[label].id) ++s.associated_correctly;
  }
  for (int h : hits) {
    if (h == 0) ++s.missed;
    if (h == 1) ++s.detected_once;
    if (h > 1) s.splits += h - 1;
  }
  return s;
}

inline std::vector<InventoryPrior> noisy_priors(const testing::Scene& scene, double sigma_m, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> n(0.0, sigma_m);
  std::vector<InventoryPrior> out;
  for (std::size_t i = 0; i < scene.stones.size(); ++i) {
    InventoryPrior p{scene.stones[i].id, scene.poses[i], scene.stones[i].extents()};
    p.site_T_stone.translation() += model::Vector3(n(rng), n(rng), 0.0);
    out.push_back(p);
  }
  return out;
}

/// A prior perturbed by a translation of uniform length in [0, max_t] and a rotation of uniform
/// angle in [0, max_r] about a random axis (applied in the stone's frame).
inline model::Transform perturb(const model::Transform& truth, double max_t, double max_r, std::mt19937_64& rng) {
  std::normal_distribution<double> n(0.0, 1.0);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  const model::Vector3 dir = model::Vector3(n(rng), n(rng), n(rng)).normalized();
  const model::Vector3 axis = model::Vector3(n(rng), n(rng), n(rng)).normalized();
  model::Transform p = truth;
  p.translation() += max_t * u(rng) * dir;
  p.linear() = truth.linear() * Eigen::AngleAxisd(max_r * u(rng), axis).toRotationMatrix();
  return p;
}

inline bool pose_ok(const model::Transform& estimate, const model::Transform& truth, double max_t = 0.02,
                    double max_r = 2.0 * M_PI / 180.0) {
  return (estimate.translation() - truth.translation()).norm() <= max_t &&
         model::rotation_angle_between(estimate, truth) <= max_r;
}

}  // namespace drystone::perception::test
