#pragma once
// gtest helpers for the grasp and motion planner tests: the dense trajectory check.
#include "grasp_scenes.hpp"

#include <gtest/gtest.h>

namespace drystone::planner::testing {

/// Dense check of a whole trajectory as the issue asks: samples so close in time that the
/// grapple frame moves at most `step_m` between them (bisection on the FK distance), every
/// sample checked with margin 0 in its segment's context and against the joint limits,
/// velocities and accelerations (with `slack` relative tolerance). Adds gtest failures.
inline std::size_t expect_trajectory_valid(const PlanningScene& scene, const Trajectory& trajectory,
                                           double step_m = 0.01, double slack = 1e-6) {
  const auto& m = scene.machine();
  const auto& limits = m.joint_limits();
  std::size_t checks = 0, failures = 0;
  for (std::size_t k = 0; k < trajectory.segments.size() && failures < 3; ++k) {
    const auto& seg = trajectory.segments[k];
    ArmQuery context = seg.context;
    context.margin = 0.0;
    const auto check_at = [&](double t) {
      const auto s = trajectory.sample(t);
      ArmQuery q = context;
      q.q = s.q;
      q.opening = (seg.duration > 0.0 && seg.spline.points.size() >= 2)
                      ? seg.opening0
                      : std::max(seg.opening0, seg.opening1);
      const auto r = scene.check(q);
      ++checks;
      if (r.collision) {
        ADD_FAILURE() << "segment " << k << " (" << seg.name << ") at t=" << t << ": " << r.what;
        ++failures;
      }
      for (std::size_t i = 0; i < model::kJointCount; ++i) {
        if (std::abs(s.qd[i]) > limits[i].max_velocity * (1.0 + slack) + 1e-9) {
          ADD_FAILURE() << seg.name << " t=" << t << " joint " << i << " velocity " << s.qd[i];
          ++failures;
        }
        if (std::abs(s.qdd[i]) > limits[i].max_acceleration * (1.0 + slack) + 1e-9) {
          ADD_FAILURE() << seg.name << " t=" << t << " joint " << i << " acceleration " << s.qdd[i];
          ++failures;
        }
      }
      return s;
    };
    const double t0 = seg.t0, t1 = seg.t0 + seg.duration;
    auto prev = check_at(t0);
    double t = t0;
    double dt = 0.01;
    while (t < t1 && failures < 3) {
      double next = std::min(t1, t + dt);
      // shrink until the grapple moves at most step_m
      for (int it = 0; it < 40; ++it) {
        const auto s = trajectory.sample(next);
        const double move =
            (m.base_T_grapple(s.q).translation() - m.base_T_grapple(prev.q).translation()).norm();
        if (move <= step_m) break;
        next = t + 0.5 * (next - t);
      }
      prev = check_at(next);
      dt = std::max(1e-4, 1.5 * (next - t));
      t = next;
    }
    if (k + 1 < trajectory.segments.size()) {
      // continuity between segments
      const auto end = trajectory.sample(t1 - 1e-12);
      const auto& nxt = trajectory.segments[k + 1];
      model::JointVector q0{}, d{}, dd{};
      nxt.spline.eval(0.0, q0, d, dd);
      for (std::size_t i = 0; i < model::kJointCount; ++i)
        EXPECT_NEAR(end.q[i], q0[i], 1e-6) << "jump between " << seg.name << " and " << nxt.name;
    }
  }
  return checks;
}

}  // namespace drystone::planner::testing
