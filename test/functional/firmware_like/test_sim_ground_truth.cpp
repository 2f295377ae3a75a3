// SimGroundTruth's models (issue 7, Digitize): once a stone's reconstruction (or survey proxy)
// replaces the simulator's mesh as its model, every pose the services hold is in the model's
// frame; where they hold none, the simulator's pose is expressed in that frame; estimates made in
// the old model's frame are dropped.
#include <gtest/gtest.h>

#include "drystone/firmware_like/sim_services.hpp"
#include "drystone/model/machine_model.hpp"
#include "drystone/model/mesh.hpp"
#include "drystone/model/site.hpp"
#include "drystone/model/stone_generator.hpp"
#include "drystone/planner/arm_kinematics.hpp"

namespace dfl = drystone::firmware_like;
namespace model = drystone::model;

namespace {

model::Transform pose(double x, double y, double z, double yaw) {
  model::Transform t = model::Transform::Identity();
  t.linear() = Eigen::AngleAxisd(yaw, model::Vector3::UnitZ()).toRotationMatrix();
  t.translation() = model::Vector3(x, y, z);
  return t;
}

}  // namespace

TEST(SimGroundTruth, ModelPosesAreInTheModelsFrameAndOldEstimatesAreDropped) {
  const model::Stone truth_stone =
      model::make_stone("s0", model::box_mesh(model::Vector3(0.4, 0.3, 0.2)));
  dfl::SimGroundTruth truth({truth_stone});
  dfl::SimGroundTruth::Snapshot snap;
  snap.site_T_stone = {pose(5.0, 1.0, 0.2, 0.3)};
  truth.publish(snap);
  // Before any model: the simulator's mesh and pose.
  EXPECT_EQ(truth.model(0)->mesh.vertices.size(), truth_stone.mesh.vertices.size());
  EXPECT_FALSE(truth.is_digitized(0));
  EXPECT_TRUE(truth.believed_pose(0, truth.snapshot()).isApprox(snap.site_T_stone[0]));

  truth.set_loose_estimate(0, pose(5.01, 1.0, 0.2, 0.3));
  // A reconstruction, 2 cm off and turned 90 deg in the stone's frame.
  const model::Transform true_T_model = pose(0.02, 0.0, 0.0, M_PI / 2);
  model::Stone reconstruction =
      model::make_stone("s0", model::box_mesh(model::Vector3(0.3, 0.41, 0.2)));
  truth.set_model(0, reconstruction, true_T_model, true);
  EXPECT_TRUE(truth.is_digitized(0));
  EXPECT_NEAR(truth.model(0)->extents().x(), reconstruction.extents().x(), 1e-12);
  EXPECT_FALSE(truth.loose_estimate(0).has_value());  // it was in the old model's frame
  EXPECT_TRUE(truth.true_T_model(0).isApprox(true_T_model));
  // No estimate: the simulator's pose, in the model's frame.
  const model::Transform expected = snap.site_T_stone[0] * true_T_model;
  EXPECT_TRUE(truth.believed_pose(0, truth.snapshot()).isApprox(expected));
  EXPECT_TRUE(truth.true_model_pose(0, truth.snapshot()).isApprox(expected));
  // An estimate (model frame) wins over the truth.
  truth.set_loose_estimate(0, pose(4.0, 1.0, 0.2, 0.0));
  EXPECT_TRUE(truth.believed_pose(0, truth.snapshot()).isApprox(pose(4.0, 1.0, 0.2, 0.0)));
}

// PlannerGraspMotionService: empty jaws left a centimetre above a stone (within the planning
// margin of its hull, clear of its surface) are refused as a start by the pick-and-place planner;
// the service first lifts the grapple straight up out of there (checked against that stone's
// surface points with no margin) and plans the grasp of the other stone from the top of the lift.
TEST(PlannerGraspMotionService, AGraspFromJawsWithinTheMarginOfAStoneStartsWithAStraightLiftOut) {
  const model::SiteSpec site =
      model::load_site(std::string(DRYSTONE_SOURCE_DIR) + "/config/sites/paper-wall.yaml");
  const model::MachineModel machine = model::MachineModel::load(model::default_machine_urdf_path());
  const model::Heightfield terrain = model::build_terrain(site.terrain);
  // a: a generated 500-600 kg stone lying on the ground; b: a 0.6 x 0.5 x 0.4 m block.
  model::StoneGeneratorSettings generator;
  generator.count = 1;
  generator.mass_min_kg = 500;
  generator.mass_max_kg = 600;
  generator.subdivision_level = 3;
  const model::Stone a = model::generate_stones(generator).front();
  const model::Stone b = model::make_stone("b", model::box_mesh(model::Vector3(0.3, 0.25, 0.2)));
  dfl::SimGroundTruth truth({a, b});
  double a_bottom = 1e9;
  for (const auto& v : a.mesh.vertices) a_bottom = std::min(a_bottom, v.z());
  const double ground = terrain.height_at(4.0, 2.0);
  dfl::SimGroundTruth::Snapshot snap;
  snap.site_T_stone = {pose(4.5, -1.5, terrain.height_at(4.5, -1.5) - a_bottom + 0.005, 0.0),
                       pose(4.0, 2.0, ground + 0.2, 0.0)};
  truth.publish(snap);

  // The grapple straight down over b, raised from b's top in 1 cm steps: the highest start the
  // planner still refuses (with the lift off) has the jaws within the margin of b, not in it.
  const drystone::planner::ArmKinematics kinematics(machine);
  const model::Transform site_T_base = site.machine.site_T_base();
  model::Transform grapple = model::Transform::Identity();
  grapple.linear().col(0) = model::Vector3(1, 0, 0);
  grapple.linear().col(1) = model::Vector3(0, -1, 0);
  grapple.linear().col(2) = model::Vector3(0, 0, -1);
  // How far the machine's collision solids reach below the grapple frame (closed jaws).
  grapple.translation() = model::Vector3(4.0, 2.0, ground + 1.5);
  const auto high =
      kinematics.solve(site_T_base.inverse(Eigen::Isometry) * grapple, model::JointVector{});
  ASSERT_TRUE(high.has_value()) << "no IK over b";
  double lowest = 1e9;
  for (const auto& solid : machine.posed_collisions(*high, 0.0)) {
    if (solid.link != model::MachineLink::kJawLeft && solid.link != model::MachineLink::kJawRight &&
        solid.link != model::MachineLink::kGrapple)
      continue;
    for (const auto& v : solid.polytope.vertices) lowest = std::min(lowest, (site_T_base * v).z());
  }
  const double reach_below = grapple.translation().z() - lowest;
  drystone::tasks::GraspRequest request;
  request.stone_id = a.id;
  request.put_back = true;  // a Digitize pick-up: set back down where it lies
  drystone::tasks::CancellationToken cancel;
  dfl::GraspMotionSettings off;
  off.escape_lift_m = 0.0;
  dfl::PlannerGraspMotionService refused(truth, machine, site, terrain, off);
  std::optional<model::JointVector> start;
  std::string refusal;
  for (double clearance = 0.0; clearance < 0.2; clearance += 0.01) {
    grapple.translation() = model::Vector3(4.0, 2.0, ground + 0.4 + clearance + reach_below);
    const auto q =
        kinematics.solve(site_T_base.inverse(Eigen::Isometry) * grapple, model::JointVector{});
    ASSERT_TRUE(q.has_value()) << "no IK over b at clearance " << clearance;
    request.start = *q;
    const auto no = refused.plan_grasp(request, cancel);
    if (no.detail.find("start configuration invalid: jaw") == std::string::npos) break;
    start = q;
    refusal = no.detail;
  }
  ASSERT_TRUE(start.has_value()) << "no start over b is refused";
  EXPECT_NE(refusal.find("vs stone b"), std::string::npos) << refusal;
  request.start = *start;

  dfl::PlannerGraspMotionService service(truth, machine, site, terrain);
  const auto plan = service.plan_grasp(request, cancel);
  ASSERT_EQ(plan.status, drystone::tasks::ServiceStatus::kOk) << plan.detail;
  EXPECT_EQ(service.start_escapes(), 1u);
  // The approach starts where the arm stands and first rises.
  ASSERT_GE(plan.approach.points.size(), 2u);
  for (std::size_t j = 0; j < model::kJointCount; ++j)
    EXPECT_NEAR(plan.approach.points.front().position[j], (*start)[j], 1e-6) << j;
  const auto& p = plan.approach.points;
  const double z0 = (site_T_base * kinematics.forward(p.front().position)).translation().z();
  const double z1 =
      (site_T_base * kinematics.forward(p[std::min<std::size_t>(5, p.size() - 1)].position))
          .translation()
          .z();
  EXPECT_GT(z1, z0);
}
