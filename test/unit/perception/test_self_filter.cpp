#include "drystone/perception/self_filter.hpp"
#include "drystone/perception/testing/scenes.hpp"

#include <gtest/gtest.h>

namespace drystone::perception {
namespace {

model::OrientedBox unit_box() {
  model::OrientedBox b;
  b.pose = model::make_transform({1.0, 2.0, 3.0}, 0.1, 0.2, 0.7);
  b.half_extents = {0.5, 0.25, 0.1};
  return b;
}

TEST(SelfFilter, BoxPolytopeContainsExactlyTheBox) {
  const auto box = unit_box();
  const auto poly = ConvexPolytope::from_box(box);
  ASSERT_EQ(poly.planes.size(), 6u);
  EXPECT_TRUE(poly.contains(box.pose * model::Vector3(0.49, 0.24, 0.09)));
  EXPECT_FALSE(poly.contains(box.pose * model::Vector3(0.51, 0.0, 0.0)));
  EXPECT_TRUE(poly.contains(box.pose * model::Vector3(0.54, 0.0, 0.0), 0.05));  // margin grows it
  EXPECT_FALSE(poly.contains(box.pose * model::Vector3(0.0, 0.0, 0.2), 0.05));
}

TEST(SelfFilter, ConvexMeshPolytopeMatchesBoxAndMergesCoplanarFaces) {
  const auto box = unit_box();
  const auto mesh = testing::box_mesh(box);
  const auto poly = ConvexPolytope::from_convex_mesh(mesh);
  EXPECT_EQ(poly.planes.size(), 6u);
  EXPECT_TRUE(poly.contains(box.pose * model::Vector3(0.3, -0.2, 0.05)));
  EXPECT_FALSE(poly.contains(box.pose * model::Vector3(0.3, -0.3, 0.05)));
}

TEST(SelfFilter, TransformedPolytopeFollowsThePose) {
  model::OrientedBox b;
  b.half_extents = {0.1, 0.1, 0.1};
  const auto moved = model::make_transform({5.0, 0.0, 0.0}, 0.0, 0.0, M_PI / 4);
  const auto poly = ConvexPolytope::from_box(b).transformed(moved);
  EXPECT_TRUE(poly.contains({5.0, 0.0, 0.0}));
  EXPECT_TRUE(poly.contains({5.13, 0.0, 0.0}));  // the diagonal reaches 0.141 at 45 deg
  EXPECT_FALSE(poly.contains({0.0, 0.0, 0.0}));
}

TEST(SelfFilter, RemovesPointsInsideAnyShapeAndCountsThem) {
  model::PointCloud cloud;
  for (int i = 0; i < 100; ++i) cloud.push_back(model::Vector3(0.02 * i, 0.0, 0.0));  // 0 .. 1.98 m
  model::OrientedBox b;
  b.pose = model::Transform(Eigen::Translation3d(0.5, 0.0, 0.0));
  b.half_extents = {0.105, 0.1, 0.1};
  const std::vector<ConvexPolytope> shapes{ConvexPolytope::from_box(b)};
  const auto removed = remove_points_inside(cloud, shapes, 0.0);
  EXPECT_EQ(removed, 11u);  // 0.40 .. 0.60
  EXPECT_EQ(cloud.size(), 89u);
  EXPECT_EQ(remove_points_inside(cloud, {}, 1.0), 0u);
}

}  // namespace
}  // namespace drystone::perception

namespace drystone::perception {
namespace {

TEST(SelfFilter, VertexHullOfABoxEqualsTheBox) {
  const auto box = unit_box();
  const auto mesh = testing::box_mesh(box);
  const auto poly = ConvexPolytope::from_vertices(mesh.vertices);
  EXPECT_EQ(poly.planes.size(), 6u);
  EXPECT_TRUE(poly.contains(box.pose * model::Vector3(0.45, 0.2, -0.05)));
  EXPECT_FALSE(poly.contains(box.pose * model::Vector3(0.45, 0.3, -0.05)));
}

TEST(SelfFilter, MachineModelGeometryRemovesPointsOnTheGrapple) {
  const auto machine = model::MachineModel::load(model::default_machine_urdf_path());
  model::JointVector q{};
  q[model::index(model::JointId::kDipper)] = 1.5;
  const auto site_T_base = model::make_transform({1.0, 2.0, 0.0}, 0.0, 0.0, 0.3);
  const auto shapes = machine_self_geometry(machine, q, 0.5, site_T_base, false);
  ASSERT_FALSE(shapes.empty());
  const model::Vector3 grapple = site_T_base * machine.base_T_grapple(q).translation();
  // The centre of every posed arm solid is removed.
  model::PointCloud cloud;
  std::size_t solids = 0;
  for (const auto& c : machine.posed_collisions(q, 0.5)) {
    if (c.link == model::MachineLink::kBase || c.link == model::MachineLink::kCabin) continue;
    model::Vector3 centre = model::Vector3::Zero();
    for (const auto& v : c.polytope.vertices) centre += v;
    cloud.push_back(model::Vector3(site_T_base * (centre / double(c.polytope.vertices.size()))));
    ++solids;
  }
  cloud.push_back(model::Vector3(grapple + model::Vector3(0.0, 0.0, 30.0)));  // far above: kept
  const auto removed = remove_points_inside(cloud, shapes, 0.05);
  EXPECT_EQ(removed, solids);
  EXPECT_EQ(cloud.size(), 1u);
}

}  // namespace
}  // namespace drystone::perception
