// perception::detect_unexplained_objects: of a scene with two stones on flat ground, the one the
// caller knows (at its pose) is explained and gone; the other is the one object left. A known
// pose 1.4 m off the truth explains nothing of it, and leaves two objects. The wall rescan uses
// this to make a stone it lost an obstacle of the motions.
#include <gtest/gtest.h>

#include "drystone/model/stone_generator.hpp"
#include "drystone/perception/detection.hpp"

namespace model = drystone::model;
namespace perception = drystone::perception;

namespace {

model::Transform at(double x, double y, double z) {
  model::Transform t = model::Transform::Identity();
  t.translation() = model::Vector3(x, y, z);
  return t;
}

// Flat ground at z = 0 every 4 cm over 6 x 4 m, and every vertex of each stone above it (the
// stones' meshes have 2562 vertices, a few cm apart).
model::PointCloud scene_of(const std::vector<std::pair<const model::Stone*, model::Transform>>& s) {
  std::vector<model::Vector3> points;
  for (double x = -3.0; x <= 3.0; x += 0.04)
    for (double y = -2.0; y <= 2.0; y += 0.04) points.emplace_back(x, y, 0.0);
  for (const auto& [stone, pose] : s)
    for (const auto& v : stone->mesh.vertices) {
      const model::Vector3 p = pose * v;
      if (p.z() > 0.0) points.push_back(p);
    }
  return model::PointCloud(points);
}

}  // namespace

TEST(UnexplainedObjects, TheStoneNobodyKnowsIsTheOneObjectLeft) {
  model::StoneGeneratorSettings generator;
  generator.count = 2;
  generator.mass_min_kg = 500;
  generator.mass_max_kg = 700;
  const auto stones = model::generate_stones(generator);
  const model::Transform known_pose = at(-1.5, 0.0, 0.25);
  const model::Transform lost_pose = at(1.5, 0.5, 0.25);
  const model::PointCloud scene = scene_of({{&stones[0], known_pose}, {&stones[1], lost_pose}});

  const std::vector<perception::KnownStonePose> known = {{&stones[0], known_pose}};
  const auto r = perception::detect_unexplained_objects(scene, known, 0.08);
  ASSERT_EQ(r.status, perception::DetectionStatus::kOk) << r.message;
  ASSERT_EQ(r.detections.size(), 1U);
  EXPECT_LT((r.detections[0].centroid - lost_pose.translation()).head<2>().norm(), 0.2);

  // Known where it is not: it explains nothing, both stones are objects.
  const std::vector<perception::KnownStonePose> off = {{&stones[0], at(-1.5, 1.4, 0.25)}};
  const auto both = perception::detect_unexplained_objects(scene, off, 0.08);
  ASSERT_EQ(both.status, perception::DetectionStatus::kOk) << both.message;
  EXPECT_EQ(both.detections.size(), 2U);

  // Both known: nothing left.
  const std::vector<perception::KnownStonePose> all = {{&stones[0], known_pose},
                                                       {&stones[1], lost_pose}};
  EXPECT_TRUE(perception::detect_unexplained_objects(scene, all, 0.08).detections.empty());
}
