// The machine model: the shipped URDF loads, its limits are HEAP's, FK matches hand computation,
// the reach envelope is an M545's, and bad files are rejected with the joint named.
#include "drystone/model/machine_model.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <random>
#include <sstream>

namespace dm = drystone::model;
using dm::JointId;
using dm::MachineLink;
using dm::Vector3;

namespace {

std::string slurp(const std::filesystem::path& p) {
  std::ifstream in(p);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

const std::filesystem::path kUrdf =
    std::filesystem::path(DRYSTONE_SOURCE_DIR) / "config/machine/heap.urdf";
const std::filesystem::path kDyn =
    std::filesystem::path(DRYSTONE_SOURCE_DIR) / "config/machine/heap_dynamics.yaml";

const dm::MachineModel& model() {
  static const dm::MachineModel m = dm::MachineModel::load(kUrdf);
  return m;
}

std::string replace(std::string text, const std::string& from, const std::string& to) {
  const auto pos = text.find(from);
  EXPECT_NE(pos, std::string::npos) << from;
  if (pos != std::string::npos) text.replace(pos, from.size(), to);
  return text;
}

// Expects parse() to throw an InputError whose message contains every `needle`.
void expect_input_error(const std::string& urdf, const std::string& dyn,
                        std::initializer_list<std::string> needles) {
  try {
    dm::MachineModel::parse(urdf, dyn, "heap.urdf", "heap_dynamics.yaml");
    ADD_FAILURE() << "no InputError";
  } catch (const drystone::InputError& e) {
    for (const auto& n : needles)
      EXPECT_NE(std::string(e.what()).find(n), std::string::npos) << e.what();
  }
}

void expect_near(const Vector3& a, const Vector3& b, double tol = 1e-9) {
  EXPECT_LT((a - b).norm(), tol) << a.transpose() << " vs " << b.transpose();
}

}  // namespace

TEST(MachineModel, LoadsShippedUrdfAndDefaultPath) {
  EXPECT_EQ(dm::default_machine_urdf_path(), kUrdf);
  EXPECT_NO_THROW(dm::MachineModel::load(dm::default_machine_urdf_path()));
  EXPECT_EQ(model().sensor_mounts().size(), 2u);
}

TEST(MachineModel, LimitsAreHeapFigures) {
  const auto& l = model().joint_limits();
  EXPECT_TRUE(l[dm::index(JointId::kCabinSlew)].continuous);
  EXPECT_DOUBLE_EQ(l[dm::index(JointId::kCabinSlew)].max_velocity, 1.047);
  EXPECT_DOUBLE_EQ(l[dm::index(JointId::kBoom)].lower, -1.34);
  EXPECT_DOUBLE_EQ(l[dm::index(JointId::kBoom)].upper, 0.44);
  EXPECT_DOUBLE_EQ(l[dm::index(JointId::kDipper)].lower, 0.58);
  EXPECT_DOUBLE_EQ(l[dm::index(JointId::kDipper)].upper, 2.78);
  EXPECT_DOUBLE_EQ(l[dm::index(JointId::kTelescope)].upper, 1.8);
  EXPECT_DOUBLE_EQ(l[dm::index(JointId::kTelescope)].max_velocity, 0.755);
  EXPECT_DOUBLE_EQ(l[dm::index(JointId::kGrapplePitch)].lower, -0.35);
  EXPECT_DOUBLE_EQ(l[dm::index(JointId::kGrapplePitch)].upper, 2.28);
  EXPECT_DOUBLE_EQ(l[dm::index(JointId::kGrappleRoll)].upper, 0.698);
  EXPECT_TRUE(l[dm::index(JointId::kGrappleYaw)].continuous);
  EXPECT_DOUBLE_EQ(l[dm::index(JointId::kGrappleYaw)].max_velocity, 0.898);
  for (const auto& j : l) {
    EXPECT_GT(j.max_velocity, 0.0);
    EXPECT_GT(j.max_acceleration, 0.0);
  }
  EXPECT_DOUBLE_EQ(model().link_mass(MachineLink::kCabin), 4400.0);
  EXPECT_DOUBLE_EQ(model().link_mass(MachineLink::kBoom), 1400.0);
  EXPECT_DOUBLE_EQ(model().link_mass(MachineLink::kDipper), 1222.0);
  EXPECT_DOUBLE_EQ(model().link_mass(MachineLink::kTelescope), 526.0);
  double total = 0.0;
  for (std::size_t i = 0; i < dm::kMachineLinkCount; ++i)
    total += model().link_mass(MachineLink(i));
  EXPECT_NEAR(total, 12000.0, 500.0);
}

TEST(MachineModel, FkAtZeroMatchesHandComputation) {
  const dm::JointVector q{};
  const auto poses = model().forward_kinematics(q);
  expect_near(poses[dm::index(MachineLink::kCabin)].translation(), {0, 0, 1.2});
  expect_near(poses[dm::index(MachineLink::kBoom)].translation(), {0.9, -0.45, 1.8});
  // The boom rises 0.2 rad at zero; everything after it lies on that line at zero.
  const Vector3 dir(std::cos(0.2), 0.0, std::sin(0.2));
  expect_near(poses[dm::index(MachineLink::kDipper)].translation(),
              Vector3(0.9, -0.45, 1.8) + 3.6 * dir);
  const dm::Transform g = model().base_T_grapple(q);
  expect_near(g.translation(), Vector3(0.9, -0.45, 1.8) + 7.45 * dir);
  expect_near(g.linear().col(2), dir);               // approach along the arm
  expect_near(g.linear().col(1), Vector3::UnitY());  // across the jaws
}

TEST(MachineModel, FkAtKnownConfiguration) {
  // Slewed left 90 deg, boom horizontal, dipper hanging straight down, telescope out 1 m.
  dm::JointVector q{};
  q[dm::index(JointId::kCabinSlew)] = M_PI / 2;
  q[dm::index(JointId::kBoom)] = 0.2;  // cancels the 0.2 rad rise at zero
  q[dm::index(JointId::kDipper)] = M_PI / 2;
  q[dm::index(JointId::kTelescope)] = 1.0;
  const dm::Transform g = model().base_T_grapple(q);
  // cabin frame: boom tip (4.5, -0.45, 0.6); down 2.2 + 1.0 + 0.15 + 1.5 -> z = -4.25;
  // base adds 1.2; the slew maps (x, y) -> (-y, x).
  expect_near(g.translation(), {0.45, 4.5, -3.05}, 1e-9);
  expect_near(g.linear().col(2), -Vector3::UnitZ());
  // Rotator turns the jaws about the approach axis without moving the closing centre.
  q[dm::index(JointId::kGrappleYaw)] = 0.7;
  const dm::Transform g2 = model().base_T_grapple(q);
  expect_near(g2.translation(), g.translation(), 1e-9);
  EXPECT_NEAR(std::acos(g.linear().col(1).dot(g2.linear().col(1))), 0.7, 1e-9);
}

TEST(MachineModel, ReachEnvelopeIsPlausibleForM545) {
  std::mt19937 rng(5);
  const auto& l = model().joint_limits();
  double max_reach = 0.0, max_height = -1e9;
  for (int i = 0; i < 20000; ++i) {
    dm::JointVector q{};
    for (std::size_t j = 0; j < dm::kJointCount; ++j) {
      std::uniform_real_distribution<double> d(l[j].lower, l[j].upper);
      q[j] = d(rng);
    }
    const Vector3 p = model().base_T_grapple(q).translation();
    max_reach = std::max(max_reach, std::hypot(p.x(), p.y()));
    max_height = std::max(max_height, p.z());
  }
  EXPECT_GT(max_reach, 8.0);
  EXPECT_LT(max_reach, 9.8);
  EXPECT_GT(max_height, 8.5);  // lift height up to 9 m (paper 3.1)
  EXPECT_LT(max_height, 11.5);
}

TEST(MachineModel, JawsOpenToAtLeast1400mm) {
  EXPECT_GE(model().grapple().max_opening, 1.4);
  const auto j = model().jaws(1.4);
  EXPECT_DOUBLE_EQ(j.opening, 1.4);
  double min_left = 1e9, max_right = -1e9;
  for (const auto& v : j.left.vertices) min_left = std::min(min_left, v.y());
  for (const auto& v : j.right.vertices) max_right = std::max(max_right, v.y());
  EXPECT_NEAR(min_left - max_right, 1.4, 1e-9);
  EXPECT_NEAR(min_left, 0.7, 1e-9);
  expect_near(j.left_inner_normal, -Vector3::UnitY());
  EXPECT_GT(j.depth, 0.5);
  EXPECT_DOUBLE_EQ(model().jaws(5.0).opening, model().grapple().max_opening);  // clamped
  // Closing centre lies between the jaws, half-way down their depth.
  const auto box = dm::bounding_box(j.left.vertices);
  EXPECT_NEAR(box.center().z(), 0.0, 1e-9);
  EXPECT_EQ(model().grapple_collision(1.0).size(), 3u);
  EXPECT_GT(model().grapple().cylinder_area_m2 * model().grapple().max_closing_pressure, 30e3);
}

TEST(MachineModel, CollisionGeometryCoversArmLinks) {
  for (MachineLink link : {MachineLink::kCabin, MachineLink::kBoom, MachineLink::kDipper,
                           MachineLink::kTelescope, MachineLink::kGrappleYaw}) {
    const bool has = std::any_of(model().link_collisions().begin(), model().link_collisions().end(),
                                 [&](const auto& c) { return c.link == link; });
    EXPECT_TRUE(has) << dm::name(link);
  }
  // Posed collisions: the boom solid contains the point half-way along the boom.
  const dm::JointVector q{};
  const auto posed = model().posed_collisions(q, 0.5);
  const auto boom = std::find_if(posed.begin(), posed.end(),
                                 [](const auto& c) { return c.link == MachineLink::kBoom; });
  ASSERT_NE(boom, posed.end());
  const auto aabb = dm::bounding_box(boom->polytope.vertices);
  EXPECT_TRUE(
      aabb.contains(Vector3(0.9, -0.45, 1.8) + 1.8 * Vector3(std::cos(0.2), 0, std::sin(0.2))));
}

TEST(MachineModel, SensorMountsOnCabinRoofOrthogonal) {
  const auto& s = model().sensor_mounts();
  ASSERT_EQ(s.size(), 2u);
  EXPECT_EQ(s[0].name, "lidar_left");
  for (const auto& m : s) {
    EXPECT_GT(m.cabin_T_sensor.translation().z(), 1.9);  // above the roof
    EXPECT_GT(m.cabin_T_sensor.translation().x(), 0.6);  // at its front edge
  }
  const Vector3 spin0 = s[0].cabin_T_sensor.linear().col(2);
  const Vector3 spin1 = s[1].cabin_T_sensor.linear().col(2);
  EXPECT_NEAR(spin0.dot(spin1), 0.0, 1e-9);
  // Slewing moves the sensors with the cabin.
  const auto t = model().base_T_sensor(s[0], M_PI);
  expect_near(t.translation(), {-0.75, -1.2, 3.2}, 1e-9);
}

TEST(MachineModel, MissingOrMalformedFilesThrowNamingTheFile) {
  try {
    dm::MachineModel::load("/nonexistent/heap.urdf");
    ADD_FAILURE();
  } catch (const drystone::InputError& e) {
    EXPECT_NE(std::string(e.what()).find("/nonexistent/heap.urdf"), std::string::npos);
  }
  const std::string urdf = slurp(kUrdf), dyn = slurp(kDyn);
  expect_input_error("<robot name='x'><link name='a'>", dyn, {"heap.urdf", "not a valid URDF"});
  expect_input_error(urdf, "joints: [", {"heap_dynamics.yaml", "malformed"});
}

TEST(MachineModel, MissingWrongTypeOrNonPositiveLimitThrowsNamingTheJoint) {
  const std::string urdf = slurp(kUrdf), dyn = slurp(kDyn);
  // A missing joint: the dipper joint renamed.
  expect_input_error(replace(urdf, "joint name=\"dipper\"", "joint name=\"stick\""), dyn,
                     {"heap.urdf", "dipper", "missing"});
  // Wrong type: telescope revolute.
  expect_input_error(replace(urdf, "name=\"telescope\" type=\"prismatic\"",
                             "name=\"telescope\" type=\"revolute\""),
                     dyn, {"heap.urdf", "telescope", "prismatic"});
  // Zero velocity limit.
  expect_input_error(
      replace(urdf, "effort=\"400000\" velocity=\"0.38\"", "effort=\"400000\" velocity=\"0\""), dyn,
      {"heap.urdf", "boom", "velocity"});
  // Lower >= upper.
  expect_input_error(
      replace(urdf, "lower=\"0.58\" upper=\"2.78\"", "lower=\"2.78\" upper=\"0.58\""), dyn,
      {"heap.urdf", "dipper", "upper"});
  // Non-positive acceleration, missing joint, unknown key in the dynamics file.
  expect_input_error(
      urdf,
      replace(dyn, "boom:          {max_acceleration: 0.6", "boom:          {max_acceleration: -1"),
      {"heap_dynamics.yaml", "joints.boom.max_acceleration", "> 0"});
  expect_input_error(
      urdf, replace(dyn, "grapple_roll:  {max_acceleration: 1.0, time_constant_s: 0.08}", ""),
      {"heap_dynamics.yaml", "grapple_roll", "missing"});
  expect_input_error(urdf, replace(dyn, "time_constant_s: 0.15}", "time_constant_s: 0.15, lag: 1}"),
                     {"heap_dynamics.yaml", "cabin_slew.lag", "unknown"});
}
