// Wall metrics on hand-built walls with known answers: box stones filling (or not) the space
// between two target faces, and the whole-wall stability check.
#include "drystone/planner/wall_metrics.hpp"

#include "metrics_test_helpers.hpp"

#include "drystone/model/errors.hpp"

#include <gtest/gtest.h>

#include <cmath>

namespace drystone::planner {
namespace {

using model::Vector3;
using test::at;
using test::Wall;

constexpr double kLength = 5.0;  // m, wall length of every test wall
constexpr double kWidth = 1.0;   // m, distance between the faces

struct Site {
  model::Heightfield terrain = test::flat_terrain();
  model::WallSpec spec = test::straight_wall(kLength, kWidth, 1.5);
  model::TargetWall target = model::build_target_wall(spec, terrain);
};

TEST(FaceSampling, StraightFaceIsAFiveCentimetreGrid) {
  const Site site;
  // Faces run from z = -0.3 to 1.5: rows at (k + 1/2) 5 cm, k = -6..29, 100 samples per row.
  for (int f = 0; f < 2; ++f) {
    const auto samples = sample_target_face(site.target.faces[f], 0.05);
    ASSERT_EQ(samples.size(), 36u * 100u);
    const double y = f == 0 ? 0.5 : -0.5;  // faces[0] is the left (+y) face
    for (const auto& s : samples) {
      EXPECT_NEAR(s.point.y(), y, 1e-9);
      EXPECT_TRUE(s.inward.isApprox(Vector3(0, -y / 0.5, 0), 1e-9));
    }
  }
}

TEST(FaceSampling, CurvedMeshFaceIsSampledAlongItsSections) {
  // A quarter cylinder of radius 3 m, 1 m high, outward normals away from the axis: a mesh
  // target face that is not a parametric wall.
  model::TriangleMesh face;
  const int segments = 60, levels = 3;
  for (int l = 0; l < levels; ++l)
    for (int i = 0; i <= segments; ++i) {
      const double a = 0.5 * M_PI * i / segments;
      face.vertices.emplace_back(3.0 * std::cos(a), 3.0 * std::sin(a), 0.5 * l);
    }
  for (int l = 0; l + 1 < levels; ++l)
    for (int i = 0; i < segments; ++i) {
      const int a = l * (segments + 1) + i, b = a + 1, c = a + segments + 1, d = c + 1;
      face.faces.push_back({a, b, d});
      face.faces.push_back({a, d, c});
    }
  ASSERT_GT(face.face_normal(0).dot(Vector3(1, 0, 0)), 0.0);  // outward
  const auto samples = sample_target_face(face, 0.05);
  const double arc = 0.5 * M_PI * 3.0;
  EXPECT_NEAR(static_cast<double>(samples.size()), 20.0 * std::floor(arc / 0.05), 20.0);
  for (const auto& s : samples) {
    const Vector3 to_axis = -Vector3(s.point.x(), s.point.y(), 0.0).normalized();
    EXPECT_GT(s.inward.dot(to_axis), 0.999);
  }
}

TEST(MeasureWall, FilledWallIsOneMetreHighFullyCoveredWithoutVoids) {
  const Site site;
  Wall wall;  // two courses of 1 x 1 x 0.5 m boxes exactly between the faces
  wall.course(kLength, {1.0, 1.0, 0.5}, 0.0);
  wall.course(kLength, {1.0, 1.0, 0.5}, 0.5);
  const WallMetrics m = measure_wall(site.spec, site.target, site.terrain, wall.placed);
  EXPECT_NEAR(m.wall_height_m, 1.0, 0.05);
  EXPECT_DOUBLE_EQ(m.face_coverage, 1.0);
  EXPECT_LT(m.face_deviation_m.max, 1e-4);
  EXPECT_LT(m.void_fraction, 0.005);
  EXPECT_EQ(m.samples_below_height, 2u * 20u * 100u);  // rows 0.025 .. 0.975 m on both faces
  EXPECT_EQ(m.deviation_samples, m.samples_below_height);
  EXPECT_EQ(m.clamped_samples, 0u);
  EXPECT_EQ(m.parity_failures, 0u);
  // Every covered sample is put to the stone its ray hit: 0.5 m x 1 m of face each.
  ASSERT_EQ(m.covered_samples_by_stone.size(), wall.placed.size());
  ASSERT_EQ(m.stone_ids.size(), wall.placed.size());
  std::size_t by_stone = 0;
  for (std::size_t i = 0; i < wall.placed.size(); ++i) {
    EXPECT_EQ(m.stone_ids[i], wall.placed[i].stone->id);
    EXPECT_EQ(m.covered_samples_by_stone[i], 2u * 10u * 20u) << m.stone_ids[i];
    by_stone += m.covered_samples_by_stone[i];
  }
  EXPECT_EQ(by_stone, m.covered_samples);
  // The volume between the faces below 1 m: 5 m x 1 m x 1 m.
  EXPECT_NEAR(m.wall_volume_m3, 5.0, 0.05);
  // Bands above the top are empty on both faces, the ones below full.
  ASSERT_GE(m.bands.size(), 5u);
  EXPECT_EQ(m.bands[3].covered[0], m.bands[3].samples[0]);
  EXPECT_EQ(m.bands[4].covered[1], 0u);
}

TEST(MeasureWall, ProtrudingBoxesGiveAPositiveDeviation) {
  const Site site;
  Wall wide;  // 1.1 m boxes: 5 cm proud of both faces
  wide.course(kLength, {1.0, 1.1, 0.5}, 0.0);
  wide.course(kLength, {1.0, 1.1, 0.5}, 0.5);
  const WallMetrics m = measure_wall(site.spec, site.target, site.terrain, wide.placed);
  EXPECT_NEAR(m.wall_height_m, 1.0, 0.05);
  EXPECT_NEAR(m.face_deviation_m.p50, 0.05, 1e-4);
  EXPECT_NEAR(m.face_deviation_m.max, 0.05, 1e-4);
  EXPECT_NEAR(m.signed_deviation_m.p50, 0.05, 1e-4);  // protruding = positive
  EXPECT_DOUBLE_EQ(m.face_coverage, 1.0);             // within 10 cm still counts as covered

  Wall narrow;  // 0.9 m boxes: 5 cm behind both faces
  narrow.course(kLength, {1.0, 0.9, 0.5}, 0.0);
  narrow.course(kLength, {1.0, 0.9, 0.5}, 0.5);
  const WallMetrics n = measure_wall(site.spec, site.target, site.terrain, narrow.placed);
  EXPECT_NEAR(n.face_deviation_m.p50, 0.05, 1e-4);
  EXPECT_NEAR(n.signed_deviation_m.p50, -0.05, 1e-4);
  EXPECT_NEAR(n.signed_deviation_min_m, -0.05, 1e-4);
  // Voids: the 5 cm strips behind each face.
  EXPECT_NEAR(n.void_fraction, 0.1, 0.01);
}

TEST(MeasureWall, OneProudStoneSetsTheMaximumNotTheMedian) {
  const Site site;
  Wall wall;
  wall.course(kLength, {1.0, 1.0, 0.5}, 0.0);
  wall.course(kLength, {1.0, 1.0, 0.5}, 0.5);
  wall.placed[2].site_T_stone.translation().y() += 0.05;  // middle bottom stone out on face 0
  const WallMetrics m = measure_wall(site.spec, site.target, site.terrain, wall.placed);
  EXPECT_NEAR(m.face_deviation_m.max, 0.05, 1e-4);
  EXPECT_LT(m.face_deviation_m.p50, 1e-4);
  EXPECT_NEAR(m.signed_deviation_m.max, 0.05, 1e-4);
  EXPECT_NEAR(m.signed_deviation_min_m, -0.05, 1e-4);  // and 5 cm back on face 1
}

TEST(MeasureWall, HeightStopsBelowAPoorlyCoveredBand) {
  const Site site;
  Wall wall;
  wall.course(kLength, {1.0, 1.0, 0.5}, 0.0);
  wall.add({1.0, 1.0, 0.25}, at(0.0, 0.0, 0.625));  // 0.5-0.75 m: one stone in five (20 %)
  wall.course(kLength, {1.0, 1.0, 0.5}, 0.75);      // full again above the gap
  const WallMetrics m = measure_wall(site.spec, site.target, site.terrain, wall.placed);
  EXPECT_NEAR(m.wall_height_m, 0.5, 1e-9);
  EXPECT_DOUBLE_EQ(m.face_coverage, 1.0);
  EXPECT_LT(m.void_fraction, 0.005);
}

TEST(MeasureWall, BandAtSeventyPercentStillCounts) {
  const Site site;
  Wall wall;
  wall.course(kLength, {1.0, 1.0, 0.5}, 0.0);
  // 0.5-0.75 m: 3.5 m of 5 m covered on both faces (70 %), the rest open.
  wall.add({3.5, 1.0, 0.25}, at(-0.75, 0.0, 0.625));
  const WallMetrics m = measure_wall(site.spec, site.target, site.terrain, wall.placed);
  EXPECT_NEAR(m.wall_height_m, 0.75, 1e-9);
  EXPECT_NEAR(m.face_coverage, (0.5 + 0.25 * 0.7) / 0.75, 1e-3);
}

TEST(MeasureWall, HollowWallIsHalfVoid) {
  const Site site;
  Wall wall;  // 25 cm thick skins along both faces, nothing in the middle half
  wall.course(kLength, {1.0, 0.25, 1.0}, 0.0, 0.375);
  wall.course(kLength, {1.0, 0.25, 1.0}, 0.0, -0.375);
  const WallMetrics m = measure_wall(site.spec, site.target, site.terrain, wall.placed);
  EXPECT_NEAR(m.wall_height_m, 1.0, 0.05);
  EXPECT_DOUBLE_EQ(m.face_coverage, 1.0);
  EXPECT_NEAR(m.void_fraction, 0.5, 0.01);
}

TEST(MeasureWall, RotatedWallOnRaisedTerrainMeasuresTheSame) {
  // Not axis-aligned and not at z = 0: lattice, sections and heights must all follow.
  const double yaw = 0.5;
  const double ground = 0.3;
  const auto n = std::size_t{49};
  const model::Heightfield terrain(Eigen::Vector2d(-6, -6), 0.25, n, n,
                                   std::vector<double>(n * n, ground));
  const model::WallSpec spec = test::straight_wall(kLength, kWidth, 1.5, yaw);
  const model::TargetWall target = model::build_target_wall(spec, terrain);
  Wall wall;
  const model::Transform site_T_wall = at(0.0, 0.0, ground, yaw);
  wall.course(kLength, {1.0, 1.0, 0.5}, 0.0, 0.0, site_T_wall);
  wall.course(kLength, {1.0, 1.0, 0.5}, 0.5, 0.0, site_T_wall);
  const WallMetrics m = measure_wall(spec, target, terrain, wall.placed);
  EXPECT_NEAR(m.wall_height_m, 1.0, 0.05);
  EXPECT_GT(m.face_coverage, 0.999);
  EXPECT_LT(m.face_deviation_m.p95, 1e-4);
  EXPECT_LT(m.void_fraction, 0.01);
  EXPECT_NEAR(m.wall_volume_m3, 5.0, 0.1);
  EXPECT_EQ(m.parity_failures, 0u);
}

TEST(MeasureWall, DipInTheTerrainDoesNotLiftTheHeightOverTheTarget) {
  // 5 cm dip under the wall's first metre: the face samples there stand up to 1.525 m above the
  // ground, but the wall is complete at its target height of 1.5 m.
  const std::size_t n = 49;
  std::vector<double> heights(n * n, 0.0);
  for (std::size_t j = 0; j < n; ++j)
    for (std::size_t i = 0; i < n; ++i) {
      const double x = -6.0 + 0.25 * static_cast<double>(i);
      if (x >= -2.75 && x <= -1.5) heights[j * n + i] = -0.05;
    }
  const model::Heightfield terrain(Eigen::Vector2d(-6, -6), 0.25, n, n, heights);
  const model::WallSpec spec = test::straight_wall(kLength, kWidth, 1.5);
  const model::TargetWall target = model::build_target_wall(spec, terrain);
  Wall wall;
  for (int c = 0; c < 3; ++c) wall.course(kLength, {1.0, 1.0, 0.5}, 0.5 * c);
  const WallMetrics m = measure_wall(spec, target, terrain, wall.placed);
  EXPECT_DOUBLE_EQ(m.wall_height_m, 1.5);
  EXPECT_DOUBLE_EQ(m.top_cap_m, 1.5);
  EXPECT_GT(m.face_coverage, 0.98);  // the uncovered sliver is the dip under the first stones
}

TEST(MeasureWall, EmptyWallHasNoHeightAndIsAllVoid) {
  const Site site;
  const WallMetrics m = measure_wall(site.spec, site.target, site.terrain, {});
  EXPECT_EQ(m.wall_height_m, 0.0);
  EXPECT_EQ(m.face_coverage, 0.0);
  EXPECT_EQ(m.void_fraction, 1.0);
  EXPECT_EQ(m.samples_below_height, 0u);
  EXPECT_EQ(m.face_samples, 2u * 30u * 100u);  // above the terrain: rows 0.025 .. 1.475 m
}

TEST(MeasureWall, StoneFarProudCountsAsClampedProtrusion) {
  const Site site;
  Wall wall;
  wall.course(kLength, {1.0, 1.0, 0.5}, 0.0);
  wall.add({1.0, 1.0, 0.5}, at(0.0, 0.4, 0.75));  // 40 cm out of face 0: rays start inside it
  const WallMetrics m = measure_wall(site.spec, site.target, site.terrain, wall.placed);
  EXPECT_GT(m.clamped_samples, 0u);
  EXPECT_NEAR(m.wall_height_m, 0.5, 1e-9);
}

TEST(MeasureWall, BadInputIsRejected) {
  const Site site;
  model::TargetWall one_face = site.target;
  one_face.faces[1] = {};
  EXPECT_THROW(measure_wall(site.spec, one_face, site.terrain, {}), InputError);
  MetricsSettings settings;
  settings.void_grid_m = 0.0;
  EXPECT_THROW(measure_wall(site.spec, site.target, site.terrain, {}, settings), InputError);
  EXPECT_THROW(sample_target_face(site.target.faces[0], -1.0), InputError);
}

TEST(Percentile, InterpolatesBetweenOrderStatistics) {
  const std::vector<double> v{4.0, 1.0, 3.0, 2.0};
  EXPECT_DOUBLE_EQ(percentile(v, 0.5), 2.5);
  EXPECT_DOUBLE_EQ(percentile(v, 0.95), 3.85);
  EXPECT_DOUBLE_EQ(percentile(v, 0.0), 1.0);
  EXPECT_DOUBLE_EQ(percentile(v, 1.0), 4.0);
  EXPECT_DOUBLE_EQ(percentile(std::vector<double>{}, 0.5), 0.0);
}

TEST(CheckStability, StackOfBoxesStandsStill) {
  const auto terrain = test::flat_terrain();
  Wall wall;
  wall.add({1.0, 1.0, 0.5}, at(0.0, 0.0, 0.25));
  wall.add({1.0, 1.0, 0.5}, at(0.0, 0.0, 0.75));
  wall.add({0.8, 0.8, 0.4}, at(0.05, 0.0, 1.2));
  const StabilityResult r = check_stability(terrain, wall.placed);
  EXPECT_TRUE(r.stable);
  EXPECT_LT(r.max_settle_displacement_m, 0.02);
  EXPECT_NEAR(r.simulated_s, 5.0, 1e-6);
  ASSERT_EQ(r.stones.size(), 3u);
  ASSERT_EQ(r.settled.size(), 3u);
  EXPECT_EQ(r.settled[2].stone, wall.placed[2].stone);
  EXPECT_NEAR(r.settled[2].site_T_stone.translation().z(), 1.2, 0.02);
}

TEST(CheckStability, BoxOnItsEdgeFallsOver) {
  const auto terrain = test::flat_terrain();
  Wall wall;
  // A 1 x 0.5 x 0.5 m box rolled 35 deg: resting on one long edge, centre of mass beside it.
  const double roll = 35.0 * M_PI / 180.0;
  const double centre_z = 0.25 * (std::cos(roll) + std::sin(roll));
  wall.add({1.0, 0.5, 0.5}, at(0.0, 0.0, centre_z, 0.0, roll));
  wall.add({1.0, 1.0, 0.5}, at(0.0, 2.0, 0.25));  // a stable neighbour
  const StabilityResult r = check_stability(terrain, wall.placed);
  EXPECT_FALSE(r.stable);
  EXPECT_GT(r.max_settle_displacement_m, 0.05);
  EXPECT_EQ(r.most_moved_id, "s0");
  EXPECT_LT(r.stones[1].translation_m, 0.01);
  EXPECT_NEAR(r.settled[0].site_T_stone.translation().z(), 0.25, 0.02);  // lying on a face
  EXPECT_GT(r.stones[0].rotation_rad, 0.3);
}

TEST(CheckStability, TheLateWindowShowsABoxStillTippingThatCreptUnderTheThreshold) {
  const auto terrain = test::flat_terrain();
  Wall wall;
  // A 1 x 0.5 x 0.5 m box rolled 46 deg onto a long edge: its centre of mass just beyond the
  // edge, so it starts to tip slowly.
  const double roll = 46.0 * M_PI / 180.0;
  wall.add({1.0, 0.5, 0.5}, at(0.0, 0.0, 0.25 * (std::cos(roll) + std::sin(roll)), 0.0, roll));
  wall.add({1.0, 1.0, 0.5}, at(0.0, 2.0, 0.25));  // a box lying on a face
  const StabilityResult r = check_stability(terrain, wall.placed, 0.4, 0.02, {}, false, 0.2);
  EXPECT_TRUE(r.stable) << r.max_settle_displacement_m;  // crept under the threshold ...
  EXPECT_GT(r.stones[0].late_translation_m, 0.008);      // ... but moves faster and faster
  EXPECT_GT(r.stones[0].late_translation_m, 0.5 * r.stones[0].translation_m);
  EXPECT_LT(r.stones[1].late_translation_m, 0.001);
  EXPECT_NEAR(r.simulated_s, 0.4, 1e-6);
  // Without the window nothing is measured.
  EXPECT_EQ(check_stability(terrain, wall.placed, 0.4).stones[0].late_translation_m, 0.0);
}

TEST(CheckStability, IsDeterministic) {
  const auto terrain = test::flat_terrain();
  Wall wall;
  wall.add({1.0, 0.5, 0.5}, at(0.0, 0.0, 0.25 * (std::cos(0.6) + std::sin(0.6)), 0.0, 0.6));
  const StabilityResult a = check_stability(terrain, wall.placed, 2.0);
  const StabilityResult b = check_stability(terrain, wall.placed, 2.0);
  EXPECT_EQ(a.max_settle_displacement_m, b.max_settle_displacement_m);
  EXPECT_TRUE(a.settled[0].site_T_stone.isApprox(b.settled[0].site_T_stone, 0.0));
}

TEST(CheckStability, NothingPlacedIsStable) {
  const StabilityResult r = check_stability(test::flat_terrain(), {});
  EXPECT_TRUE(r.stable);
  EXPECT_EQ(r.max_settle_displacement_m, 0.0);
  EXPECT_TRUE(r.most_moved_id.empty());
}

}  // namespace
}  // namespace drystone::planner
