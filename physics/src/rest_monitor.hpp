#pragma once
// Internal: the windowed rest test shared by PhysicsWorld::run_until_rest and the settle check.

#include "drystone/physics/world.hpp"

#include <algorithm>
#include <span>
#include <vector>

namespace drystone::physics::detail {

// At rest = no watched body drifted further from its pose at the start of the current window than
// speed * window, for a whole window. Any larger drift restarts the window from the current poses.
class RestMonitor {
 public:
  RestMonitor(double linear_speed_m_s, double angular_speed_rad_s, double window_s, double step_s)
      : window_(std::max(window_s, step_s)),
        step_(step_s),
        max_translation_(linear_speed_m_s * window_),
        max_rotation_(angular_speed_rad_s * window_) {}

  void reset(const PhysicsWorld& world, std::span<const BodyId> bodies) {
    anchor_.clear();
    for (BodyId id : bodies) anchor_.push_back(world.pose(id));
    quiet_since_ = world.time_s();
  }

  // Call after each step; true once the window is complete.
  bool update(const PhysicsWorld& world, std::span<const BodyId> bodies) {
    for (std::size_t i = 0; i < bodies.size(); ++i) {
      const Transform p = world.pose(bodies[i]);
      if ((p.translation() - anchor_[i].translation()).norm() > max_translation_ ||
          model::rotation_angle_between(p, anchor_[i]) > max_rotation_) {
        reset(world, bodies);
        return false;
      }
    }
    return world.time_s() - quiet_since_ >= window_ - 0.5 * step_;
  }

  double quiet_since_s() const { return quiet_since_; }

 private:
  double window_;
  double step_;
  double max_translation_;
  double max_rotation_;
  std::vector<Transform> anchor_;
  double quiet_since_{0.0};
};

}  // namespace drystone::physics::detail
