#include "physics_test_helpers.hpp"

#include "drystone/physics/convex_hull.hpp"
#include "drystone/physics/world.hpp"

#include <gtest/gtest.h>

#include <cstring>
#include <thread>

namespace drystone::physics {
namespace {

using test::at;
using test::box_stone;
using test::flat_terrain;
using test::lowest_z;

TEST(ConvexHull, BoxWithInteriorPointsHasSixQuadFaces) {
  std::vector<Vector3> points = test::box_mesh(Vector3(0.5, 0.4, 0.3)).vertices;
  points.emplace_back(0.1, 0.0, 0.0);
  points.emplace_back(-0.2, 0.1, 0.05);
  const ConvexHull hull = compute_convex_hull(points);
  EXPECT_EQ(hull.vertices.size(), 8u);
  ASSERT_EQ(hull.faces.size(), 6u);
  for (const HullFace& f : hull.faces) {
    EXPECT_EQ(f.vertices.size(), 4u);
    // Counter-clockwise about the outward normal; every vertex on the plane.
    const Vector3 n = (hull.vertices[f.vertices[1]] - hull.vertices[f.vertices[0]])
                          .cross(hull.vertices[f.vertices[2]] - hull.vertices[f.vertices[1]]);
    EXPECT_GT(n.normalized().dot(f.normal), 0.999);
    for (auto i : f.vertices) EXPECT_NEAR(f.normal.dot(hull.vertices[i]), f.offset, 1e-12);
  }
}

TEST(ConvexHull, CoplanarPointsAreRejected) {
  const std::vector<Vector3> flat = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {1, 1, 0}, {0.5, 0.5, 0}};
  EXPECT_THROW(compute_convex_hull(flat), std::invalid_argument);
  const std::vector<Vector3> few = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}};
  EXPECT_THROW(compute_convex_hull(few), std::invalid_argument);
}

TEST(PhysicsWorld, ReportsDoublePrecisionOde) {
  EXPECT_NE(ode_configuration().find("ODE_double_precision"), std::string::npos);
}

TEST(PhysicsWorld, BoxLyingOnFaceStaysPut) {
  PhysicsWorld world;
  world.set_terrain(flat_terrain());
  const model::Stone box = box_stone("box", Vector3(1.0, 0.8, 0.6));
  const Transform start = at(0.3, -0.2, 0.3);
  const BodyId id = world.add_stone(box, start);
  world.advance(3.0);
  const Transform end = world.pose(id);
  EXPECT_LT((end.translation() - start.translation()).norm(), 0.01);
  EXPECT_LT(model::rotation_angle_between(end, start), 0.01);
  // It rests on the ground: the terrain pushes with about its weight.
  double normal_force = 0.0;
  for (const ContactPair& p : world.contact_pairs(id)) normal_force += p.normal_force_N;
  if (!world.is_sleeping(id)) {
    EXPECT_NEAR(normal_force, box.mass() * 9.81, 0.1 * box.mass() * 9.81);
  }
}

TEST(PhysicsWorld, BoxBalancedOnAnEdgeFalls) {
  PhysicsWorld world;
  world.set_terrain(flat_terrain());
  const model::Stone box = box_stone("box", Vector3(0.8, 0.8, 0.8));
  // Resting on one edge, tilted 5 deg past balance: the centre of mass is not over the edge.
  Transform start = at(0.0, 0.0, 0.0, 0.0, 0.25 * M_PI + 5.0 * M_PI / 180.0);
  start.translation().z() = -lowest_z(box.mesh, start) + 0.001;
  const BodyId id = world.add_stone(box, start);
  world.advance(3.0);
  const Transform end = world.pose(id);
  EXPECT_GT((end.translation() - start.translation()).norm(), 0.05);
  EXPECT_GT(model::rotation_angle_between(end, start), 0.5);  // toppled onto a face
  EXPECT_NEAR(end.translation().z(), 0.4, 0.01);
}

TEST(PhysicsWorld, TallSlabTippedSlightlyFalls) {
  PhysicsWorld world;
  world.set_terrain(flat_terrain());
  const model::Stone slab = box_stone("slab", Vector3(0.3, 1.0, 1.5));
  // Balance is lost at atan(0.15 / 0.75) = 11.3 deg; tip it 2.7 deg beyond.
  Transform start = at(0.0, 0.0, 0.0, 0.0, 14.0 * M_PI / 180.0);
  start.translation().z() = -lowest_z(slab.mesh, start) + 0.001;
  const BodyId id = world.add_stone(slab, start);
  world.advance(4.0);
  const Transform end = world.pose(id);
  EXPECT_GT((end.translation() - start.translation()).norm(), 0.3);
  EXPECT_NEAR(end.translation().z(), 0.15, 0.02);  // lying on its broad face
}

TEST(PhysicsWorld, TwoBoxesStackStably) {
  PhysicsWorld world;
  world.set_terrain(flat_terrain());
  const model::Stone lower = box_stone("lower", Vector3(1.2, 0.9, 0.5));
  const model::Stone upper = box_stone("upper", Vector3(0.8, 0.6, 0.4));
  const BodyId a = world.add_stone(lower, at(0.0, 0.0, 0.25));
  const Transform upper_start = at(0.05, 0.02, 0.5 + 0.2 + 0.001, 0.0, 0.0, 0.3);
  const BodyId b = world.add_stone(upper, upper_start);
  RestCriteria rest;
  rest.max_time_s = 3.0;
  const RestResult r = world.run_until_rest(rest);
  EXPECT_TRUE(r.at_rest);
  world.advance(3.0);
  const Transform end = world.pose(b);
  EXPECT_NEAR(end.translation().z(), 0.7, 0.005);
  EXPECT_LT((end.translation() - upper_start.translation()).head<2>().norm(), 0.01);
  EXPECT_LT(model::rotation_angle_between(end, upper_start), 0.01);
  EXPECT_LT((world.pose(a).translation() - Vector3(0, 0, 0.25)).norm(), 0.005);
}

TEST(PhysicsWorld, StoneDroppedFromFiveCentimetresSettlesWithinThreeSeconds) {
  PhysicsWorld world;
  world.set_terrain(flat_terrain());
  const model::Stone box = box_stone("box", Vector3(0.9, 0.7, 0.5));
  const BodyId id = world.add_stone(box, at(0.0, 0.0, 0.25 + 0.05, 0.02, -0.03, 0.4));
  RestCriteria rest;
  rest.max_time_s = 3.0;
  const RestResult r = world.run_until_rest(rest);
  ASSERT_TRUE(r.at_rest);
  EXPECT_LT(r.rest_time_s, 3.0);
  EXPECT_NEAR(world.pose(id).translation().z(), 0.25, 0.01);
}

TEST(PhysicsWorld, TerrainHeightfieldIsOrientedLikeTheSite) {
  // A 0.5 m plateau where x > 0 and y > 0 only.
  const std::size_t n = 21;
  const double cell = 0.5;
  std::vector<double> heights(n * n, 0.0);
  for (std::size_t j = 0; j < n; ++j) {
    for (std::size_t i = 0; i < n; ++i) {
      if (i > n / 2 && j > n / 2) heights[j * n + i] = 0.5;
    }
  }
  PhysicsWorld world;
  world.set_terrain(model::Heightfield(Eigen::Vector2d(-5, -5), cell, n, n, heights));
  const model::Stone box = box_stone("b", Vector3(0.4, 0.4, 0.4));
  const BodyId on_plateau = world.add_stone(box, at(2.5, 2.5, 1.0));
  const BodyId west = world.add_stone(box, at(-2.5, 2.5, 1.0));
  const BodyId south = world.add_stone(box, at(2.5, -2.5, 1.0));
  world.advance(2.0);
  EXPECT_NEAR(world.pose(on_plateau).translation().z(), 0.7, 0.01);
  EXPECT_NEAR(world.pose(west).translation().z(), 0.2, 0.01);
  EXPECT_NEAR(world.pose(south).translation().z(), 0.2, 0.01);
}

// A small scene with tipping, stacking and sliding, for determinism checks.
std::vector<Transform> run_scene(int steps) {
  PhysicsWorld world;
  world.set_terrain(flat_terrain());
  const model::Stone a = box_stone("a", Vector3(1.0, 0.8, 0.5));
  const model::Stone b = box_stone("b", Vector3(0.7, 0.5, 0.5));
  std::vector<BodyId> ids;
  ids.push_back(world.add_stone(a, at(0.0, 0.0, 0.26)));
  ids.push_back(world.add_stone(b, at(0.3, 0.1, 0.9, 0.3, 0.2, 0.1)));
  ids.push_back(world.add_stone(b, at(-1.5, 0.0, 0.6, 0.0, 0.9, 0.0)));
  for (int i = 0; i < steps; ++i) world.step();
  std::vector<Transform> poses;
  for (BodyId id : ids) poses.push_back(world.pose(id));
  return poses;
}

bool bit_identical(const std::vector<Transform>& x, const std::vector<Transform>& y) {
  if (x.size() != y.size()) return false;
  for (std::size_t i = 0; i < x.size(); ++i) {
    if (std::memcmp(x[i].matrix().data(), y[i].matrix().data(), sizeof(double) * 16) != 0) {
      return false;
    }
  }
  return true;
}

TEST(PhysicsWorld, SameInputsGiveBitIdenticalPoses) {
  const auto first = run_scene(750);
  const auto second = run_scene(750);
  EXPECT_TRUE(bit_identical(first, second));
  // The scene really moved (a trivial scene would pass trivially).
  EXPECT_GT((first[1].translation() - Vector3(0.3, 0.1, 0.9)).norm(), 0.1);
}

TEST(PhysicsWorld, WorldsOnTwoThreadsMatchSequentialRuns) {
  const auto reference = run_scene(750);
  std::vector<Transform> t1;
  std::vector<Transform> t2;
  std::thread a([&] { t1 = run_scene(750); });
  std::thread b([&] { t2 = run_scene(750); });
  a.join();
  b.join();
  EXPECT_TRUE(bit_identical(reference, t1));
  EXPECT_TRUE(bit_identical(reference, t2));
}

TEST(PhysicsWorld, TwoKinematicJawsGripLiftAndRelease) {
  PhysicsWorld world;
  world.set_terrain(flat_terrain());
  const model::Stone box = box_stone("box", Vector3(0.6, 0.6, 0.6));  // 583 kg
  const BodyId stone = world.add_stone(box, at(0.0, 0.0, 0.3));
  const Vector3 jaw_half(0.05, 0.3, 0.25);
  const double z_jaw = 0.35;
  double gap = 0.40;  // jaw inner face distance from the stone centre
  const BodyId left = world.add_kinematic_box("jaw_left", jaw_half, at(-gap - 0.05, 0, z_jaw));
  const BodyId right = world.add_kinematic_box("jaw_right", jaw_half, at(gap + 0.05, 0, z_jaw));
  const double h = world.settings().time_step_s;
  double z = z_jaw;
  auto drive = [&] {
    world.drive_kinematic(left, at(-gap - 0.05, 0, z));
    world.drive_kinematic(right, at(gap + 0.05, 0, z));
    world.step();
  };
  // Close at 0.2 m/s until both jaws squeeze the 0.6 m stone by 2 mm each.
  while (gap > 0.298) {
    gap = std::max(0.298, gap - 0.2 * h);
    drive();
  }
  for (int i = 0; i < 50; ++i) drive();
  double left_force = 0.0;
  double right_force = 0.0;
  for (const ContactPair& p : world.contact_pairs(stone)) {
    if (p.other == left) left_force = p.normal_force_N;
    if (p.other == right) right_force = p.normal_force_N;
  }
  // Friction must carry the weight: 2 * mu * N > m g.
  EXPECT_GT(2.0 * world.settings().friction_kinematic * std::min(left_force, right_force),
            box.mass() * 9.81);
  // Lift 0.4 m at 0.2 m/s.
  for (int i = 0; i < static_cast<int>(2.0 / h); ++i) {
    z += 0.2 * h;
    drive();
  }
  EXPECT_GT(world.pose(stone).translation().z(), 0.3 + 0.35);
  // Open: the stone falls back and settles on the ground.
  for (int i = 0; i < static_cast<int>(0.5 / h); ++i) {
    gap += 0.2 * h;
    drive();
  }
  RestCriteria rest;
  rest.bodies = {stone};
  EXPECT_TRUE(world.run_until_rest(rest).at_rest);
  EXPECT_NEAR(world.pose(stone).translation().z(), 0.3, 0.02);
}

TEST(PhysicsWorld, BadInputThrowsNamingTheStone) {
  PhysicsWorld world;
  model::Stone bad = box_stone("weightless", Vector3(0.5, 0.5, 0.5));
  bad.mass_properties.mass = 0.0;
  try {
    world.add_stone(bad, Transform::Identity());
    FAIL() << "expected std::invalid_argument";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("weightless"), std::string::npos);
  }
  EXPECT_THROW(world.pose(BodyId{999}), std::invalid_argument);
  // A static stone needs no mass.
  EXPECT_NO_THROW(world.add_stone(bad, Transform::Identity(), Motion::kStatic));
}

TEST(PhysicsWorld, RemovedBodyIsGone) {
  PhysicsWorld world;
  world.set_terrain(flat_terrain());
  const BodyId id = world.add_stone(box_stone("b", Vector3(0.5, 0.5, 0.5)), at(0, 0, 0.249));
  world.step();
  EXPECT_FALSE(world.contacts().empty());
  world.remove_body(id);
  EXPECT_FALSE(world.contains(id));
  EXPECT_TRUE(world.contacts().empty());
  world.step();
  EXPECT_EQ(world.body_count(), 1u);  // terrain
}

TEST(PhysicsWorld, ABoxOnRoughGroundRestsOnItsHighPointsWithoutSinkingIn) {
  // The paper-wall site's ground (1.5 cm roughness, 2 m wavelength, 10 cm cells). Settled, no
  // terrain sample under a box is more than 2 mm inside it, and the box touches: its lowest
  // corner is within 2 cm of the ground. (ODE's heightfield collider let the faces sink up to
  // 1.5 cm into the bumps; TerrainContactModel::kOdeHeightfield still does.)
  const auto terrain = model::Heightfield::rough_plane(Eigen::Vector2d(0, 0),
                                                       Eigen::Vector2d(26, 26), 0.1, 0.015, 2.0, 7);
  const Vector3 half(0.3, 0.25, 0.2);
  const model::Stone box = box_stone("b", 2.0 * half);
  for (int k = 0; k < 10; ++k) {
    PhysicsWorld world;
    world.set_terrain(terrain);
    const BodyId id =
        world.add_stone(box, at(-4.0 + 0.83 * k, 3.0 - 0.61 * k, 0.3, 0.0, 0.0, 0.3 * k));
    RestCriteria rest;
    rest.max_time_s = 3.0;
    ASSERT_TRUE(world.run_until_rest(rest).at_rest) << "drop " << k;
    const Transform site_T_box = world.pose(id);
    const Transform box_T_site = site_T_box.inverse();
    double deepest = 0.0;  // of a terrain sample inside the box, m
    for (std::size_t j = 0; j < terrain.rows(); ++j)
      for (std::size_t i = 0; i < terrain.columns(); ++i) {
        const Vector3 sample(terrain.origin().x() + terrain.cell_size() * double(i),
                             terrain.origin().y() + terrain.cell_size() * double(j),
                             terrain.height(i, j));
        const Vector3 q = box_T_site * sample;
        if (std::abs(q.x()) < half.x() && std::abs(q.y()) < half.y())
          deepest = std::max(deepest, q.z() + half.z());
      }
    double lowest_gap = 1e9;  // of a lower corner above the ground, m
    for (int c = 0; c < 4; ++c) {
      const Vector3 v = site_T_box * Vector3((c & 1) ? half.x() : -half.x(),
                                             (c & 2) ? half.y() : -half.y(), -half.z());
      lowest_gap = std::min(lowest_gap, v.z() - terrain.height_at(v.x(), v.y()));
    }
    EXPECT_LT(deepest, 0.002) << "drop " << k;
    EXPECT_LT(lowest_gap, 0.02) << "drop " << k;
    EXPECT_GT(lowest_gap, -0.002) << "drop " << k;
  }
}

}  // namespace
}  // namespace drystone::physics
