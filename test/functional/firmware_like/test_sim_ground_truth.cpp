// SimGroundTruth's models (issue 7, Digitize): once a stone's reconstruction (or survey proxy)
// replaces the simulator's mesh as its model, every pose the services hold is in the model's
// frame; where they hold none, the simulator's pose is expressed in that frame; estimates made in
// the old model's frame are dropped.
#include <gtest/gtest.h>

#include <optional>

#include "drystone/firmware_like/sim_services.hpp"
#include "drystone/model/errors.hpp"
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

// The paper-wall site, the machine and the terrain the service tests plan on.
struct PaperWall {
  model::SiteSpec site =
      model::load_site(std::string(DRYSTONE_SOURCE_DIR) + "/config/sites/paper-wall.yaml");
  model::MachineModel machine = model::MachineModel::load(model::default_machine_urdf_path());
  model::Heightfield terrain = model::build_terrain(site.terrain);
};

// A generated 500-600 kg stone, and where it lies on the terrain at (x, y).
model::Stone generated_stone() {
  model::StoneGeneratorSettings generator;
  generator.count = 1;
  generator.mass_min_kg = 500;
  generator.mass_max_kg = 600;
  generator.subdivision_level = 3;
  return model::generate_stones(generator).front();
}
model::Transform lying_on(const model::Stone& stone, const model::Heightfield& terrain, double x,
                          double y) {
  double bottom = 1e9;
  for (const auto& v : stone.mesh.vertices) bottom = std::min(bottom, v.z());
  return pose(x, y, terrain.height_at(x, y) - bottom + 0.005, 0.0);
}

// The simulator's snapshot with the one stone lying at `pose`, published to `truth`.
void publish_lying(dfl::SimGroundTruth& truth, const model::Transform& pose) {
  dfl::SimGroundTruth::Snapshot snap;
  snap.site_T_stone = {pose};
  truth.publish(snap);
}

// The joints where a place's set-down reaches its release pose: the end of the trajectory but
// for the guarded overtravel below it (GraspMotionSettings::set_down_overtravel_m, marked by
// negative guarded_remaining_m).
model::JointVector release_joints(const drystone::tasks::Trajectory& t) {
  std::size_t k = t.points.size() - 1;
  while (k > 0 && k < t.guarded_remaining_m.size() && t.guarded_remaining_m[k] < 0.0) --k;
  return t.points[k].position;
}

// The lowest point of the open jaws at joints `q` (site frame z), m: how far they reach below
// the grapple frame.
double lowest_jaw_z(const model::MachineModel& machine, const model::Transform& site_T_base,
                    const model::JointVector& q, double opening) {
  double lowest = 1e9;
  for (const auto& solid : machine.posed_collisions(q, opening))
    if (solid.link == model::MachineLink::kJawLeft || solid.link == model::MachineLink::kJawRight)
      for (const auto& v : solid.polytope.vertices)
        lowest = std::min(lowest, (site_T_base * v).z());
  return lowest;
}

// A pick-up descent over (x, y), rotator vertical, jaws across the site y axis: from 1.2 m above
// `top` in 2 cm steps until the jaw tips are `below_top_m` under it; empty if an IK fails. With
// where the grapple is for a joint vector (site frame), for the survey back-out tests.
struct DescentOver {
  DescentOver(const model::MachineModel& machine, const model::Transform& site_T_base, double x,
              double y, double top, double below_top_m, double opening)
      : kinematics(machine), site_T_base(site_T_base) {
    const auto over = [&](double z, const model::JointVector& seed) {
      model::Transform grapple = model::Transform::Identity();
      grapple.linear() = model::Vector3(1.0, -1.0, -1.0).asDiagonal();
      grapple.translation() = model::Vector3(x, y, z);
      return kinematics.solve(site_T_base.inverse(Eigen::Isometry) * grapple, seed);
    };
    const auto high = over(top + 1.2, model::JointVector{});
    if (!high) return;
    const double reach_below = top + 1.2 - lowest_jaw_z(machine, site_T_base, *high, opening);
    path.push_back(*high);
    for (double z = top + 1.18; z > top - below_top_m + reach_below - 1e-9; z -= 0.02) {
      const auto q = over(z, path.back());
      if (!q) {
        path.clear();
        return;
      }
      path.push_back(*q);
    }
  }
  model::Vector3 grapple_at(const model::JointVector& q) const {
    return (site_T_base * kinematics.forward(q)).translation();
  }
  /// Most recent first, as Trajectory::path_back_from gives it (without the stop itself).
  std::vector<model::JointVector> way_back() const { return {path.rbegin() + 1, path.rend()}; }
  drystone::planner::ArmKinematics kinematics;
  model::Transform site_T_base;
  std::vector<model::JointVector> path;  ///< the descent, highest first; back() is the stop
};

// Plans the stone's pick (for a placement at `goal`, or a put-back without one) from the default
// start and the lift after it; the lift's end is where a place starts. nullopt, with the failure
// reported, when either is not planned.
std::optional<drystone::tasks::MotionPlan> pick_and_lift(dfl::PlannerGraspMotionService& service,
                                                         const model::Stone& stone,
                                                         const model::MachineModel& machine,
                                                         std::optional<model::Transform> goal) {
  drystone::tasks::CancellationToken cancel;
  drystone::tasks::GraspRequest grasp;
  grasp.stone_id = stone.id;
  grasp.put_back = !goal;
  if (goal) grasp.site_T_stone_goal = *goal;
  grasp.start = drystone::planner::default_start_configuration(machine);
  const auto plan = service.plan_grasp(grasp, cancel);
  if (plan.status != drystone::tasks::ServiceStatus::kOk) {
    ADD_FAILURE() << "grasp: " << plan.detail;
    return std::nullopt;
  }
  drystone::tasks::MotionRequest lift;
  lift.goal = drystone::tasks::MotionGoal::kLift;
  lift.stone_id = stone.id;
  lift.start = plan.approach.points.back().position;
  auto lifted = service.plan_motion(lift, cancel);
  if (lifted.status != drystone::tasks::ServiceStatus::kOk) {
    ADD_FAILURE() << "lift: " << lifted.detail;
    return std::nullopt;
  }
  return lifted;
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
  const PaperWall rig;
  const auto& [site, machine, terrain] = rig;
  // a: a generated 500-600 kg stone lying on the ground; b: a 0.6 x 0.5 x 0.4 m block.
  const model::Stone a = generated_stone();
  const model::Stone b = model::make_stone("b", model::box_mesh(model::Vector3(0.3, 0.25, 0.2)));
  dfl::SimGroundTruth truth({a, b});
  const double ground = terrain.height_at(4.0, 2.0);
  dfl::SimGroundTruth::Snapshot snap;
  snap.site_T_stone = {lying_on(a, terrain, 4.5, -1.5), pose(4.0, 2.0, ground + 0.2, 0.0)};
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

// PlannerGraspMotionService::rescan_sweep: open jaws left straddling the top of the stone just
// set down swing into it when the cabin turns for the rescan, and another wall stone stands where
// the turn ends (so OMPL cannot go around either). The service then lifts the jaws straight up
// first (segment "retreat_lift") and turns from there; with the lift off it returns no sweep at
// all. From jaws well above both stones it turns at once.
TEST(PlannerGraspMotionService, ARescanSweepBlockedByTheStoneJustSetDownLiftsTheJawsFirst) {
  const PaperWall rig;
  const auto& [site, machine, terrain] = rig;
  const drystone::planner::ArmKinematics kinematics(machine);
  const model::Transform site_T_base = site.machine.site_T_base();
  // b: a 0.5 x 0.5 x 0.8 m block standing on the ground, "just set down"; c: the same block
  // where the turn ends.
  const model::Stone b = model::make_stone("b", model::box_mesh(model::Vector3(0.25, 0.25, 0.4)));
  const model::Stone c = model::make_stone("c", model::box_mesh(model::Vector3(0.25, 0.25, 0.4)));
  const auto standing = [&](double x, double y) {
    return pose(x, y, terrain.height_at(x, y) + 0.4, 0.0);
  };
  const model::Transform site_T_b = standing(4.5, 1.5);
  const auto scene_with = [&](const std::vector<std::pair<model::Stone, model::Transform>>& s) {
    drystone::planner::SiteState state;
    state.site_T_base = site_T_base;
    state.terrain = terrain;
    for (const auto& [stone, at] : s)
      state.stones.push_back({stone.id, stone.mesh, at, stone.density_kg_m3, true});
    return std::make_unique<drystone::planner::PlanningScene>(machine, state);
  };
  const auto scene_b = scene_with({{b, site_T_b}});
  drystone::planner::ArmQuery released;
  released.opening = std::min(0.8, machine.grapple().max_opening);  // 15 cm each side of b
  released.as_points = 0;
  released.site_T_as_points = site_T_b;
  const auto over_b = [&](double yaw, double z) -> std::optional<model::JointVector> {
    model::Transform grapple = model::Transform::Identity();
    grapple.linear() = Eigen::AngleAxisd(yaw, model::Vector3::UnitZ()).toRotationMatrix() *
                       model::Vector3(1.0, -1.0, -1.0).asDiagonal();
    grapple.translation() = model::Vector3(4.5, 1.5, z);
    return kinematics.solve(site_T_base.inverse(Eigen::Isometry) * grapple, model::JointVector{});
  };
  const double top = site_T_b.translation().z() + 0.4;
  const dfl::GraspMotionSettings defaults;
  const auto turned = [&](model::JointVector q) {  // where the sweep ends (see rescan_sweep)
    const std::size_t slew = model::index(model::JointId::kCabinSlew);
    const double wrapped = std::remainder(q[slew], 2.0 * M_PI);
    q[slew] += (wrapped >= 0.0 ? 1.0 : -1.0) * defaults.rescan_sweep_rad - wrapped;
    return q;
  };

  dfl::SimGroundTruth truth({b, c});
  dfl::GraspMotionSettings off;
  off.escape_lift_m = 0.0;
  dfl::PlannerGraspMotionService no_lift(truth, machine, site, terrain, off);
  dfl::PlannerGraspMotionService service(truth, machine, site, terrain);
  // Both jaw orientations, raised in 2 cm steps from b's top: the lowest valid pose decides.
  bool blocked = false;
  for (const double yaw : {0.0, M_PI / 2}) {
    // The jaw tips 20 cm below b's top: how far the jaws reach below the grapple frame.
    const auto high = over_b(yaw, top + 1.2);
    ASSERT_TRUE(high.has_value());
    const double lowest = lowest_jaw_z(machine, site_T_base, *high, released.opening);
    const auto low = over_b(yaw, top - 0.2 + (top + 1.2 - lowest));
    released.q = low ? *low : released.q;
    if (!low || !scene_b->valid(released)) continue;
    const model::Vector3 end = (site_T_base * kinematics.forward(turned(*low))).translation();
    const auto scene = scene_with({{b, site_T_b}, {c, standing(end.x(), end.y())}});
    released.q = *low;
    if (!scene->valid(released)) continue;
    if (!no_lift.rescan_sweep(*scene, *low, released, "b").empty()) continue;
    blocked = true;
    EXPECT_EQ(no_lift.retreat_lifts(), 0u);

    const auto segs = service.rescan_sweep(*scene, *low, released, "b");
    ASSERT_GE(segs.size(), 2u);
    EXPECT_EQ(segs.front().name, "retreat_lift");
    EXPECT_EQ(segs.back().name, "rescan_sweep");
    EXPECT_EQ(service.retreat_lifts(), 1u);
    // The lift rises, and the whole motion is collision-free with b as points.
    drystone::planner::Trajectory t;
    t.segments = segs;
    double t0 = 0.0, lift_s = 0.0;
    for (auto& seg : t.segments) {
      seg.t0 = t0;
      t0 += seg.duration;
      if (seg.name == "retreat_lift") lift_s = t0;
    }
    const double z0 = (site_T_base * kinematics.forward(t.sample(0.0).q)).translation().z();
    const double z1 = (site_T_base * kinematics.forward(t.sample(lift_s).q)).translation().z();
    EXPECT_GT(z1, z0 + 0.1);
    for (const auto& seg : segs)
      EXPECT_FALSE(drystone::planner::first_invalid_time(*scene, seg, 0.01, released.margin))
          << seg.name;
    // Well above both blocks: the turn at once, no lift.
    const auto direct = service.rescan_sweep(*scene, *high, released, "b");
    ASSERT_FALSE(direct.empty());
    EXPECT_EQ(direct.front().name, "rescan_sweep");
    EXPECT_EQ(service.retreat_lifts(), 1u);
    break;
  }
  EXPECT_TRUE(blocked) << "no pose over b whose rescan sweep the two blocks stop";
}

// PlannerGraspMotionService survey sweep (MotionRequest::back_out): a pick-up descent stopped
// with the open jaws 3 cm either side of a stone's top (the reset after a safe stop starts a
// survey from there). Risen straight to the survey pose, the jaws move sideways while still
// within 5 cm of the stone, and they drag it along (a 40-stone run was stopped 44 times so). With
// the way the descent came, the sweep first backs out along it, straight up, until the jaws clear
// the stone by 5 cm, and never cuts it.
TEST(PlannerGraspMotionService, ASurveyFromOpenJawsAroundAStoneBacksOutTheWayTheyCameFirst) {
  const PaperWall rig;
  const auto& [site, machine, terrain] = rig;
  const model::Transform site_T_base = site.machine.site_T_base();
  // b: a 0.5 x 0.5 x 0.8 m block standing on the ground.
  const model::Stone b = model::make_stone("b", model::box_mesh(model::Vector3(0.25, 0.25, 0.4)));
  const double x = 4.5, y = 1.5;
  const model::Transform site_T_b = pose(x, y, terrain.height_at(x, y) + 0.4, 0.0);
  dfl::SimGroundTruth truth({b});
  publish_lying(truth, site_T_b);
  drystone::planner::SiteState state;
  state.site_T_base = site_T_base;
  state.terrain = terrain;
  state.stones.push_back({b.id, b.mesh, site_T_b, b.density_kg_m3, true});
  const drystone::planner::PlanningScene scene(machine, state);
  drystone::planner::ArmQuery open;  // the open jaws, b as its surface points
  open.opening = std::min(0.56, machine.grapple().max_opening);
  open.as_points = 0;
  open.site_T_as_points = site_T_b;
  const auto clears_by = [&](const model::JointVector& q, double margin) {
    drystone::planner::ArmQuery probe = open;
    probe.q = q;
    probe.margin = margin;
    return !scene.check(probe).collision;
  };
  // The descent, in 2 cm steps from 1.2 m above b's top until the jaw tips are 20 cm below it.
  const double top = site_T_b.translation().z() + 0.4;
  const DescentOver descent(machine, site_T_base, x, y, top, 0.2, open.opening);
  ASSERT_FALSE(descent.path.empty()) << "no IK for the descent over b";
  const auto grapple_at = [&](const model::JointVector& q) { return descent.grapple_at(q); };
  const model::JointVector start = descent.path.back();
  ASSERT_TRUE(clears_by(start, 0.0)) << "the jaws cut b where the descent stopped";
  ASSERT_FALSE(clears_by(start, 0.05)) << "the jaws clear b by 5 cm already";
  const std::vector<model::JointVector> way_back = descent.way_back();

  dfl::PlannerGraspMotionService service(truth, machine, site, terrain);
  drystone::tasks::CancellationToken cancel;
  drystone::tasks::MotionRequest request;
  request.goal = drystone::tasks::MotionGoal::kSurveySweep;
  request.start = start;
  request.start_opening_m = open.opening;
  // The first point at which the grapple has moved 1 cm sideways off the stone.
  const auto first_sideways = [&](const drystone::tasks::Trajectory& t) {
    for (std::size_t k = 0; k < t.points.size(); ++k)
      if ((grapple_at(t.points[k].position) - model::Vector3(x, y, 0)).head<2>().norm() > 0.01)
        return k;
    return t.points.size();
  };

  const auto direct = service.plan_motion(request, cancel);
  ASSERT_EQ(direct.status, drystone::tasks::ServiceStatus::kOk) << direct.detail;
  const std::size_t k_direct = first_sideways(direct.trajectory);
  ASSERT_LT(k_direct, direct.trajectory.points.size());
  EXPECT_FALSE(clears_by(direct.trajectory.points[k_direct].position, 0.05))
      << "the direct rise already clears b when it turns sideways";

  request.back_out = way_back;
  const auto backed = service.plan_motion(request, cancel);
  ASSERT_EQ(backed.status, drystone::tasks::ServiceStatus::kOk) << backed.detail;
  const auto& points = backed.trajectory.points;
  ASSERT_GE(points.size(), 2u);
  for (std::size_t j = 0; j < model::kJointCount; ++j)
    EXPECT_NEAR(points.front().position[j], start[j], 1e-6) << j;
  const std::size_t k_backed = first_sideways(backed.trajectory);
  ASSERT_LT(k_backed, points.size());
  EXPECT_TRUE(clears_by(points[k_backed].position, 0.05))
      << "the back-out turned sideways " << grapple_at(points[k_backed].position).z() - top
      << " m above b's top, within 5 cm of it";
  EXPECT_GT(grapple_at(points[k_backed].position).z(), grapple_at(start).z() + 0.1);
  for (std::size_t k = 0; k < points.size(); ++k)
    ASSERT_TRUE(clears_by(points[k].position, 0.0)) << "the jaws cut b at point " << k;
}

// The same when the planners' model has the stone lower than it is (a survey hull from one side):
// the descent met it 0.3 m above where the model has its top, so the jaws clear the model where
// they stopped. They back out the way they came by contact_back_out_min_m all the same before the
// sweep turns sideways (clear in the model after one sample, a 40-stone run rose from a jaw still
// on the stone and was stopped 40 times).
TEST(PlannerGraspMotionService, ASurveyAfterAContactBacksOutEvenWhereTheModelSaysClear) {
  const PaperWall rig;
  const auto& [site, machine, terrain] = rig;
  const model::Transform site_T_base = site.machine.site_T_base();
  const model::Stone b = model::make_stone("b", model::box_mesh(model::Vector3(0.25, 0.25, 0.4)));
  const double x = 4.5, y = 1.5;
  // Where b is (the descent stopped on it) and where the model has it: 0.3 m lower.
  const model::Transform site_T_b = pose(x, y, terrain.height_at(x, y) + 0.4, 0.0);
  const model::Transform site_T_b_model = pose(x, y, terrain.height_at(x, y) + 0.1, 0.0);
  dfl::SimGroundTruth truth({b});
  publish_lying(truth, site_T_b_model);
  const double opening = std::min(0.56, machine.grapple().max_opening);
  const double top = site_T_b.translation().z() + 0.4;
  const DescentOver descent(machine, site_T_base, x, y, top, 0.1, opening);
  ASSERT_FALSE(descent.path.empty()) << "no IK for the descent over b";
  const auto grapple_at = [&](const model::JointVector& q) { return descent.grapple_at(q); };
  const model::JointVector start = descent.path.back();
  const std::vector<model::JointVector> way_back = descent.way_back();

  dfl::PlannerGraspMotionService service(truth, machine, site, terrain);
  drystone::tasks::CancellationToken cancel;
  drystone::tasks::MotionRequest request;
  request.goal = drystone::tasks::MotionGoal::kSurveySweep;
  request.start = start;
  request.start_opening_m = opening;
  request.back_out = way_back;
  const auto backed = service.plan_motion(request, cancel);
  ASSERT_EQ(backed.status, drystone::tasks::ServiceStatus::kOk) << backed.detail;
  const auto& points = backed.trajectory.points;
  ASSERT_GE(points.size(), 2u);
  std::size_t sideways = points.size();
  for (std::size_t k = 0; k < points.size() && sideways == points.size(); ++k)
    if ((grapple_at(points[k].position) - model::Vector3(x, y, 0)).head<2>().norm() > 0.01)
      sideways = k;
  ASSERT_LT(sideways, points.size());
  const double risen = grapple_at(points[sideways].position).z() - grapple_at(start).z();
  // contact_back_out_min_m 0.3 by default; the grapple backs out straight up here.
  EXPECT_GE(risen, 0.28) << "the sweep turned sideways " << risen
                         << " m above where the jaws stopped on b";
}

// PlannerGraspMotionService: an arm standing a little beyond a joint limit (the free-swinging
// grapple pitch after a fast turn) is planned from that limit, and the approach starts there; far
// beyond it (more than start_tolerance) the start is refused as before.
// One generated stone lying on the paper-wall ground at (4.5, -1.5), and a Digitize pick-up of it
// (a put-back) from the default start.
struct LyingStone {
  explicit LyingStone(const PaperWall& rig) : truth({stone}) {
    snap.site_T_stone = {lying_on(stone, rig.terrain, 4.5, -1.5)};
    truth.publish(snap);
    request.stone_id = stone.id;
    request.put_back = true;
    request.start = drystone::planner::default_start_configuration(rig.machine);
  }
  model::Stone stone = generated_stone();
  dfl::SimGroundTruth truth;
  dfl::SimGroundTruth::Snapshot snap;
  drystone::tasks::GraspRequest request;
};

TEST(PlannerGraspMotionService, AStartJustBeyondAJointLimitIsPlannedFromTheLimit) {
  const PaperWall rig;
  const auto& [site, machine, terrain] = rig;
  LyingStone lying(rig);
  auto& [a, truth, snap, request] = lying;

  const std::size_t pitch = model::index(model::JointId::kGrapplePitch);
  const auto& limit = machine.joint_limits()[pitch];
  request.start[pitch] = limit.upper + 0.03;
  drystone::tasks::CancellationToken cancel;
  dfl::PlannerGraspMotionService service(truth, machine, site, terrain);
  const auto plan = service.plan_grasp(request, cancel);
  ASSERT_EQ(plan.status, drystone::tasks::ServiceStatus::kOk) << plan.detail;
  ASSERT_FALSE(plan.approach.points.empty());
  EXPECT_NEAR(plan.approach.points.front().position[pitch], limit.upper, 1e-9);

  request.start[pitch] = limit.upper + 0.5;  // beyond start_tolerance: not the arm's jitter
  const auto refused = service.plan_grasp(request, cancel);
  EXPECT_NE(refused.status, drystone::tasks::ServiceStatus::kOk);
  EXPECT_NE(refused.detail.find("limits"), std::string::npos) << refused.detail;
}

TEST(PlannerGraspMotionService, APickUpOnASurveyHullOpensTheJawsWiderAroundIt) {
  // Digitize picks a stone up on the survey's hull of it (a proxy model: one side seen): the
  // jaws open survey_hull_grasp_clearance_m (0.12 m) per side beyond it, not the grasp
  // planner's 0.05 m, so that tips a few cm off the unseen side still come down beside it. A
  // stone with a real model (not a proxy) keeps the grasp planner's clearance.
  const PaperWall rig;
  const auto& [site, machine, terrain] = rig;
  LyingStone lying(rig);
  auto& [a, truth, snap, request] = lying;
  drystone::tasks::CancellationToken cancel;
  dfl::GraspMotionSettings narrow;
  narrow.survey_hull_grasp_clearance_m = narrow.grasp.clearance_m;
  const auto opening = [&](const dfl::GraspMotionSettings& settings) {
    dfl::PlannerGraspMotionService service(truth, machine, site, terrain, settings);
    const auto plan = service.plan_grasp(request, cancel);
    EXPECT_EQ(plan.status, drystone::tasks::ServiceStatus::kOk) << plan.detail;
    return plan.open_m;
  };
  const double exact_model = opening(dfl::GraspMotionSettings{});
  EXPECT_NEAR(exact_model, opening(narrow), 1e-9) << "not a proxy: the planner's clearance";
  truth.set_model(0, a, model::Transform::Identity(), false);  // the survey's proxy
  truth.set_loose_estimate(0, snap.site_T_stone[0]);
  const double on_hull = opening(dfl::GraspMotionSettings{}), on_hull_narrow = opening(narrow);
  std::cout << "open " << exact_model << " m (exact model), " << on_hull << " m on the proxy ("
            << on_hull_narrow << " m with 0.05 m of clearance)\n";
  EXPECT_NEAR(on_hull_narrow, exact_model, 1e-9);
  // 2 x 7 cm wider on the same grasp; the wide one may take a grasp across a narrower width
  // (here 1.17 against 1.09 m).
  EXPECT_GT(on_hull - on_hull_narrow, 0.05);
  EXPECT_LT(on_hull - on_hull_narrow, 2.0 * (0.12 - 0.05) + 0.01);
  // Planned again (the last pick-up met it high): wider again, by up to 2 x 8 cm.
  dfl::PlannerGraspMotionService service(truth, machine, site, terrain);
  std::vector<double> openings;
  for (int attempt = 0; attempt < 3; ++attempt) {
    const auto plan = service.plan_grasp(request, cancel);
    ASSERT_EQ(plan.status, drystone::tasks::ServiceStatus::kOk) << plan.detail;
    openings.push_back(plan.open_m);
  }
  std::cout << "again: " << openings[0] << ", " << openings[1] << ", " << openings[2] << " m\n";
  EXPECT_NEAR(openings[0], on_hull, 1e-9);
  EXPECT_GT(openings[1], openings[0] + 0.05);
  EXPECT_GT(openings[2], openings[1] + 0.05);
}

// PlannerGraspMotionService::plan_motion(kPlace): a put-back aimed where the held stone's hull
// cuts the ground (the reconstruction's hull bridges the hollows the terrain's bumps stood in) has
// no clear vertical set-down to that pose; its release pose is raised in 1 cm steps until the
// stone is clear, and the guarded set-down ends there. With set_down_raise_max_m 0 it is not.
TEST(PlannerGraspMotionService, AReleasePoseWhereTheHeldStoneCutsTheGroundIsRaisedUntilClear) {
  const PaperWall rig;
  const auto& [site, machine, terrain] = rig;
  const model::Stone a = generated_stone();
  const model::Transform lying = lying_on(a, terrain, 4.5, -1.5);
  const drystone::planner::ArmKinematics kinematics(machine);
  const model::Transform site_T_base = site.machine.site_T_base();
  const auto run = [&](double raise_max_m, std::size_t& raised, double& raise_m,
                       model::Vector3& released_at, model::Vector3& aimed_at) {
    dfl::SimGroundTruth truth({a});
    publish_lying(truth, lying);
    dfl::GraspMotionSettings settings;
    settings.set_down_raise_max_m = raise_max_m;
    dfl::PlannerGraspMotionService service(truth, machine, site, terrain, settings);
    drystone::tasks::CancellationToken cancel;
    const auto lifted = pick_and_lift(service, a, machine, std::nullopt);
    ASSERT_TRUE(lifted.has_value());
    // Aimed 6 cm into the ground: past the planner's 3 cm contact allowance.
    const auto held = truth.planned_grasp(a.id);
    ASSERT_TRUE(held.has_value());
    model::Transform into_ground = lying;
    into_ground.translation().z() -= 0.06;
    truth.set_plan(a.id, *held, into_ground);
    truth.set_measured_grasp(a.id, *held);
    aimed_at = (into_ground * held->inverse(Eigen::Isometry)).translation();
    drystone::tasks::MotionRequest place;
    place.goal = drystone::tasks::MotionGoal::kPlace;
    place.stone_id = a.id;
    place.start = lifted->trajectory.points.back().position;
    const auto placed = service.plan_motion(place, cancel);
    raised = service.raised_releases();
    raise_m = service.raised_release_max_m();
    released_at = model::Vector3::Constant(std::nan(""));
    if (placed.status == drystone::tasks::ServiceStatus::kOk && !placed.trajectory.points.empty())
      released_at =
          (site_T_base * kinematics.forward(release_joints(placed.trajectory))).translation();
  };
  std::size_t raised = 0;
  double raise_m = 0.0;
  model::Vector3 released_at, aimed_at;
  run(0.1, raised, raise_m, released_at, aimed_at);
  EXPECT_EQ(raised, 1u);
  EXPECT_GE(raise_m, 0.02);
  EXPECT_LE(raise_m, 0.1);
  // The set-down ends straight above the aimed release pose, the raise higher.
  EXPECT_NEAR(released_at.x(), aimed_at.x(), 0.01);
  EXPECT_NEAR(released_at.y(), aimed_at.y(), 0.01);
  EXPECT_NEAR(released_at.z(), aimed_at.z() + raise_m, 0.01);

  run(0.0, raised, raise_m, released_at, aimed_at);
  EXPECT_EQ(raised, 0u);
  EXPECT_EQ(raise_m, 0.0);
}

// PlannerGraspMotionService::plan_motion: a place whose goal is not the one the grasp was
// planned for (the held stone's placement re-planned after its place failed) sets the stone down
// at the new goal, not at the old one that failed; a set-aside (MotionGoal::kSetAside) sets it
// down where it lay when the pick was planned. An unexplained object of the rescan at the new
// placement blocks the set-down there.
TEST(PlannerGraspMotionService, ARePlannedPlaceGoesToItsNewGoalAndASetAsideToWhereTheStoneLay) {
  const PaperWall rig;
  const auto& [site, machine, terrain] = rig;
  const model::Stone a = generated_stone();
  const model::Transform lying = lying_on(a, terrain, 4.5, -1.5);
  const model::Transform first_goal = lying_on(a, terrain, 4.5, -0.3);
  const model::Transform new_goal = lying_on(a, terrain, 4.0, -0.8);
  const drystone::planner::ArmKinematics kinematics(machine);
  const model::Transform site_T_base = site.machine.site_T_base();
  dfl::SimGroundTruth truth({a});
  publish_lying(truth, lying);
  dfl::PlannerGraspMotionService service(truth, machine, site, terrain);
  drystone::tasks::CancellationToken cancel;
  const auto lifted = pick_and_lift(service, a, machine, first_goal);
  ASSERT_TRUE(lifted.has_value());
  const auto held = truth.planned_grasp(a.id);
  ASSERT_TRUE(held.has_value());
  // Where the grapple lets go of a stone set down at `goal`: straight above its release pose.
  const auto expect_released_above = [&](const drystone::tasks::MotionPlan& motion,
                                         const model::Transform& goal, const char* what) {
    ASSERT_EQ(motion.status, drystone::tasks::ServiceStatus::kOk) << what << ": " << motion.detail;
    ASSERT_FALSE(motion.trajectory.points.empty()) << what;
    const model::Vector3 released =
        (site_T_base * kinematics.forward(release_joints(motion.trajectory))).translation();
    const model::Vector3 aimed = (goal * held->inverse(Eigen::Isometry)).translation();
    EXPECT_NEAR(released.x(), aimed.x(), 0.01) << what;
    EXPECT_NEAR(released.y(), aimed.y(), 0.01) << what;
    EXPECT_GE(released.z(), aimed.z() - 0.01) << what;
    EXPECT_LE(released.z(), aimed.z() + 0.15) << what;
    const auto target = truth.target(a.id);
    ASSERT_TRUE(target.has_value());
    EXPECT_LT((target->translation() - goal.translation()).norm(), 1e-9) << what;
  };

  drystone::tasks::MotionRequest place;
  place.goal = drystone::tasks::MotionGoal::kPlace;
  place.stone_id = a.id;
  place.start = lifted->trajectory.points.back().position;
  place.site_T_stone_goal = new_goal;  // re-planned: 0.6 m from the first goal
  expect_released_above(service.plan_motion(place, cancel), new_goal, "re-planned place");

  // Something the rescan saw where the new placement is, that no known stone explains (a stone
  // the wall lost): an obstacle of the motion scenes, so no set-down there.
  model::TriangleMesh block = model::box_mesh({0.4, 0.4, 0.4});
  for (auto& v : block.vertices) v += new_goal.translation();
  truth.set_unexplained_objects({block});
  const auto blocked = service.plan_motion(place, cancel);
  EXPECT_NE(blocked.status, drystone::tasks::ServiceStatus::kOk);
  EXPECT_NE(blocked.detail.find("unexplained_0"), std::string::npos) << blocked.detail;
  truth.set_unexplained_objects({});

  drystone::tasks::MotionRequest aside;
  aside.goal = drystone::tasks::MotionGoal::kSetAside;
  aside.stone_id = a.id;
  aside.start = lifted->trajectory.points.back().position;
  expect_released_above(service.plan_motion(aside, cancel), lying, "set-aside");
}

// Descend until contact: a place's guarded set-down goes on past its release pose, straight
// down, set_down_overtravel_m at most and no faster than set_down_overtravel_speed_m_s, with the
// distance below the release pose as negative guarded_remaining_m (the runtime releases at the
// first contact there too). With set_down_overtravel_m 0 the set-down ends at the release pose.
TEST(PlannerGraspMotionService, TheSetDownGoesOnSlowlyBelowTheReleasePoseUntilContact) {
  const PaperWall rig;
  const auto& [site, machine, terrain] = rig;
  const model::Stone a = generated_stone();
  const model::Transform lying = lying_on(a, terrain, 4.5, -1.5);
  const model::Transform goal = lying_on(a, terrain, 4.0, -0.8);
  const drystone::planner::ArmKinematics kinematics(machine);
  const model::Transform site_T_base = site.machine.site_T_base();
  for (const double overtravel_m : {0.05, 0.0}) {
    SCOPED_TRACE(overtravel_m);
    dfl::SimGroundTruth truth({a});
    publish_lying(truth, lying);
    dfl::GraspMotionSettings settings;
    settings.set_down_overtravel_m = overtravel_m;
    dfl::PlannerGraspMotionService service(truth, machine, site, terrain, settings);
    drystone::tasks::CancellationToken cancel;
    const auto lifted = pick_and_lift(service, a, machine, goal);
    ASSERT_TRUE(lifted.has_value());
    drystone::tasks::MotionRequest place;
    place.goal = drystone::tasks::MotionGoal::kPlace;
    place.stone_id = a.id;
    place.start = lifted->trajectory.points.back().position;
    const auto placed = service.plan_motion(place, cancel);
    ASSERT_EQ(placed.status, drystone::tasks::ServiceStatus::kOk) << placed.detail;
    const auto& t = placed.trajectory;
    ASSERT_EQ(t.guarded_remaining_m.size(), t.points.size());
    const auto at = [&](const model::JointVector& q) {
      return (site_T_base * kinematics.forward(q)).translation();
    };
    const model::Vector3 release = at(release_joints(t));
    const model::Vector3 end = at(t.points.back().position);
    if (overtravel_m == 0.0) {
      EXPECT_LT((end - release).norm(), 1e-9);
      continue;
    }
    EXPECT_NEAR(end.x(), release.x(), 0.005);
    EXPECT_NEAR(end.y(), release.y(), 0.005);
    EXPECT_NEAR(release.z() - end.z(), overtravel_m, 0.005);
    EXPECT_NEAR(t.guarded_remaining_m.back(), -(release - end).norm(), 1e-6);
    for (std::size_t k = 1; k < t.points.size(); ++k) {
      if (t.guarded_remaining_m[k] >= 0.0) continue;
      const double speed = (at(t.points[k].position) - at(t.points[k - 1].position)).norm() /
                           (t.points[k].t_s - t.points[k - 1].t_s);
      EXPECT_LE(speed, settings.set_down_overtravel_speed_m_s + 1e-6) << k;
    }
  }
}

// `drystone simulate --motion-set KEY=VALUE`: numeric GraspMotionSettings fields by name, in
// order; anything malformed, unknown or out of range is refused naming the flag and the key, and
// leaves the settings as they were.
TEST(MotionSettingsOverrides, KnownKeysAreSetAndBadOnesRefusedNamingTheKeyWithNothingChanged) {
  dfl::GraspMotionSettings s;
  dfl::apply_motion_overrides({"transfer_contact_tolerance_m=-0.05", "set_down_from_m=0.4",
                               "set_down_from_m=0.5", "transit_margin_m=0.1"},
                              "--motion-set", s);
  EXPECT_DOUBLE_EQ(s.transfer_contact_tolerance_m, -0.05);
  EXPECT_DOUBLE_EQ(s.set_down_from_m, 0.5);  // the last one wins
  EXPECT_DOUBLE_EQ(s.motion.transit_margin_m, 0.1);  // the planner's motion settings

  const auto refusal = [&](const std::vector<std::string>& assignments) {
    dfl::GraspMotionSettings before = s;
    try {
      dfl::apply_motion_overrides(assignments, "--motion-set", s);
    } catch (const drystone::InputError& e) {
      EXPECT_DOUBLE_EQ(s.time_scale, before.time_scale);  // all or nothing
      EXPECT_DOUBLE_EQ(s.set_down_from_m, before.set_down_from_m);
      return std::string(e.what());
    }
    return std::string("accepted");
  };
  const std::string unknown = refusal({"time_scale=2", "set_down_from=0.4"});
  EXPECT_NE(unknown.find("--motion-set 'set_down_from=0.4': unknown motion setting"),
            std::string::npos)
      << unknown;
  EXPECT_NE(unknown.find("set_down_from_m"), std::string::npos) << unknown;  // lists the keys
  const std::string range = refusal({"time_scale=2", "set_down_raise_max_m=0.6"});
  EXPECT_NE(range.find("set_down_raise_max_m must be in [0, 0.5] (got 0.6)"), std::string::npos)
      << range;
  const std::string number = refusal({"time_scale=fast"});
  EXPECT_NE(number.find("time_scale must be a number (got 'fast')"), std::string::npos) << number;
  EXPECT_NE(refusal({"time_scale"}).find("expected KEY=VALUE"), std::string::npos);
  EXPECT_NE(refusal({"time_scale=3x"}).find("must be a number"), std::string::npos);
  EXPECT_NE(refusal({"time_scale=nan"}).find("must be a number"), std::string::npos);
  EXPECT_EQ(dfl::motion_setting_keys().size(), 25u);
}
