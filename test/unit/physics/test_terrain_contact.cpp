// The terrain collider (physics/src/terrain_contact.hpp) on hand-built heightfields: what a
// box's corners, a spike under a face, a slope and the grid's edges give.
#include "physics_test_helpers.hpp"
#include "terrain_contact.hpp"

#include <gtest/gtest.h>

namespace drystone::physics::detail {
namespace {

// (2n + 1)^2 samples, `cell` apart, centred on the origin, heights from `height(x, y)`.
template <typename Height>
model::Heightfield grid(int n, double cell, Height height) {
  const std::size_t side = std::size_t(2 * n + 1);
  std::vector<double> heights(side * side);
  for (std::size_t j = 0; j < side; ++j)
    for (std::size_t i = 0; i < side; ++i)
      heights[j * side + i] = height(cell * (double(i) - n), cell * (double(j) - n));
  return model::Heightfield(Eigen::Vector2d(-cell * n, -cell * n), cell, side, side,
                            std::move(heights));
}

TEST(TerrainContact, ABoxSunkIntoFlatGroundTouchesAtItsCornersAndTheSamplesUnderIt) {
  const auto flat = grid(10, 0.1, [](double, double) { return 0.0; });
  const ConvexHull box = make_box_hull(Vector3(0.23, 0.17, 0.1));
  TerrainContactScratch scratch;
  std::vector<TerrainContact> points;
  // 3 mm into the ground: its four lower corners are under the surface, and the 5 x 3 samples
  // within its footprint (x in -0.22..0.24, y in -0.15..0.19) are inside its bottom face.
  terrain_contacts(box, test::at(0.01, 0.02, 0.1 - 0.003), flat, -1.0, scratch, points);
  ASSERT_EQ(points.size(), 4u + 15u);
  std::size_t corners = 0;
  for (const auto& p : points) {
    EXPECT_NEAR(p.depth, 0.003, 1e-12);
    EXPECT_NEAR(p.normal.z(), 1.0, 1e-12);
    if (std::abs(p.position.z() + 0.003) < 1e-12) {
      ++corners;
      EXPECT_NEAR(std::abs(p.position.x() - 0.01), 0.23, 1e-12);
      EXPECT_NEAR(std::abs(p.position.y() - 0.02), 0.17, 1e-12);
    }
  }
  EXPECT_EQ(corners, 4u);
  // Lifted 1 mm clear: nothing.
  terrain_contacts(box, test::at(0.01, 0.02, 0.1 + 0.001), flat, -1.0, scratch, points);
  EXPECT_TRUE(points.empty());
}

TEST(TerrainContact, ASpikeUnderAFaceIsFoundAtTheSampleWithTheFacesNormal) {
  // One sample at (0, 0) raised 5 cm; the box's corners are all above the ground around it.
  const auto spike = grid(10, 0.1, [](double x, double y) {
    return (std::abs(x) < 1e-9 && std::abs(y) < 1e-9) ? 0.05 : 0.0;
  });
  const ConvexHull box = make_box_hull(Vector3(0.3, 0.3, 0.1));
  TerrainContactScratch scratch;
  std::vector<TerrainContact> points;
  terrain_contacts(box, test::at(0.0, 0.0, 0.1 + 0.04), spike, -1.0, scratch, points);
  ASSERT_EQ(points.size(), 1u);
  EXPECT_NEAR(points[0].position.z(), 0.05, 1e-12);
  EXPECT_NEAR(points[0].depth, 0.01, 1e-12);  // the bottom face is at 4 cm
  EXPECT_NEAR(points[0].normal.z(), 1.0, 1e-12);
}

TEST(TerrainContact, OnASlopeTheNormalIsTheSlopesAndTheDepthIsAlongIt) {
  const double slope = 0.2;  // dz/dx
  const auto ramp = grid(10, 0.1, [&](double x, double) { return slope * x; });
  const ConvexHull box = make_box_hull(Vector3(0.05, 0.05, 0.05));
  TerrainContactScratch scratch;
  std::vector<TerrainContact> points;
  // The lower corners at x = +-0.05: 1 cm under the surface at x = +0.05, above it at -0.05.
  terrain_contacts(box, test::at(0.0, 0.0, 0.05 + slope * 0.05 - 0.01), ramp, -1.0, scratch,
                   points);
  ASSERT_EQ(points.size(), 2u);  // the two corners at x = +0.05
  const Vector3 n = Vector3(-slope, 0.0, 1.0).normalized();
  for (const auto& p : points) {
    EXPECT_NEAR(p.position.x(), 0.05, 1e-12);
    EXPECT_NEAR(p.normal.dot(n), 1.0, 1e-9);
    EXPECT_NEAR(p.depth, 0.01 * n.z(), 1e-9);
  }
}

TEST(TerrainContact, ThereIsNoGroundOffTheGridOrBelowItsFloor) {
  const auto flat = grid(5, 0.1, [](double, double) { return 0.0; });  // x, y in [-0.5, 0.5]
  const ConvexHull box = make_box_hull(Vector3(0.1, 0.1, 0.1));
  TerrainContactScratch scratch;
  std::vector<TerrainContact> points;
  terrain_contacts(box, test::at(0.8, 0.0, 0.05), flat, -1.0, scratch, points);
  EXPECT_TRUE(points.empty()) << "off the grid";
  terrain_contacts(box, test::at(0.0, 0.0, -1.5), flat, -1.0, scratch, points);
  EXPECT_TRUE(points.empty()) << "below the floor";
  // Half over the edge at x = 0.5, 2 mm deep: the two lower corners over the grid (x = 0.4) and
  // the one sample strictly inside the footprint (0.5, 0) touch; the corners at x = 0.6 do not.
  terrain_contacts(box, test::at(0.5, 0.0, 0.1 - 0.002), flat, -1.0, scratch, points);
  EXPECT_EQ(points.size(), 3u);
  for (const auto& p : points) {
    EXPECT_LE(p.position.x(), 0.5 + 1e-12);
    EXPECT_NEAR(p.depth, 0.002, 1e-12);
  }
}

}  // namespace
}  // namespace drystone::physics::detail
