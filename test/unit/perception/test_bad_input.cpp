// Bad input never crashes: every entry point answers empty, NaN/Inf and too-small clouds, a stone
// out of view and unreadable files with a status (or InputError for files) and a message.
#include "drystone/model/errors.hpp"
#include "drystone/model/stone_generator.hpp"
#include "drystone/perception/cloud_io.hpp"
#include "drystone/perception/detection.hpp"
#include "drystone/perception/reconstruction.hpp"
#include "drystone/perception/refinement.hpp"
#include "drystone/perception/scene_map.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>

namespace drystone::perception {
namespace {

model::PointCloud nan_cloud(std::size_t n) {
  model::PointCloud c;
  const float nan = std::numeric_limits<float>::quiet_NaN(), inf = std::numeric_limits<float>::infinity();
  for (std::size_t i = 0; i < n; ++i) c.push_back(model::CloudPoint(i % 2 ? nan : inf, 0.f, float(i)));
  return c;
}

model::Stone small_stone() { return model::generate_stone("s", 400.0, 5, model::kGneissDensity_kg_m3, 3); }

TEST(BadInput, SceneMapReportsEmptyNanAndSparseScans) {
  SceneMap map;
  auto u = map.insert({}, model::Vector3::Zero());
  EXPECT_EQ(u.status, MapStatus::kEmptyScan);
  EXPECT_FALSE(u.message.empty());
  u = map.insert(nan_cloud(500), model::Vector3::Zero());
  EXPECT_EQ(u.status, MapStatus::kEmptyScan);
  EXPECT_EQ(u.dropped_non_finite, 500u);
  model::PointCloud few;
  for (int i = 0; i < 10; ++i) few.push_back(model::Vector3(5.0 + 0.1 * i, 0.0, 0.0));
  u = map.insert(few, model::Vector3::Zero());
  EXPECT_EQ(u.status, MapStatus::kTooFewPoints);
  EXPECT_TRUE(map.empty());
}

TEST(BadInput, DetectionReportsEmptyNanAndTooFewPoints) {
  const std::vector<InventoryPrior> inventory{{"a", model::Transform::Identity(), {1, 1, 1}}};
  auto r = detect_stones({}, inventory);
  EXPECT_EQ(r.status, DetectionStatus::kEmptyInput);
  ASSERT_EQ(r.unmatched_stones.size(), 1u);
  r = detect_stones(nan_cloud(1000), {});
  EXPECT_EQ(r.status, DetectionStatus::kEmptyInput);
  EXPECT_EQ(r.dropped_non_finite, 1000u);
  model::PointCloud few;
  for (int i = 0; i < 20; ++i) few.push_back(model::Vector3(0.1 * i, 0.0, 0.0));
  r = detect_stones(few, {});
  EXPECT_EQ(r.status, DetectionStatus::kTooFewPoints);
  EXPECT_FALSE(r.message.empty());
}

TEST(BadInput, DetectionWithoutAnyGroundSaysSo) {
  // A vertical wall of points only: no plane within the tilt limit.
  model::PointCloud wall;
  for (int i = 0; i < 60; ++i)
    for (int j = 0; j < 30; ++j) wall.push_back(model::Vector3(5.0, 0.05 * i, 0.05 * j));
  const auto r = detect_stones(wall, {});
  EXPECT_EQ(r.status, DetectionStatus::kNoGround);
  EXPECT_FALSE(r.message.empty());
}

TEST(BadInput, ReconstructionReportsEmptyAndTooFewPoints) {
  auto r = reconstruct_held_stone({}, {}, "x");
  EXPECT_EQ(r.status, ReconstructionStatus::kEmptyInput);
  EXPECT_FALSE(r.stone.has_value());
  std::vector<GrappleScan> scans(1);
  scans[0].points_site = nan_cloud(100);
  r = reconstruct_held_stone(scans, {}, "x");
  EXPECT_EQ(r.status, ReconstructionStatus::kEmptyInput);
  EXPECT_EQ(r.dropped_non_finite, 100u);
  model::PointCloud few;
  for (int i = 0; i < 50; ++i) few.push_back(model::Vector3(0.01 * i, 0.0, 0.0));
  r = reconstruct_from_cloud(few, {}, "x");
  EXPECT_EQ(r.status, ReconstructionStatus::kTooFewPoints);
  EXPECT_FALSE(r.message.empty());
}

TEST(BadInput, ReconstructionNeverReturnsAnOpenOrInvalidStone) {
  // A single flat patch seen from one side: whatever Poisson makes of it, a stone is only
  // returned when its mesh is a closed, oriented single solid.
  model::PointCloud patch;
  for (int i = 0; i < 60; ++i)
    for (int j = 0; j < 60; ++j) patch.push_back(model::Vector3(0.01 * i - 0.3, 0.01 * j - 0.3, 0.0));
  const auto r = reconstruct_from_cloud(patch, {}, "patch");
  if (r.status == ReconstructionStatus::kOk) {
    ASSERT_TRUE(r.stone.has_value());
    EXPECT_TRUE(model::analyze_mesh(r.stone->mesh).is_valid_solid());
  } else {
    EXPECT_FALSE(r.stone.has_value());
    EXPECT_FALSE(r.message.empty());
  }
}

TEST(BadInput, RefinementOfAStoneNotInViewIsNotFound) {
  const auto stone = small_stone();
  const auto prior = model::make_transform({3.0, 3.0, 0.3}, 0, 0, 0);
  auto r = refine_in_map(stone, prior, {}, {}, OrientationPrior::kKnown);
  EXPECT_EQ(r.status, RefinementStatus::kNotFound);
  EXPECT_FALSE(r.message.empty());
  EXPECT_TRUE(r.pose.isApprox(prior));
  r = refine_in_map(stone, prior, nan_cloud(1000), {}, OrientationPrior::kUnknown);
  EXPECT_EQ(r.status, RefinementStatus::kNotFound);
  // Points, but far away from the prior.
  model::PointCloud elsewhere;
  for (int i = 0; i < 500; ++i) elsewhere.push_back(model::Vector3(-5.0 + 0.01 * i, -5.0, 0.5));
  r = refine_in_cloud(stone, prior, elsewhere, OrientationPrior::kKnown);
  EXPECT_EQ(r.status, RefinementStatus::kNotFound);
}

TEST(BadInput, CloudFilesThatCannotBeReadThrowInputErrorNamingTheFile) {
  const auto dir = std::filesystem::temp_directory_path() / "drystone_perception_bad_input";
  std::filesystem::create_directories(dir);
  EXPECT_THROW(read_cloud(dir / "missing.pcd"), InputError);
  std::ofstream(dir / "cloud.xyz") << "1 2 3\n";
  try {
    read_cloud(dir / "cloud.xyz");
    FAIL();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("cloud.xyz"), std::string::npos);
  }
  std::ofstream(dir / "garbage.pcd") << "this is not a pcd file\n";
  EXPECT_THROW(read_cloud(dir / "garbage.pcd"), InputError);
  std::ofstream(dir / "garbage.ply") << "ply\nformat ascii 1.0\nelement vertex 3\nend_header\n1 2\n";
  EXPECT_THROW(read_cloud(dir / "garbage.ply"), InputError);
}

TEST(CloudIo, PcdAndPlyRoundTrip) {
  const auto dir = std::filesystem::temp_directory_path() / "drystone_perception_io";
  std::filesystem::create_directories(dir);
  model::PointCloud c;
  for (int i = 0; i < 100; ++i) c.push_back(model::Vector3(0.1 * i, -0.2 * i, 1.0));
  for (const char* name : {"c.pcd", "c.ply"}) {
    write_cloud(dir / name, c);
    const auto back = read_cloud(dir / name);
    ASSERT_EQ(back.size(), c.size()) << name;
    EXPECT_FLOAT_EQ(back[42].y, c[42].y) << name;
  }
}

}  // namespace
}  // namespace drystone::perception
