#pragma once
/// @file joints.hpp
/// The arm joints of the HEAP-like excavator: one vocabulary shared by the machine model (URDF,
/// kinematics), the CAN protocol, the HAL, the simulator and the planners.
///
/// Units: revolute joints in rad, rad/s, rad/s^2; the telescope (prismatic) in m, m/s, m/s^2.

#include <array>
#include <cmath>
#include <cstddef>
#include <optional>
#include <string_view>

namespace drystone::model {

/// Arm joints in kinematic order from the undercarriage to the grapple.
enum class JointId : std::size_t {
  kCabinSlew = 0,   ///< cabin turn about the base z axis (continuous)
  kBoom,            ///< boom pitch
  kDipper,          ///< dipper (stick) pitch
  kTelescope,       ///< telescopic dipper extension (prismatic, m)
  kGrapplePitch,    ///< grapple pitch
  kGrappleRoll,     ///< grapple roll
  kGrappleYaw,      ///< grapple rotator (continuous)
};

inline constexpr std::size_t kJointCount = 7;

/// URDF joint names, indexed by JointId.
inline constexpr std::array<std::string_view, kJointCount> kJointNames = {
    "cabin_slew", "boom", "dipper", "telescope", "grapple_pitch", "grapple_roll", "grapple_yaw"};

constexpr std::size_t index(JointId id) { return static_cast<std::size_t>(id); }
constexpr std::string_view name(JointId id) { return kJointNames[index(id)]; }

/// Looks up a joint by its URDF name.
constexpr std::optional<JointId> joint_from_name(std::string_view joint_name) {
  for (std::size_t i = 0; i < kJointCount; ++i) {
    if (kJointNames[i] == joint_name) return static_cast<JointId>(i);
  }
  return std::nullopt;
}

constexpr bool is_prismatic(JointId id) { return id == JointId::kTelescope; }
/// The joints that turn without end (cabin slew, rotator): their angles a turn apart are the
/// same pose.
constexpr bool is_continuous(JointId id) {
  return id == JointId::kCabinSlew || id == JointId::kGrappleYaw;
}

/// Motion limits of one joint. For a continuous joint lower/upper are ignored.
struct JointLimit {
  double lower{0.0};             ///< rad or m
  double upper{0.0};             ///< rad or m
  double max_velocity{0.0};      ///< rad/s or m/s, > 0
  double max_acceleration{0.0};  ///< rad/s^2 or m/s^2, > 0
  bool continuous{false};

  constexpr bool within(double position) const {
    return continuous || (position >= lower && position <= upper);
  }
};

using JointLimits = std::array<JointLimit, kJointCount>;
using JointVector = std::array<double, kJointCount>;

/// `q` with each continuous joint moved by whole turns to within half a turn of `reference`:
/// the same pose, written next to it (a path unwrapped point by point does not turn the cabin
/// round where its angles were written a turn apart).
inline JointVector unwrapped_near(const JointVector& reference, JointVector q) {
  for (std::size_t j = 0; j < kJointCount; ++j)
    if (is_continuous(static_cast<JointId>(j)))
      q[j] = reference[j] + std::remainder(q[j] - reference[j], 2.0 * M_PI);
  return q;
}

}  // namespace drystone::model
