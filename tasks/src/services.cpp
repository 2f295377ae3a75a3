#include "drystone/tasks/services.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

#include "drystone/model/assert.hpp"

namespace drystone::tasks {

model::JointVector Trajectory::sample(double t_s) const {
  DRYSTONE_DEMAND(!points.empty(), "sampling an empty trajectory");
  if (t_s <= points.front().t_s) return points.front().position;
  if (t_s >= points.back().t_s) return points.back().position;
  const auto hi = std::upper_bound(points.begin(), points.end(), t_s,
                                   [](double t, const TrajectoryPoint& p) { return t < p.t_s; });
  const auto lo = hi - 1;
  const double span = hi->t_s - lo->t_s;
  const double a = span > 0.0 ? (t_s - lo->t_s) / span : 1.0;
  model::JointVector q{};
  for (std::size_t j = 0; j < q.size(); ++j)
    q[j] = lo->position[j] + a * (hi->position[j] - lo->position[j]);
  return q;
}

std::optional<double> Trajectory::guarded_remaining_at(const model::JointVector& q) const {
  if (!guarded_from_s || guarded_remaining_m.size() != points.size() || points.empty())
    return std::nullopt;
  // Slew (0) and rotator (6) are angles that may be written a turn away.
  const auto difference = [](const model::JointVector& a, const model::JointVector& b) {
    Eigen::Matrix<double, model::kJointCount, 1> d;
    for (std::size_t j = 0; j < model::kJointCount; ++j) {
      d[static_cast<Eigen::Index>(j)] = a[j] - b[j];
      if (j == 0 || j == 6)
        d[static_cast<Eigen::Index>(j)] = std::remainder(a[j] - b[j], 2.0 * M_PI);
    }
    return d;
  };
  std::optional<double> best_remaining;
  double best_distance = std::numeric_limits<double>::infinity();
  std::size_t first = 0;
  while (first < points.size() && points[first].t_s < *guarded_from_s - 1e-9) ++first;
  for (std::size_t k = first; k < points.size(); ++k) {
    // The segment from point k to k+1 (or point k alone at the end): the nearest point on it.
    const auto to_q = difference(q, points[k].position);
    double a = 0.0;
    if (k + 1 < points.size()) {
      const auto along = difference(points[k + 1].position, points[k].position);
      const double length2 = along.squaredNorm();
      if (length2 > 0.0) a = std::clamp(to_q.dot(along) / length2, 0.0, 1.0);
      const double distance = (to_q - a * along).norm();
      if (distance < best_distance) {
        best_distance = distance;
        best_remaining =
            guarded_remaining_m[k] + a * (guarded_remaining_m[k + 1] - guarded_remaining_m[k]);
      }
    } else if (to_q.norm() < best_distance) {
      best_distance = to_q.norm();
      best_remaining = guarded_remaining_m[k];
    }
  }
  return best_remaining;
}

std::string_view to_string(ServiceStatus status) {
  switch (status) {
    case ServiceStatus::kOk:
      return "ok";
    case ServiceStatus::kNeedsFlip:
      return "needs_flip";
    case ServiceStatus::kNoSolution:
      return "no_solution";
    case ServiceStatus::kEmpty:
      return "empty";
    case ServiceStatus::kUnreachable:
      return "unreachable";
    case ServiceStatus::kNotFound:
      return "not_found";
    case ServiceStatus::kCancelled:
      return "cancelled";
    case ServiceStatus::kFailed:
      return "failed";
  }
  return "?";
}

}  // namespace drystone::tasks
