#pragma once
/// @file machine_model.hpp
/// The HEAP-like excavator's machine model: kinematics, limits, jaw and collision geometry and
/// sensor mounts, loaded from a flattened URDF (config/machine/heap.urdf) plus a small YAML of the
/// joint dynamics URDF cannot express (config/machine/heap_dynamics.yaml: acceleration limits,
/// hydraulic lag time constants, grapple cylinder area).
///
/// Used by the planner (FK/IK, grasps, collision checks), perception (self-filter), the simulator
/// and the HAL (limits). Depends on nothing but Eigen.
///
/// Frames: `base` = undercarriage frame on the ground under the slew axis (x forward, z up);
/// every pose returned is `base_T_<frame>` unless named otherwise. Units: SI; revolute joints rad,
/// the telescope and the jaws m.
///
/// Grapple frame (link `grapple`): origin at the jaw closing centre (midway between the jaws'
/// inner faces, half-way down the jaw depth); z along the approach direction (from the rotator
/// towards the jaw tips); y across the jaws (the left jaw's inner face at y = +opening/2, the
/// right one's at -opening/2); x = y x z, along the jaw width. The jaws close parallel along y.
///
/// Errors: a missing or malformed URDF/YAML, a missing joint or link, a joint of the wrong type, a
/// non-positive limit, or a broken chain throws drystone::InputError naming the file and the
/// joint/field. Programmer errors (unknown link index) are DRYSTONE_DEMANDs.
/// Thread-safety: a MachineModel is immutable after loading; concurrent const use is safe.

#include "drystone/model/errors.hpp"
#include "drystone/model/geometry.hpp"
#include "drystone/model/joints.hpp"

#include <array>
#include <cstddef>
#include <filesystem>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

namespace drystone::model {

/// Links of the machine in tree order (every link's parent comes before it).
enum class MachineLink : std::size_t {
  kBase = 0,
  kCabin,
  kBoom,
  kDipper,
  kTelescope,
  kGrapplePitch,
  kGrappleRoll,
  kGrappleYaw,
  kGrapple,
  kJawLeft,
  kJawRight,
  kLidarLeft,
  kLidarRight,
};
inline constexpr std::size_t kMachineLinkCount = 13;
/// URDF link names, indexed by MachineLink.
inline constexpr std::array<std::string_view, kMachineLinkCount> kMachineLinkNames = {
    "base",          "cabin",        "boom",        "dipper",  "telescope",
    "grapple_pitch", "grapple_roll", "grapple_yaw", "grapple", "jaw_left",
    "jaw_right",     "lidar_left",   "lidar_right"};
constexpr std::size_t index(MachineLink link) {
  return static_cast<std::size_t>(link);
}
constexpr std::string_view name(MachineLink link) {
  return kMachineLinkNames[index(link)];
}

/// base_T_link for every MachineLink, indexed by index(MachineLink).
using LinkPoses = std::array<Transform, kMachineLinkCount>;

/// A convex polytope given by its vertices (the convex hull of them), in the frame its owner
/// names. Boxes have 8 vertices, cylinders 2 x 12.
struct ConvexPolytope {
  std::vector<Vector3> vertices;
  /// The polytope with every vertex mapped through `transform`.
  ConvexPolytope transformed(const Transform& transform) const;
};

/// One coarse collision solid of a link, in that link's frame.
struct LinkCollision {
  MachineLink link{MachineLink::kBase};
  ConvexPolytope polytope;  ///< vertices in the link frame
};

/// The two jaws at one opening, in the grapple frame.
struct JawGeometry {
  double opening{0.0};  ///< m, gap between the inner faces
  Transform grapple_T_jaw_left{Transform::Identity()};
  Transform grapple_T_jaw_right{Transform::Identity()};
  ConvexPolytope left;                           ///< grapple frame
  ConvexPolytope right;                          ///< grapple frame
  Vector3 left_inner_normal{-Vector3::UnitY()};  ///< unit, grapple frame, pointing into the gap
  Vector3 right_inner_normal{Vector3::UnitY()};
  double depth{0.0};  ///< m, jaw extent along the grapple z axis
  double width{0.0};  ///< m, jaw extent along the grapple x axis
};

/// A sensor mount: a fixed frame on the cabin.
struct SensorMount {
  std::string name;  ///< the URDF link name, e.g. "lidar_left"
  MachineLink link{MachineLink::kLidarLeft};
  Transform cabin_T_sensor{Transform::Identity()};
};

/// Per-joint dynamics beyond the URDF (heap_dynamics.yaml).
struct JointDynamics {
  double time_constant_s{0.1};  ///< first-order lag of the joint velocity, s (> 0)
};

struct GrappleSpec {
  double max_opening{0.0};           ///< m, sum of the two jaw joints' upper limits
  double jaw_speed{0.0};             ///< m/s, per jaw (the opening changes at twice this)
  double cylinder_area_m2{0.0};      ///< closing force per jaw = pressure x area, N
  double max_closing_pressure{0.0};  ///< Pa
  double mass{0.0};                  ///< kg, grapple body with both jaws
};

class MachineModel {
 public:
  /// Loads the URDF and the dynamics YAML. Throws InputError (see the file comment).
  static MachineModel load(const std::filesystem::path& urdf_file,
                           const std::filesystem::path& dynamics_file);
  /// Same with the dynamics file beside the URDF: `<dir>/<stem>_dynamics.yaml`.
  static MachineModel load(const std::filesystem::path& urdf_file);
  /// From text (tests); names appear in error messages in place of file names.
  static MachineModel parse(const std::string& urdf_text, const std::string& dynamics_yaml,
                            const std::string& urdf_name = "<urdf>",
                            const std::string& dynamics_name = "<dynamics>");

  /// Joint limits: positions and velocities from the URDF, accelerations from the YAML.
  const JointLimits& joint_limits() const { return limits_; }
  const JointLimit& joint_limit(JointId id) const { return limits_[index(id)]; }
  const std::array<JointDynamics, kJointCount>& joint_dynamics() const { return dynamics_; }
  const GrappleSpec& grapple() const { return grapple_; }
  /// Mass of a link from its URDF inertial (0 if none), kg.
  double link_mass(MachineLink link) const { return masses_[index(link)]; }

  // ---- kinematics ----
  /// base_T_link of every link for joint positions q; the jaws at `opening` (m, clamped to
  /// [0, max_opening]). Joint positions are not clamped to their limits (callers check).
  LinkPoses forward_kinematics(const JointVector& q, double opening = 0.0) const;
  Transform base_T_link(const JointVector& q, MachineLink link, double opening = 0.0) const;
  /// base_T_grapple: the grapple frame (see the file comment).
  Transform base_T_grapple(const JointVector& q) const;
  /// parent_T_child of the joint above `link` at joint value `value` (rad or m; ignored for fixed
  /// joints). For the base: identity.
  Transform joint_transform(MachineLink link, double value) const;
  /// The parent link (the base is its own parent).
  MachineLink parent(MachineLink link) const { return parents_[index(link)]; }

  // ---- geometry ----
  /// Jaw poses and polytopes at `opening` (m, clamped to [0, max_opening]), grapple frame.
  JawGeometry jaws(double opening) const;
  /// Grapple collision polytopes (housing and both jaws) in the grapple frame at `opening`.
  std::vector<ConvexPolytope> grapple_collision(double opening) const;
  /// Coarse collision solids of every link (cabin, base and the arm links, jaws included) in
  /// their link frames, from the URDF's collision boxes/cylinders. Jaws are at their own frames;
  /// place them with forward_kinematics(q, opening).
  const std::vector<LinkCollision>& link_collisions() const { return collisions_; }
  /// Every link collision solid posed in the base frame for q and opening.
  std::vector<LinkCollision> posed_collisions(const JointVector& q, double opening) const;

  /// The two VLP-16 mounts ("lidar_left": horizontal, "lidar_right": spin axis along cabin x).
  const std::vector<SensorMount>& sensor_mounts() const { return sensors_; }
  /// base_T_sensor for a mount at cabin slew angle `slew` (rad).
  Transform base_T_sensor(const SensorMount& mount, double slew) const;

  const std::string& source() const { return source_; }

 private:
  struct JointInfo {
    Transform origin{Transform::Identity()};  // parent_T_joint frame
    Vector3 axis{Vector3::UnitZ()};
    enum class Kind { kFixed, kRevolute, kPrismatic } kind{Kind::kFixed};
  };
  std::string source_;
  JointLimits limits_{};
  std::array<JointDynamics, kJointCount> dynamics_{};
  GrappleSpec grapple_{};
  std::array<MachineLink, kMachineLinkCount> parents_{};
  std::array<JointInfo, kMachineLinkCount> joints_{};  // joint above each link
  std::array<double, kMachineLinkCount> masses_{};
  std::vector<LinkCollision> collisions_;
  std::vector<SensorMount> sensors_;
};

/// Path of the shipped URDF in the source tree (config/machine/heap.urdf), compiled in.
std::filesystem::path default_machine_urdf_path();

}  // namespace drystone::model
