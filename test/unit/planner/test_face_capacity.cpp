// The face-capacity bound (face_capacity.hpp) on shapes with known answers: box faces, a
// sphere's cap, through stones, and the height a few boxes can cover on a straight wall.
#include "drystone/planner/face_capacity.hpp"

#include "mesh_test_helpers.hpp"
#include "metrics_test_helpers.hpp"

#include "drystone/model/errors.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <string>
#include <vector>

namespace drystone::planner {
namespace {

using model::Vector3;

constexpr double kSlab = 0.14;  // covered_within 0.10 + max_protrusion 0.04, the defaults

model::Stone sphere_stone(double radius) {
  model::TriangleMesh mesh = testing::subdivide(model::box_mesh(Vector3(1, 1, 1)), 5);
  for (Vector3& v : mesh.vertices) v = radius * v.normalized();
  model::Stone stone;
  stone.id = "sphere";
  stone.mesh = std::move(mesh);
  stone.mass_properties.volume = 4.0 / 3.0 * M_PI * radius * radius * radius;
  return stone;
}

TEST(FacePatch, ABoxFaceIsItsAreaAndTheExtentIsAlongTheDirection) {
  const model::TriangleMesh box = model::box_mesh(Vector3(0.5, 0.4, 0.3));  // 1.0 x 0.8 x 0.6
  const FacePatch top = face_patch(box, Vector3::UnitZ(), kSlab, 0.01);
  EXPECT_NEAR(top.area_m2, 1.0 * 0.8, 0.02);
  EXPECT_NEAR(top.extent_m, 0.6, 1e-9);
  const FacePatch end = face_patch(box, -Vector3::UnitX(), kSlab, 0.01);
  EXPECT_NEAR(end.area_m2, 0.8 * 0.6, 0.02);
  EXPECT_NEAR(end.extent_m, 1.0, 1e-9);
}

TEST(FacePatch, ASphereGivesTheCapWithinTheSlab) {
  // Points within s of the pole of a sphere of radius R project to a disc of radius^2 =
  // 2 R s - s^2: for R = 0.5, s = 0.14, 0.378 m^2, in any direction.
  const model::Stone sphere = sphere_stone(0.5);
  const double expected = M_PI * (2.0 * 0.5 * kSlab - kSlab * kSlab);
  for (const Vector3& d : {Vector3(0, 0, 1), Vector3(1, 2, -3), Vector3(-1, 0, 0)}) {
    const FacePatch patch = face_patch(sphere.mesh, d, kSlab, 0.01);
    EXPECT_NEAR(patch.area_m2, expected, 0.04 * expected) << d.transpose();
    EXPECT_NEAR(patch.extent_m, 1.0, 0.01);
  }
}

TEST(StoneCapacity, ABoxAsLongAsTheWallIsWideIsBestAsAThroughStone) {
  // 1.0 x 0.8 x 0.6 in a 1.0 m wall: lying on its big face it covers 0.8 m^2 of one face (a
  // little more tilted, when a strip of a side comes within the slab too); set across the wall
  // it covers its 0.8 x 0.6 ends on both faces, 0.96 m^2.
  const model::Stone box = test::box_stone("box", {1.0, 0.8, 0.6});
  const StoneCapacity c = stone_capacity(box, 1.0, 1.0, FaceCapacitySettings{});
  EXPECT_GT(c.single.area_m2, 0.8 - 0.02);
  EXPECT_LT(c.single.area_m2, 0.86);
  EXPECT_TRUE(c.through());
  EXPECT_NEAR(c.through_near.area_m2, 0.48, 0.04);
  EXPECT_NEAR(c.through_far_m2, 0.48, 0.04);
  // Tilted a little (up to 2 max_protrusion_m longer than the wall is wide) the slabs grow and
  // strips of the sides count too.
  EXPECT_GE(c.through_near.extent_m, 1.0 - 1e-6);
  EXPECT_LE(c.through_near.extent_m, 1.08 + 1e-6);
  EXPECT_GT(c.bound_m2(), 0.96 - 0.03);
  EXPECT_LT(c.bound_m2(), 1.06);
}

TEST(StoneCapacity, OnlyPosesThatFitTheWallCount) {
  // A 1.0 x 0.8 x 0.5 slab in a 0.5 m wall fits only lying flat, and then it is a through
  // stone with both big faces on the target faces.
  const model::Stone slab = test::box_stone("slab", {1.0, 0.8, 0.5});
  const StoneCapacity c = stone_capacity(slab, 0.5, 0.5, FaceCapacitySettings{});
  EXPECT_NEAR(c.single.area_m2, 0.8, 0.03);
  EXPECT_NEAR(std::abs(c.single.direction.z()), 1.0, 0.02);
  EXPECT_NEAR(c.bound_m2(), 1.6, 0.06);
  // In a 0.3 m wall it fits nowhere: a bound of 0, not a pose that breaks the faces.
  const StoneCapacity none = stone_capacity(slab, 0.3, 0.3, FaceCapacitySettings{});
  EXPECT_DOUBLE_EQ(none.bound_m2(), 0.0);
  EXPECT_FALSE(none.through());
}

struct StraightSite {
  model::Heightfield terrain = test::flat_terrain();
  model::WallSpec spec = test::straight_wall(5.0, 1.0, 1.5);
  model::TargetWall target = model::build_target_wall(spec, terrain);
};

TEST(WallFaceArea, AStraightWallHasItsFaceAreaWidthAndVolumeByBand) {
  const StraightSite site;
  const WallFaceArea w = wall_face_area(site.target, site.terrain, FaceCapacitySettings{});
  ASSERT_GE(w.band_area_m2.size(), 6u);
  for (std::size_t j = 0; j < 6; ++j) {
    EXPECT_NEAR(w.band_area_m2[j], 2.0 * 5.0 * 0.25, 0.03) << "band " << j;
    EXPECT_NEAR(w.band_volume_m3[j], 5.0 * 1.0 * 0.25, 0.02) << "band " << j;
    EXPECT_NEAR(w.band_width_min_m[j], 1.0, 1e-6);
    EXPECT_NEAR(w.band_width_max_m[j], 1.0, 1e-6);
  }
}

TEST(InventoryCapacity, TheHeightBoundIsWhereTheStonesBoundsStopCoveringSeventyPercent) {
  // 1 x 1 x 0.5 m boxes: 1 m^2 each at best (lying flat on one face, or across the 1 m wall
  // with 1 x 0.5 m on each face). A 25 cm band of both faces is 2.5 m^2, 70 % of it 1.75 m^2:
  // five boxes can cover 2 bands (3.5 m^2) but not 3 (5.25); six can cover 3.
  const StraightSite site;
  FaceCapacitySettings settings;
  settings.directions = 60;
  settings.top_m = site.spec.height_m;
  for (const auto& [count, height] : {std::pair{5, 0.5}, std::pair{6, 0.75}}) {
    std::vector<model::Stone> stones;
    for (int i = 0; i < count; ++i)
      stones.push_back(test::box_stone("b" + std::to_string(i), {1.0, 1.0, 0.5}));
    std::size_t calls = 0;
    const InventoryCapacity c = inventory_capacity(stones, site.target, site.terrain, settings,
                                                   [&](std::size_t, std::size_t) { ++calls; });
    EXPECT_EQ(c.heights.size(), 6u);  // band tops 0.25 .. 1.5 m, the target's height
    EXPECT_NEAR(c.heights[0].bound_m2, double(count), 0.05 * count);
    EXPECT_DOUBLE_EQ(c.height_bound_m(), height) << count << " boxes";
    EXPECT_NEAR(c.volume_m3, 0.5 * count, 1e-9);
    // 0.5 m^3 a box against 1.25 m^3 of wall a band, 60 % solid.
    EXPECT_DOUBLE_EQ(c.height_at_void(0.4), count == 5 ? 0.75 : 1.0);
    // One width range: each stone's single-face and through searches once.
    EXPECT_EQ(calls, 2 * std::size_t(count));
  }
}

TEST(FaceCapacitySettings, BadValuesAreRefusedNamingTheField) {
  const auto refused = [](FaceCapacitySettings s, const std::string& field) {
    try {
      s.validate();
      ADD_FAILURE() << field << " accepted";
    } catch (const InputError& e) {
      EXPECT_NE(std::string(e.what()).find(field), std::string::npos) << e.what();
    }
  };
  FaceCapacitySettings s;
  s.grid_m = 0.0;
  refused(s, "grid_m");
  s = {};
  s.directions = 2;
  refused(s, "directions");
  s = {};
  s.refine_min_deg = 10.0;
  refused(s, "refine_min_deg");
  s = {};
  s.band_min_coverage = 1.5;
  refused(s, "band_min_coverage");
  s = {};
  s.top_m = 0.0;
  refused(s, "top_m");
}

}  // namespace
}  // namespace drystone::planner
