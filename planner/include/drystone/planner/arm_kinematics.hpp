#pragma once
/// @file arm_kinematics.hpp
/// Closed-form inverse kinematics of the HEAP-like arm for a grapple pose (paper 3.4).
///
/// The chain (config/machine/heap.urdf): cabin slew about the base z axis; boom, dipper and
/// telescope moving the grapple-pitch axis in one vertical plane of the cabin (offset sideways by
/// the boom foot's y); grapple pitch about the same horizontal axis; grapple roll about the pitch
/// link's x; rotator (yaw) about the approach axis. The approach axis z of the grapple therefore
/// fixes slew (two branches: reaching forward or back over the cabin), roll and the total pitch
/// angle; the pitch-axis position in the arm plane is a planar boom-dipper problem whose link
/// length is 'dipper + telescope'. The telescope is the one redundant joint (7 joints, 6-DoF
/// pose): solutions are enumerated on a telescope grid (plus the seed's telescope value, so that
/// consecutive solutions along a straight line keep it).
///
/// Criterion for the best solution: the smallest time-like distance to a seed configuration,
/// cost = max_i |q_i - seed_i| / v_max,i + 0.1 * sum_i |q_i - seed_i| / v_max,i (s), i.e. the
/// solution the arm reaches soonest from the seed. Continuous joints (slew, rotator) are unwrapped
/// to the representative nearest the seed.
///
/// Frames: poses are base_T_grapple (machine base frame, see machine_model.hpp). Units SI (m, rad).
/// Errors: the constructor throws InputError when the machine model is not of the HEAP form (its
/// joint frames are checked against a closed-form forward kinematics at random configurations).
/// Thread-safety: immutable after construction; all const methods may be called concurrently.

#include "drystone/model/geometry.hpp"
#include "drystone/model/joints.hpp"
#include "drystone/model/machine_model.hpp"

#include <optional>
#include <vector>

namespace drystone::planner {

struct IkSettings {
  std::size_t telescope_samples{19};  ///< grid over the telescope range (plus the seed's value)
  double limit_margin{1e-9};          ///< rad or m, solutions must be inside limits by this
};

struct IkSolution {
  model::JointVector q{};
  double cost{0.0};  ///< s, the time-like distance to the seed (see the file comment)
};

class ArmKinematics {
 public:
  explicit ArmKinematics(const model::MachineModel& machine, IkSettings settings = {});

  /// Every solution within the joint limits on the telescope grid, best (lowest cost) first;
  /// empty when the pose is outside the workspace. `seed` also picks the unwrapping of slew/yaw.
  std::vector<IkSolution> solve_all(const model::Transform& base_T_grapple,
                                    const model::JointVector& seed) const;
  /// Solutions with the telescope fixed at `telescope` (m); empty if none.
  std::vector<IkSolution> solve_with_telescope(const model::Transform& base_T_grapple,
                                               double telescope,
                                               const model::JointVector& seed) const;
  /// The best solution (lowest cost), or nullopt when unreachable.
  std::optional<model::JointVector> solve(const model::Transform& base_T_grapple,
                                          const model::JointVector& seed) const;

  /// base_T_grapple in closed form (equal to MachineModel::base_T_grapple to ~1e-12 m).
  model::Transform forward(const model::JointVector& q) const;
  /// Whether q is within every joint's position limits.
  bool within_limits(const model::JointVector& q) const;
  /// Time-like distance between two configurations (the IK cost, s).
  double cost(const model::JointVector& a, const model::JointVector& b) const;

  const model::MachineModel& machine() const { return *machine_; }

 private:
  const model::MachineModel* machine_;
  IkSettings settings_;
  model::JointLimits limits_{};
  // Closed-form chain constants, read from the model's joint frames.
  model::Vector3 cabin_offset_{};  // base -> slew joint
  model::Vector3 boom_foot_{};     // cabin frame
  double boom_offset_angle_{0.0};  // Ry angle of the boom joint frame
  double boom_length_{0.0};
  double dipper_length_{0.0};       // dipper joint -> telescope frame at 0 extension
  double pitch_offset_{0.0};        // telescope frame -> pitch joint along x
  double pitch_offset_angle_{0.0};  // Ry angle of the pitch joint frame
  double roll_offset_{0.0};         // pitch link -> roll joint along z
  double yaw_offset_{0.0};          // roll link -> rotator along z
  double grapple_offset_{0.0};      // rotator -> grapple frame along z
};

}  // namespace drystone::planner
