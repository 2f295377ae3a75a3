#pragma once
/// @file grapple.hpp
/// The two-jaw grapple: opening, closing pressure, open/close/hold commands, "holding" feedback.
///
/// Safe state: the grapple keeps its grip. Hold means "keep the current jaw state and grip".

#include <string_view>

#include <Eigen/Core>

#include "drystone/hal/arm.hpp"
#include "drystone/hal/time.hpp"

namespace drystone::hal {

enum class GrappleMode { kHold = 0, kOpen = 1, kClose = 2 };

std::string_view to_string(GrappleMode mode);

struct GrappleCommand {
  GrappleMode mode{GrappleMode::kHold};
  double target_opening{0.0};    ///< m, jaw tip distance to reach when opening
  double closing_pressure{0.0};  ///< Pa, cylinder pressure to close with
};

struct GrappleState {
  Time stamp{0};
  double opening{0.0};   ///< m, jaw tip distance
  double pressure{0.0};  ///< Pa, measured closing pressure
  bool holding{false};   ///< both jaws in contact with an object under closing pressure
  GrappleMode active_mode{GrappleMode::kHold};
  bool valid{false};
  /// Wrist force sensor (GRAPPLE_LOAD): the force that what the jaws hold, and whatever that
  /// touches, exerts on the grapple, N, in the grapple frame, the grapple's own weight
  /// compensated. A held stone in free air reads its weight; a support it reaches unloads it.
  /// Resolution 1 N. Zero with empty jaws in free air.
  Eigen::Vector3d load_N{Eigen::Vector3d::Zero()};
  bool load_valid{false};  ///< GRAPPLE_LOAD fresh
};

struct GrappleLimits {
  double max_opening{1.6};            ///< m
  double max_closing_pressure{35e6};  ///< Pa
};

/// Grapple interface. Implementations: HeapCanDriver, MockGrapple. Not thread-safe.
class Grapple {
 public:
  virtual ~Grapple() = default;
  virtual GrappleState grapple_state() const = 0;
  [[nodiscard]] virtual CommandStatus command_grapple(const GrappleCommand& command, Time now) = 0;
};

}  // namespace drystone::hal
