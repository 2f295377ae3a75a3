#include "drystone/tasks/services.hpp"

#include <algorithm>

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
