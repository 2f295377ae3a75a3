#pragma once
/// @file machine_pose.hpp
/// The GNSS/IMU-fused cabin pose in the site frame (ENU, z up, REP-103/105) and machine status.

#include <cstdint>
#include <string_view>

#include <Eigen/Geometry>

#include "drystone/hal/time.hpp"

namespace drystone::hal {

enum class GnssFix { kNoFix = 0, kSingle = 1, kFloat = 2, kRtkFixed = 3 };

struct MachinePose {
  Time stamp{0};
  /// Transform from the cabin frame to the site frame (site_T_cabin).
  Eigen::Isometry3d cabin_in_site{Eigen::Isometry3d::Identity()};
  GnssFix fix{GnssFix::kNoFix};
  bool valid{false};  ///< source reports a valid solution and the data is fresh
};

/// Pose source interface. Implementations: HeapCanDriver, MockPose. Not thread-safe.
class PoseSource {
 public:
  virtual ~PoseSource() = default;
  virtual MachinePose machine_pose() const = 0;
};

enum class MachineMode { kOff = 0, kManual = 1, kRemoteReady = 2, kRemoteActive = 3, kFault = 4 };

/// What the machine reports about itself (MACHINE_STATUS).
struct MachineStatus {
  Time stamp{0};
  bool estop_active{false};
  bool pilot_pressure_enabled{false};
  bool controller_timeout{false};  ///< machine-side deadman tripped: arm holds, grapple keeps grip
  MachineMode mode{MachineMode::kOff};
  std::uint8_t fault_code{0};
  double system_pressure{0.0};  ///< Pa
  bool valid{false};
};

}  // namespace drystone::hal
