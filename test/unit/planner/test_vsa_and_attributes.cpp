#include "drystone/planner/stone_attributes.hpp"

#include "drystone/model/stone_generator.hpp"
#include "planner_test_helpers.hpp"

#include <gtest/gtest.h>

#include <map>

namespace drystone::planner {
namespace {

using model::Vector3;

TEST(Vsa, RecoversTheSixFacesOfABox) {
  const auto mesh = testing::subdivide(testing::centred_box(1.0, 0.7, 0.5), 2);
  const auto result = variational_shape_approximation(mesh);
  ASSERT_EQ(result.regions.size(), 6u);
  for (const auto& region : result.regions) {
    EXPECT_NEAR(region.normal.cwiseAbs().maxCoeff(), 1.0, 1e-9);  // axis-aligned
    EXPECT_LT(region.max_deviation_rad, 1e-6);
  }
}

TEST(Vsa, RecoversTheFiveFacesOfATriangularPrism) {
  // Prism: triangle (0,0) (1,0) (0.3,0.8) extruded 1.5 m along z.
  model::TriangleMesh prism;
  const Eigen::Vector2d t[3] = {{0, 0}, {1, 0}, {0.3, 0.8}};
  for (int k = 0; k < 2; ++k)
    for (const auto& p : t) prism.vertices.push_back(Vector3(p.x(), p.y(), 1.5 * k));
  prism.faces = {{0, 2, 1}, {3, 4, 5}, {0, 1, 4}, {0, 4, 3}, {1, 2, 5}, {1, 5, 4}, {2, 0, 3}, {2, 3, 5}};
  const auto result = variational_shape_approximation(testing::subdivide(prism, 2));
  EXPECT_EQ(result.regions.size(), 5u);
}

TEST(StoneAttributes, BoxEdgesHaveMidpointsDirectionsAndNormals) {
  const auto stone = model::make_stone("box", testing::subdivide(testing::centred_box(1.0, 0.7, 0.5), 2));
  const auto attributes = compute_stone_attributes(stone);
  // 6 faces, each adjacent to 4 others; 12 edges at 90 degrees.
  ASSERT_EQ(attributes.faces.regions.size(), 6u);
  for (const auto& adjacent : attributes.face_adjacency) EXPECT_EQ(adjacent.size(), 4u);
  ASSERT_EQ(attributes.edges.size(), 12u);
  const Vector3 half = stone.extents() / 2;
  for (const auto& edge : attributes.edges) {
    EXPECT_NEAR(edge.dihedral_rad, M_PI / 2, 1e-6);
    EXPECT_NEAR(std::abs(edge.direction.dot(edge.normal_a)), 0.0, 1e-9);
    EXPECT_NEAR(std::abs(edge.direction.dot(edge.normal_b)), 0.0, 1e-9);
    // The midpoint lies on the box edge: on two faces, at the middle of the third axis.
    int on_faces = 0;
    for (int k = 0; k < 3; ++k) on_faces += std::abs(std::abs(edge.midpoint[k]) - half[k]) < 1e-9 ? 1 : 0;
    EXPECT_EQ(on_faces, 2);
    EXPECT_LT(std::abs(edge.midpoint.dot(edge.direction)), 0.05 * stone.extents().maxCoeff());
  }
  // Every edge gets a non-zero FPFH signature; equal box edges look alike.
  for (const auto& d : attributes.edge_descriptors) {
    double sum = 0;
    for (float v : d) sum += v;
    EXPECT_GT(sum, 1.0);
  }
  EXPECT_FALSE(attributes.samples.empty());
  EXPECT_EQ(attributes.samples.size(), attributes.sample_normals.size());
  EXPECT_FALSE(attributes.hull.empty());
}

TEST(StoneAttributes, GeneratedBoulderHasEdgesAndIsDeterministic) {
  model::StoneGeneratorSettings settings;
  settings.count = 1;
  const auto stones = model::generate_stones(settings);
  const auto a = compute_stone_attributes(stones[0]);
  const auto b = compute_stone_attributes(stones[0]);
  EXPECT_GE(a.faces.regions.size(), 6u);
  EXPECT_LE(a.faces.regions.size(), 25u);
  EXPECT_GE(a.edges.size(), 6u);
  ASSERT_EQ(a.edges.size(), b.edges.size());
  for (std::size_t i = 0; i < a.edges.size(); ++i) EXPECT_EQ(a.edges[i].midpoint, b.edges[i].midpoint);
}

}  // namespace
}  // namespace drystone::planner
