#include "drystone/model/machine_model.hpp"

#include "drystone/model/assert.hpp"

#include <urdf_parser/urdf_parser.h>
#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <set>
#include <sstream>

namespace drystone::model {

namespace {

std::string read_text(const std::filesystem::path& path, const char* what) {
  std::ifstream in(path);
  if (!in) throw InputError(path.string() + ": cannot open " + what);
  std::ostringstream text;
  text << in.rdbuf();
  return text.str();
}

Transform to_transform(const urdf::Pose& pose) {
  Transform t = Transform::Identity();
  t.translation() = Vector3(pose.position.x, pose.position.y, pose.position.z);
  double x = 0, y = 0, z = 0, w = 1;
  pose.rotation.getQuaternion(x, y, z, w);
  t.linear() = Eigen::Quaterniond(w, x, y, z).normalized().toRotationMatrix();
  return t;
}

// Which arm joint drives the joint above a link (nullopt: fixed or jaw).
std::optional<JointId> arm_joint_of(MachineLink link) {
  switch (link) {
    case MachineLink::kCabin:
      return JointId::kCabinSlew;
    case MachineLink::kBoom:
      return JointId::kBoom;
    case MachineLink::kDipper:
      return JointId::kDipper;
    case MachineLink::kTelescope:
      return JointId::kTelescope;
    case MachineLink::kGrapplePitch:
      return JointId::kGrapplePitch;
    case MachineLink::kGrappleRoll:
      return JointId::kGrappleRoll;
    case MachineLink::kGrappleYaw:
      return JointId::kGrappleYaw;
    default:
      return std::nullopt;
  }
}

// The URDF joint type each link's parent joint must have, and the joint's name.
struct ExpectedJoint {
  MachineLink link;
  std::string_view joint;
  MachineLink parent;
  int type;  // urdf::Joint type enum
};

constexpr std::array<ExpectedJoint, kMachineLinkCount - 1> kExpected = {{
    {MachineLink::kCabin, "cabin_slew", MachineLink::kBase, urdf::Joint::CONTINUOUS},
    {MachineLink::kBoom, "boom", MachineLink::kCabin, urdf::Joint::REVOLUTE},
    {MachineLink::kDipper, "dipper", MachineLink::kBoom, urdf::Joint::REVOLUTE},
    {MachineLink::kTelescope, "telescope", MachineLink::kDipper, urdf::Joint::PRISMATIC},
    {MachineLink::kGrapplePitch, "grapple_pitch", MachineLink::kTelescope, urdf::Joint::REVOLUTE},
    {MachineLink::kGrappleRoll, "grapple_roll", MachineLink::kGrapplePitch, urdf::Joint::REVOLUTE},
    {MachineLink::kGrappleYaw, "grapple_yaw", MachineLink::kGrappleRoll, urdf::Joint::CONTINUOUS},
    {MachineLink::kGrapple, "grapple_mount", MachineLink::kGrappleYaw, urdf::Joint::FIXED},
    {MachineLink::kJawLeft, "jaw_left", MachineLink::kGrapple, urdf::Joint::PRISMATIC},
    {MachineLink::kJawRight, "jaw_right", MachineLink::kGrapple, urdf::Joint::PRISMATIC},
    {MachineLink::kLidarLeft, "lidar_left_mount", MachineLink::kCabin, urdf::Joint::FIXED},
    {MachineLink::kLidarRight, "lidar_right_mount", MachineLink::kCabin, urdf::Joint::FIXED},
}};

const char* type_name(int type) {
  switch (type) {
    case urdf::Joint::REVOLUTE:
      return "revolute";
    case urdf::Joint::CONTINUOUS:
      return "continuous";
    case urdf::Joint::PRISMATIC:
      return "prismatic";
    case urdf::Joint::FIXED:
      return "fixed";
    case urdf::Joint::FLOATING:
      return "floating";
    case urdf::Joint::PLANAR:
      return "planar";
    default:
      return "unknown";
  }
}

std::string fmt(double v) {
  std::ostringstream s;
  s << v;
  return s.str();
}

ConvexPolytope box_polytope(const Transform& link_T_geometry, const Vector3& size) {
  ConvexPolytope p;
  const Vector3 h = 0.5 * size;
  for (int i = 0; i < 8; ++i) {
    const Vector3 corner((i & 1) ? h.x() : -h.x(), (i & 2) ? h.y() : -h.y(),
                         (i & 4) ? h.z() : -h.z());
    p.vertices.push_back(link_T_geometry * corner);
  }
  return p;
}

// A cylinder as a 12-gon prism around its z axis: circumscribed so the solid is covered.
ConvexPolytope cylinder_polytope(const Transform& link_T_geometry, double radius, double length) {
  constexpr int kSides = 12;
  const double r = radius / std::cos(M_PI / kSides);
  ConvexPolytope p;
  for (int end = 0; end < 2; ++end) {
    for (int i = 0; i < kSides; ++i) {
      const double a = 2.0 * M_PI * i / kSides;
      p.vertices.push_back(link_T_geometry *
                           Vector3(r * std::cos(a), r * std::sin(a), (end ? 0.5 : -0.5) * length));
    }
  }
  return p;
}

// Reads a non-negative/positive double from a YAML map, naming the dotted field on error.
double yaml_number(const YAML::Node& map, const std::string& key, const std::string& file,
                   const std::string& path) {
  const YAML::Node node = map[key];
  if (!node) throw InputError(file + ": " + path + "." + key + ": missing");
  double value = 0.0;
  try {
    value = node.as<double>();
  } catch (const YAML::Exception&) {
    throw InputError(file + ": " + path + "." + key + ": not a number");
  }
  if (!std::isfinite(value) || value <= 0.0) {
    throw InputError(file + ": " + path + "." + key + ": must be > 0 (got " + fmt(value) + ")");
  }
  return value;
}

void reject_unknown_keys(const YAML::Node& map, const std::set<std::string>& known,
                         const std::string& file, const std::string& path) {
  for (const auto& entry : map) {
    const auto key = entry.first.as<std::string>();
    if (!known.count(key)) throw InputError(file + ": " + path + key + ": unknown key");
  }
}

}  // namespace

ConvexPolytope ConvexPolytope::transformed(const Transform& transform) const {
  ConvexPolytope out;
  out.vertices.reserve(vertices.size());
  for (const auto& v : vertices) out.vertices.push_back(transform * v);
  return out;
}

MachineModel MachineModel::load(const std::filesystem::path& urdf_file,
                                const std::filesystem::path& dynamics_file) {
  // Sequenced reads: a missing URDF is reported before a missing dynamics file.
  const std::string urdf = read_text(urdf_file, "URDF");
  const std::string dynamics = read_text(dynamics_file, "machine dynamics file");
  return parse(urdf, dynamics, urdf_file.string(), dynamics_file.string());
}

MachineModel MachineModel::load(const std::filesystem::path& urdf_file) {
  const auto dynamics = urdf_file.parent_path() / (urdf_file.stem().string() + "_dynamics.yaml");
  return load(urdf_file, dynamics);
}

MachineModel MachineModel::parse(const std::string& urdf_text, const std::string& dynamics_yaml,
                                 const std::string& urdf_name, const std::string& dynamics_name) {
  // urdfdom reports its parse errors through console_bridge only; we can name the file, not the
  // line, so the structural checks below name the joint wherever it is our rule that fails.
  urdf::ModelInterfaceSharedPtr urdf = urdf::parseURDF(urdf_text);
  if (!urdf) throw InputError(urdf_name + ": not a valid URDF (urdfdom could not parse it)");

  MachineModel m;
  m.source_ = urdf_name;
  if (!urdf->getLink("base")) throw InputError(urdf_name + ": link 'base': missing");
  m.parents_[0] = MachineLink::kBase;

  for (const ExpectedJoint& e : kExpected) {
    const std::string jname(e.joint);
    const auto joint = urdf->getJoint(jname);
    if (!joint) throw InputError(urdf_name + ": joint '" + jname + "': missing");
    if (joint->type != e.type) {
      throw InputError(urdf_name + ": joint '" + jname + "': must be " + type_name(e.type) +
                       " (got " + type_name(joint->type) + ")");
    }
    if (joint->parent_link_name != name(e.parent) || joint->child_link_name != name(e.link)) {
      throw InputError(urdf_name + ": joint '" + jname + "': must connect '" +
                       std::string(name(e.parent)) + "' -> '" + std::string(name(e.link)) +
                       "' (got '" + joint->parent_link_name + "' -> '" + joint->child_link_name +
                       "')");
    }
    JointInfo& info = m.joints_[index(e.link)];
    info.origin = to_transform(joint->parent_to_joint_origin_transform);
    if (e.type == urdf::Joint::FIXED) {
      info.kind = JointInfo::Kind::kFixed;
    } else {
      const Vector3 axis(joint->axis.x, joint->axis.y, joint->axis.z);
      if (!(axis.norm() > 1e-9)) throw InputError(urdf_name + ": joint '" + jname + "': zero axis");
      info.axis = axis.normalized();
      info.kind = e.type == urdf::Joint::PRISMATIC ? JointInfo::Kind::kPrismatic
                                                   : JointInfo::Kind::kRevolute;
      if (!joint->limits) throw InputError(urdf_name + ": joint '" + jname + "': no <limit>");
      const auto& lim = *joint->limits;
      if (!(lim.velocity > 0.0)) {
        throw InputError(urdf_name + ": joint '" + jname + "': limit velocity must be > 0 (got " +
                         fmt(lim.velocity) + ")");
      }
      if (e.type != urdf::Joint::CONTINUOUS && !(lim.upper > lim.lower)) {
        throw InputError(urdf_name + ": joint '" + jname + "': limit upper must be > lower (got " +
                         fmt(lim.lower) + ".." + fmt(lim.upper) + ")");
      }
      if (const auto arm = arm_joint_of(e.link)) {
        JointLimit& jl = m.limits_[index(*arm)];
        jl.continuous = e.type == urdf::Joint::CONTINUOUS;
        jl.lower = jl.continuous ? -M_PI : lim.lower;
        jl.upper = jl.continuous ? M_PI : lim.upper;
        jl.max_velocity = lim.velocity;
      } else {  // a jaw: the half opening
        if (lim.lower != 0.0) {
          throw InputError(urdf_name + ": joint '" + jname + "': jaw lower limit must be 0 (got " +
                           fmt(lim.lower) + ")");
        }
        m.grapple_.max_opening += lim.upper;
        m.grapple_.jaw_speed = m.grapple_.jaw_speed == 0.0
                                   ? lim.velocity
                                   : std::min(m.grapple_.jaw_speed, lim.velocity);
      }
    }
    m.parents_[index(e.link)] = e.parent;
  }

  for (std::size_t i = 0; i < kMachineLinkCount; ++i) {
    const auto link = urdf->getLink(std::string(kMachineLinkNames[i]));
    if (!link)
      throw InputError(urdf_name + ": link '" + std::string(kMachineLinkNames[i]) + "': missing");
    if (link->inertial) m.masses_[i] = link->inertial->mass;
    for (const auto& collision : link->collision_array) {
      if (!collision || !collision->geometry) continue;
      const Transform t = to_transform(collision->origin);
      const auto& g = *collision->geometry;
      LinkCollision lc;
      lc.link = static_cast<MachineLink>(i);
      if (g.type == urdf::Geometry::BOX) {
        const auto& box = static_cast<const urdf::Box&>(g);
        lc.polytope = box_polytope(t, Vector3(box.dim.x, box.dim.y, box.dim.z));
      } else if (g.type == urdf::Geometry::CYLINDER) {
        const auto& cyl = static_cast<const urdf::Cylinder&>(g);
        lc.polytope = cylinder_polytope(t, cyl.radius, cyl.length);
      } else {
        throw InputError(urdf_name + ": link '" + link->name +
                         "': collision geometry must be a box or a cylinder");
      }
      m.collisions_.push_back(std::move(lc));
    }
  }
  for (MachineLink jaw : {MachineLink::kJawLeft, MachineLink::kJawRight, MachineLink::kGrapple}) {
    const bool has = std::any_of(m.collisions_.begin(), m.collisions_.end(),
                                 [&](const LinkCollision& c) { return c.link == jaw; });
    if (!has)
      throw InputError(urdf_name + ": link '" + std::string(name(jaw)) +
                       "': no collision geometry");
  }
  m.grapple_.mass = m.masses_[index(MachineLink::kGrapple)] +
                    m.masses_[index(MachineLink::kJawLeft)] +
                    m.masses_[index(MachineLink::kJawRight)];
  for (MachineLink s : {MachineLink::kLidarLeft, MachineLink::kLidarRight}) {
    m.sensors_.push_back({std::string(name(s)), s, m.joints_[index(s)].origin});
  }

  // ---- dynamics YAML ----
  YAML::Node root;
  try {
    root = YAML::Load(dynamics_yaml);
  } catch (const YAML::Exception& e) {
    throw InputError(dynamics_name + ": malformed YAML: " + e.what());
  }
  if (!root.IsMap())
    throw InputError(dynamics_name + ": must be a map with 'joints' and 'grapple'");
  reject_unknown_keys(root, {"joints", "grapple"}, dynamics_name, "");
  const YAML::Node joints = root["joints"];
  if (!joints || !joints.IsMap())
    throw InputError(dynamics_name + ": joints: missing or not a map");
  std::set<std::string> joint_keys(kJointNames.begin(), kJointNames.end());
  reject_unknown_keys(joints, joint_keys, dynamics_name, "joints.");
  for (std::size_t i = 0; i < kJointCount; ++i) {
    const std::string jname(kJointNames[i]);
    const std::string path = "joints." + jname;
    const YAML::Node j = joints[jname];
    if (!j || !j.IsMap()) throw InputError(dynamics_name + ": " + path + ": missing");
    reject_unknown_keys(j, {"max_acceleration", "time_constant_s"}, dynamics_name, path + ".");
    m.limits_[i].max_acceleration = yaml_number(j, "max_acceleration", dynamics_name, path);
    m.dynamics_[i].time_constant_s = yaml_number(j, "time_constant_s", dynamics_name, path);
  }
  const YAML::Node grapple = root["grapple"];
  if (!grapple || !grapple.IsMap())
    throw InputError(dynamics_name + ": grapple: missing or not a map");
  reject_unknown_keys(grapple, {"cylinder_area_m2", "max_closing_pressure_pa"}, dynamics_name,
                      "grapple.");
  m.grapple_.cylinder_area_m2 = yaml_number(grapple, "cylinder_area_m2", dynamics_name, "grapple");
  m.grapple_.max_closing_pressure =
      yaml_number(grapple, "max_closing_pressure_pa", dynamics_name, "grapple");
  return m;
}

Transform MachineModel::joint_transform(MachineLink link, double value) const {
  if (link == MachineLink::kBase) return Transform::Identity();
  const JointInfo& j = joints_[index(link)];
  switch (j.kind) {
    case JointInfo::Kind::kFixed:
      return j.origin;
    case JointInfo::Kind::kRevolute:
      return j.origin * Transform(Eigen::AngleAxisd(value, j.axis));
    case JointInfo::Kind::kPrismatic:
      return j.origin * Transform(Eigen::Translation3d(value * j.axis));
  }
  return j.origin;
}

LinkPoses MachineModel::forward_kinematics(const JointVector& q, double opening) const {
  const double half = 0.5 * std::clamp(opening, 0.0, grapple_.max_opening);
  LinkPoses poses;
  poses[0] = Transform::Identity();
  // Tree order: every parent precedes its child, so one pass suffices.
  for (std::size_t i = 1; i < kMachineLinkCount; ++i) {
    const auto link = static_cast<MachineLink>(i);
    double value = 0.0;
    if (const auto arm = arm_joint_of(link)) {
      value = q[index(*arm)];
    } else if (link == MachineLink::kJawLeft || link == MachineLink::kJawRight) {
      value = half;
    }
    poses[i] = poses[index(parents_[i])] * joint_transform(link, value);
  }
  return poses;
}

Transform MachineModel::base_T_link(const JointVector& q, MachineLink link, double opening) const {
  DRYSTONE_DEMAND(index(link) < kMachineLinkCount, "unknown machine link");
  return forward_kinematics(q, opening)[index(link)];
}

Transform MachineModel::base_T_grapple(const JointVector& q) const {
  return base_T_link(q, MachineLink::kGrapple);
}

JawGeometry MachineModel::jaws(double opening) const {
  JawGeometry g;
  g.opening = std::clamp(opening, 0.0, grapple_.max_opening);
  g.grapple_T_jaw_left = joint_transform(MachineLink::kJawLeft, 0.5 * g.opening);
  g.grapple_T_jaw_right = joint_transform(MachineLink::kJawRight, 0.5 * g.opening);
  for (const auto& c : collisions_) {
    if (c.link == MachineLink::kJawLeft) {
      const auto p = c.polytope.transformed(g.grapple_T_jaw_left);
      g.left.vertices.insert(g.left.vertices.end(), p.vertices.begin(), p.vertices.end());
    } else if (c.link == MachineLink::kJawRight) {
      const auto p = c.polytope.transformed(g.grapple_T_jaw_right);
      g.right.vertices.insert(g.right.vertices.end(), p.vertices.begin(), p.vertices.end());
    }
  }
  const Aabb box = bounding_box(g.left.vertices);
  g.depth = box.size().z();
  g.width = box.size().x();
  g.left_inner_normal =
      -(g.grapple_T_jaw_left.linear() * joints_[index(MachineLink::kJawLeft)].axis);
  g.right_inner_normal =
      -(g.grapple_T_jaw_right.linear() * joints_[index(MachineLink::kJawRight)].axis);
  return g;
}

std::vector<ConvexPolytope> MachineModel::grapple_collision(double opening) const {
  std::vector<ConvexPolytope> out;
  for (const auto& c : collisions_) {
    if (c.link == MachineLink::kGrapple) out.push_back(c.polytope);
  }
  JawGeometry g = jaws(opening);
  out.push_back(std::move(g.left));
  out.push_back(std::move(g.right));
  return out;
}

std::vector<LinkCollision> MachineModel::posed_collisions(const JointVector& q,
                                                          double opening) const {
  const LinkPoses poses = forward_kinematics(q, opening);
  std::vector<LinkCollision> out;
  out.reserve(collisions_.size());
  for (const auto& c : collisions_) {
    out.push_back({c.link, c.polytope.transformed(poses[index(c.link)])});
  }
  return out;
}

Transform MachineModel::base_T_sensor(const SensorMount& mount, double slew) const {
  return joint_transform(MachineLink::kCabin, slew) * mount.cabin_T_sensor;
}

std::filesystem::path default_machine_urdf_path() {
  // This file is model/src/machine_model.cpp; the shipped URDF is config/machine/heap.urdf.
  return std::filesystem::path(__FILE__).parent_path().parent_path().parent_path() / "config" /
         "machine" / "heap.urdf";
}

}  // namespace drystone::model
