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

std::optional<Trajectory::PathPosition> Trajectory::nearest(const model::JointVector& q,
                                                            double from_s, double to_s) const {
  // The continuous joints (cabin slew, rotator) may be written a turn away.
  const auto difference = [](const model::JointVector& a, const model::JointVector& b) {
    Eigen::Matrix<double, model::kJointCount, 1> d;
    for (std::size_t j = 0; j < model::kJointCount; ++j) {
      const double dq = a[j] - b[j];
      d[static_cast<Eigen::Index>(j)] = model::is_continuous(static_cast<model::JointId>(j))
                                            ? std::remainder(dq, 2.0 * M_PI)
                                            : dq;
    }
    return d;
  };
  std::optional<PathPosition> best;
  double best_distance = std::numeric_limits<double>::infinity();
  for (std::size_t k = 0; k < points.size(); ++k) {
    if (points[k].t_s < from_s - 1e-9) continue;
    if (points[k].t_s > to_s + 1e-9) break;
    // The segment from point k to k+1 (or point k alone at the end): the nearest point on it.
    const auto to_q = difference(q, points[k].position);
    double a = 0.0, distance = to_q.norm();
    if (k + 1 < points.size() && points[k + 1].t_s <= to_s + 1e-9) {
      const auto along = difference(points[k + 1].position, points[k].position);
      const double length2 = along.squaredNorm();
      if (length2 > 0.0) a = std::clamp(to_q.dot(along) / length2, 0.0, 1.0);
      distance = (to_q - a * along).norm();
    }
    if (distance < best_distance) best_distance = distance, best = PathPosition{k, a};
  }
  return best;
}

std::vector<model::JointVector> Trajectory::path_back_from(const model::JointVector& q,
                                                           double from_s, double to_s) const {
  const auto at = nearest(q, from_s, to_s);
  if (!at) return {};
  std::vector<model::JointVector> back{q};
  // Point `index` lies behind q (q is on the segment after it); any point after it does not.
  // Each point is unwrapped on the continuous joints next to the one before: a path written a
  // turn away from q is the same way back, not a full turn of the cabin.
  for (std::size_t k = at->index + 1; k-- > 0;)
    back.push_back(model::unwrapped_near(back.back(), points[k].position));
  return back;
}

std::optional<double> Trajectory::guarded_remaining_at(const model::JointVector& q) const {
  if (!guarded_from_s || guarded_remaining_m.size() != points.size() || points.empty())
    return std::nullopt;
  const auto at = nearest(q, *guarded_from_s, std::numeric_limits<double>::infinity());
  if (!at) return std::nullopt;
  const std::size_t k = at->index;
  if (k + 1 >= points.size()) return guarded_remaining_m[k];
  return guarded_remaining_m[k] +
         at->fraction * (guarded_remaining_m[k + 1] - guarded_remaining_m[k]);
}

std::optional<Eigen::Quaterniond> Trajectory::site_R_grapple_at(const model::JointVector& q,
                                                                double from_s, double to_s) const {
  if (site_R_grapple.size() != points.size() || points.empty()) return std::nullopt;
  const auto at = nearest(q, from_s, to_s);
  if (!at) return std::nullopt;
  const std::size_t k = at->index;
  if (k + 1 >= points.size()) return site_R_grapple[k];
  return site_R_grapple[k].slerp(at->fraction, site_R_grapple[k + 1]);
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
