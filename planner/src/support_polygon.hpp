#pragma once
// Static support tests shared by the placement planner (a candidate's centre of mass over its
// contact polygon) and the grasp planner's flip advice (a stone laid on another face). Internal
// to planner/. Pure functions, thread-safe.

#include <Eigen/Core>

#include <algorithm>
#include <vector>

namespace drystone::planner::detail {

// Signed distance of point q inside the convex polygon (counter-clockwise), negative outside.
inline double inside_margin(const std::vector<Eigen::Vector2d>& polygon, const Eigen::Vector2d& q) {
  if (polygon.size() < 3) return -1e300;
  double margin = 1e300;
  for (std::size_t i = 0; i < polygon.size(); ++i) {
    const Eigen::Vector2d a = polygon[i], b = polygon[(i + 1) % polygon.size()];
    const Eigen::Vector2d edge = b - a;
    const double length = edge.norm();
    if (length < 1e-12) continue;
    // Left of a->b is inside for a counter-clockwise polygon.
    margin = std::min(margin, (edge.x() * (q.y() - a.y()) - edge.y() * (q.x() - a.x())) / length);
  }
  return margin;
}

// Andrew's monotone chain: convex hull, counter-clockwise.
inline std::vector<Eigen::Vector2d> convex_hull_2d(std::vector<Eigen::Vector2d> points) {
  std::sort(points.begin(), points.end(), [](const auto& a, const auto& b) {
    return a.x() < b.x() || (a.x() == b.x() && a.y() < b.y());
  });
  if (points.size() < 3) return points;
  auto cross = [](const Eigen::Vector2d& o, const Eigen::Vector2d& a, const Eigen::Vector2d& b) {
    return (a.x() - o.x()) * (b.y() - o.y()) - (a.y() - o.y()) * (b.x() - o.x());
  };
  std::vector<Eigen::Vector2d> hull(2 * points.size());
  std::size_t k = 0;
  for (const auto& p : points) {
    while (k >= 2 && cross(hull[k - 2], hull[k - 1], p) <= 0) --k;
    hull[k++] = p;
  }
  for (std::size_t i = points.size() - 1, t = k + 1; i-- > 0;) {
    while (k >= t && cross(hull[k - 2], hull[k - 1], points[i]) <= 0) --k;
    hull[k++] = points[i];
  }
  hull.resize(k - 1);
  return hull;
}

}  // namespace drystone::planner::detail
