#include "drystone/planner/wall_geometry.hpp"

#include "drystone/model/errors.hpp"

#include <algorithm>
#include <cmath>

namespace drystone::planner {

using model::Vector3;

WallGeometry::WallGeometry(const model::WallSpec& spec, const model::Heightfield& terrain) {
  if (spec.kind != model::WallSpec::Kind::kParametric) {
    throw InputError("wall: the geometric planner supports parametric (straight or polyline) walls only; "
                     "mesh target faces are accepted by the site file but cannot be planned yet");
  }
  points_ = spec.centreline_m;
  cumulative_.push_back(0.0);
  for (std::size_t i = 1; i < points_.size(); ++i) cumulative_.push_back(cumulative_.back() + (points_[i] - points_[i - 1]).norm());
  length_ = cumulative_.back();
  const Eigen::Vector2d middle = 0.5 * (points_.front() + points_.back());
  base_z_ = terrain.height_at(middle.x(), middle.y());  // same convention as model::build_target_wall
  height_ = spec.height_m;
  base_width_ = spec.base_width_m;
  top_width_ = spec.top_width_m;
}

double WallGeometry::half_width(double z) const {
  const double t = std::clamp((z - base_z_) / height_, 0.0, 1.0);
  return 0.5 * (base_width_ + (top_width_ - base_width_) * t);
}

WallCoordinates WallGeometry::to_wall(const Vector3& p) const {
  const Eigen::Vector2d q = p.head<2>();
  double best = 1e300;
  WallCoordinates out;
  out.z = p.z();
  for (std::size_t i = 0; i + 1 < points_.size(); ++i) {
    const Eigen::Vector2d a = points_[i], d = points_[i + 1] - points_[i];
    const double seg = d.norm();
    double t = (q - a).dot(d) / (seg * seg);
    // Only the first and last segments extend past their ends (u < 0, u > length).
    if (i > 0) t = std::max(t, 0.0);
    if (i + 2 < points_.size()) t = std::min(t, 1.0);
    const Eigen::Vector2d foot = a + t * d;
    const double dist = (q - foot).norm();
    if (dist < best) {
      best = dist;
      const Eigen::Vector2d left(-d.y() / seg, d.x() / seg);
      out.u = cumulative_[i] + t * seg;
      out.s = (q - foot).dot(left);
    }
  }
  return out;
}

namespace {
std::size_t segment_at(const std::vector<double>& cumulative, double u) {
  const auto it = std::upper_bound(cumulative.begin(), cumulative.end(), u);
  const auto index = static_cast<std::ptrdiff_t>(it - cumulative.begin()) - 1;
  return static_cast<std::size_t>(std::clamp<std::ptrdiff_t>(index, 0, std::ptrdiff_t(cumulative.size()) - 2));
}
}  // namespace

Vector3 WallGeometry::tangent(double u) const {
  const auto i = segment_at(cumulative_, u);
  const Eigen::Vector2d d = (points_[i + 1] - points_[i]).normalized();
  return {d.x(), d.y(), 0.0};
}

Vector3 WallGeometry::left_normal(double u) const {
  const Vector3 t = tangent(u);
  return {-t.y(), t.x(), 0.0};
}

Vector3 WallGeometry::centre(double u) const {
  const auto i = segment_at(cumulative_, u);
  const double seg = cumulative_[i + 1] - cumulative_[i];
  const Eigen::Vector2d p = points_[i] + (points_[i + 1] - points_[i]) * ((u - cumulative_[i]) / seg);
  return {p.x(), p.y(), 0.0};
}

Vector3 WallGeometry::face_point(int side, double u, double z) const {
  const double sign = side == 0 ? 1.0 : -1.0;
  Vector3 p = centre(u) + sign * half_width(z) * left_normal(u);
  p.z() = z;
  return p;
}

Vector3 WallGeometry::face_normal(int side, double u, double z) const {
  const double sign = side == 0 ? 1.0 : -1.0;
  // Face: s = +-half_width(z); its outward normal leans up where the wall narrows upwards.
  const bool in_batter = z > base_z_ && z < base_z_ + height_;
  const double slope = in_batter ? 0.5 * (top_width_ - base_width_) / height_ : 0.0;
  Vector3 n = sign * left_normal(u);
  n.z() = -slope;
  return n.normalized();
}

double WallGeometry::outside_distance(const Vector3& p) const {
  const WallCoordinates w = to_wall(p);
  const double lateral = std::abs(w.s) - half_width(w.z);
  const double beyond_end = std::max(-w.u, w.u - length_);
  return std::max(lateral, beyond_end);
}

int WallGeometry::nearest_side(const Vector3& p) const { return to_wall(p).s >= 0.0 ? 0 : 1; }

}  // namespace drystone::planner
