#include "drystone/planner/search_space.hpp"

#include "drystone/model/raycast.hpp"
#include "pcl_tools.hpp"

#include <algorithm>
#include <cmath>

namespace drystone::planner {

using model::Vector3;

SurfaceMap::SurfaceMap(const WallGeometry& wall, const model::Heightfield& terrain,
                       std::span<const physics::PlacedStone> placed, double cell_m, double margin_m)
    : cell_(cell_m) {
  // Footprint of the wall (its faces at the base) plus the margin, as an axis-aligned box.
  model::Aabb box;
  for (int side = 0; side < 2; ++side)
    for (double u = 0.0; u <= wall.length() + 1e-9; u += 0.25)
      box.extend(wall.face_point(side, std::min(u, wall.length()), wall.base_z()));
  origin_ = box.min.head<2>() - Eigen::Vector2d::Constant(margin_m);
  const Eigen::Vector2d size =
      box.max.head<2>() - box.min.head<2>() + Eigen::Vector2d::Constant(2 * margin_m);
  columns_ = static_cast<int>(std::ceil(size.x() / cell_m)) + 1;
  rows_ = static_cast<int>(std::ceil(size.y() / cell_m)) + 1;
  heights_.assign(std::size_t(columns_) * rows_, 0.0);
  support_.assign(heights_.size(), kTerrainSupport);

  model::RayCaster caster;
  for (const auto& p : placed) caster.add_mesh(p.stone->mesh, p.site_T_stone);
  caster.commit();
  double top = wall.top_z() + 5.0;
  for (const auto& p : placed) top = std::max(top, p.site_T_stone.translation().z() + 5.0);
  for (int j = 0; j < rows_; ++j) {
    for (int i = 0; i < columns_; ++i) {
      const double x = origin_.x() + cell_m * i, y = origin_.y() + cell_m * j;
      const double ground = terrain.height_at(x, y);
      double z = ground;
      int support = kTerrainSupport;
      if (!placed.empty()) {
        const auto hit = caster.cast({Vector3(x, y, top), Vector3(0, 0, -1)});
        if (hit.hit() && hit.point.z() > ground) z = hit.point.z(), support = hit.geometry;
      }
      heights_[std::size_t(j) * columns_ + i] = z;
      support_[std::size_t(j) * columns_ + i] = support;
    }
  }
}

SurfaceMap SurfaceMap::closed(double radius_m) const {
  SurfaceMap result = *this;
  const int k = static_cast<int>(std::floor(radius_m / cell_ + 1e-9));
  if (k <= 0) return result;
  // Separable square filters: a running max (or min) along rows, then along columns.
  auto filter = [&](std::vector<double>& field, bool take_max) {
    std::vector<double> tmp(field.size());
    auto pick = [take_max](double a, double b) {
      return take_max ? std::max(a, b) : std::min(a, b);
    };
    for (int j = 0; j < rows_; ++j)
      for (int i = 0; i < columns_; ++i) {
        double v = field[std::size_t(j) * columns_ + i];
        for (int d = std::max(0, i - k); d <= std::min(columns_ - 1, i + k); ++d)
          v = pick(v, field[std::size_t(j) * columns_ + d]);
        tmp[std::size_t(j) * columns_ + i] = v;
      }
    for (int j = 0; j < rows_; ++j)
      for (int i = 0; i < columns_; ++i) {
        double v = tmp[std::size_t(j) * columns_ + i];
        for (int d = std::max(0, j - k); d <= std::min(rows_ - 1, j + k); ++d)
          v = pick(v, tmp[std::size_t(d) * columns_ + i]);
        field[std::size_t(j) * columns_ + i] = v;
      }
  };
  filter(result.heights_, true);
  filter(result.heights_, false);
  return result;
}

bool SurfaceMap::contains(double x, double y) const {
  const double u = (x - origin_.x()) / cell_, v = (y - origin_.y()) / cell_;
  return u >= 0 && v >= 0 && u <= columns_ - 1 && v <= rows_ - 1;
}

double SurfaceMap::height_at(double x, double y) const {
  const double u = std::clamp((x - origin_.x()) / cell_, 0.0, double(columns_ - 1));
  const double v = std::clamp((y - origin_.y()) / cell_, 0.0, double(rows_ - 1));
  const int i = std::min(int(u), columns_ - 2), j = std::min(int(v), rows_ - 2);
  const double fu = u - i, fv = v - j;
  return (1 - fu) * (1 - fv) * height(i, j) + fu * (1 - fv) * height(i + 1, j) +
         (1 - fu) * fv * height(i, j + 1) + fu * fv * height(i + 1, j + 1);
}

int SurfaceMap::support_at(double x, double y) const {
  const int i = std::clamp(int(std::lround((x - origin_.x()) / cell_)), 0, columns_ - 1);
  const int j = std::clamp(int(std::lround((y - origin_.y()) / cell_)), 0, rows_ - 1);
  return support_[std::size_t(j) * columns_ + i];
}

Vector3 SurfaceMap::normal_at(double x, double y) const {
  const double e = cell_;
  const double dx = (height_at(x + e, y) - height_at(x - e, y)) / (2 * e);
  const double dy = (height_at(x, y + e) - height_at(x, y - e)) / (2 * e);
  return Vector3(-dx, -dy, 1.0).normalized();
}

SearchSpace build_search_space(const WallGeometry& wall, const SurfaceMap& surface,
                               const SearchSpaceSettings& settings, double fpfh_radius_m) {
  SearchSpace space;
  const int steps = std::max(1, int(std::round(wall.length() / settings.rim_step_m)));
  for (int side = 0; side < 2; ++side) {
    const std::size_t first = space.rim.size();
    for (int k = 0; k <= steps; ++k) {
      const double u = wall.length() * k / steps;
      // The face point moves with z (batter): iterate z = surface(face_point(z)) to its fixed
      // point.
      double z = wall.base_z();
      Vector3 p = wall.face_point(side, u, z);
      // The rim rides on what stands within rim_depth_m behind the face: a stone whose rounded
      // face stays a few centimetres inside the target leaves the ground exactly at the face
      // line, but the next course sits on the stone.
      auto height_behind = [&](const Vector3& q) {
        const Vector3 inward = -wall.face_normal(side, u, q.z());
        double top = surface.height_at(q.x(), q.y());
        for (double d = 0.025; d <= settings.rim_depth_m + 1e-9; d += 0.025) {
          const Vector3 r = q + d * inward;
          top = std::max(top, surface.height_at(r.x(), r.y()));
        }
        return top;
      };
      for (int it = 0; it < 6; ++it) {
        z = height_behind(p);
        p = wall.face_point(side, u, z);
      }
      RimPoint rim;
      rim.side = side;
      rim.u = u;
      rim.position = p;
      rim.face_normal = wall.face_normal(side, u, z);
      // Sample the support slightly inside the wall: exactly on the face it is ambiguous.
      const Vector3 inside = p - 0.03 * wall.face_normal(side, u, z);
      rim.support = surface.support_at(inside.x(), inside.y());
      space.rim.push_back(rim);
    }
    // The same at the wall ends: a stone whose rounded end stays a few centimetres inside the
    // end plane leaves the ground exactly at the end, and that sliver, which no stone fills,
    // would be the lowest rim point from the first course on (paper-wall: every step after the
    // first course had its candidate band pinned to the ground at u = 0). A rim point within
    // rim_depth_m of an end rides on the highest rim point between it and rim_depth_m from
    // that end; an end gap wider than that stays open.
    const std::size_t last = space.rim.size() - 1;
    auto ride_end = [&](std::size_t i, std::size_t from, std::size_t to) {
      std::size_t highest = i;
      for (std::size_t j = from; j <= to; ++j)
        if (space.rim[j].position.z() > space.rim[highest].position.z()) highest = j;
      if (highest == i) return;
      RimPoint& rim = space.rim[i];
      const double z = space.rim[highest].position.z();
      rim.position = wall.face_point(side, rim.u, z);
      rim.face_normal = wall.face_normal(side, rim.u, z);
      rim.support = space.rim[highest].support;
    };
    std::size_t end_zone = 0;  // rim points after the first within rim_depth_m of the end
    while (first + end_zone + 1 <= last &&
           space.rim[first + end_zone + 1].u <= settings.rim_depth_m + 1e-9)
      ++end_zone;
    if (end_zone > 0 && last - first > 2 * end_zone) {
      for (std::size_t i = first; i < first + end_zone; ++i) ride_end(i, i + 1, first + end_zone);
      for (std::size_t i = last; i > last - end_zone; --i) ride_end(i, last - end_zone, i - 1);
    }
    // Tangents: the horizontal face direction tilted by the least-squares slope of the rim
    // heights in a window, over the rim points on the same supporting body (a step between a
    // stone and the ground is not a slope), clamped.
    for (std::size_t i = first; i < space.rim.size(); ++i) {
      double su = 0, sz = 0, suu = 0, suz = 0, n = 0;
      for (std::size_t j = first; j < space.rim.size(); ++j) {
        const double du = space.rim[j].u - space.rim[i].u;
        if (std::abs(du) > settings.tangent_window_m) continue;
        if (space.rim[j].support != space.rim[i].support)
          continue;  // a step to another body is no slope
        const double dz = space.rim[j].position.z() - space.rim[i].position.z();
        su += du, sz += dz, suu += du * du, suz += du * dz, n += 1;
      }
      const double denominator = n * suu - su * su;
      double slope = denominator > 1e-12 ? (n * suz - su * sz) / denominator : 0.0;
      slope = std::clamp(slope, -std::tan(settings.max_tangent_slope_rad),
                         std::tan(settings.max_tangent_slope_rad));
      Vector3 t = wall.tangent(space.rim[i].u);
      t.z() = slope;
      space.rim[i].tangent = t.normalized();
    }
    // Keypoints: the wall ends and every change of supporting body along the rim.
    space.rim[first].keypoint = true;
    space.rim.back().keypoint = true;
    for (std::size_t i = first + 1; i < space.rim.size(); ++i) {
      if (space.rim[i].support != space.rim[i - 1].support) {
        space.rim[i].keypoint = true;
        space.rim[i - 1].keypoint = true;
      }
    }
  }
  std::vector<double> rim_heights;
  rim_heights.reserve(space.rim.size());
  for (const auto& r : space.rim) rim_heights.push_back(r.position.z());
  std::sort(rim_heights.begin(), rim_heights.end());
  space.lowest_rim_z = rim_heights.front();
  space.band_base_z = rim_heights[std::size_t(
      std::floor(std::clamp(settings.band_base_quantile, 0.0, 1.0) * (rim_heights.size() - 1)))];

  // Candidates: low rim samples within the keypoint window, thinned along each face.
  double last_u[2] = {-1e300, -1e300};
  for (std::size_t i = 0; i < space.rim.size(); ++i) {
    const auto& r = space.rim[i];
    if (r.position.z() > space.band_base_z + settings.low_band_m) continue;
    bool near_keypoint = false;
    for (std::size_t j = 0; j < space.rim.size() && !near_keypoint; ++j)
      near_keypoint = space.rim[j].keypoint && space.rim[j].side == r.side &&
                      std::abs(space.rim[j].u - r.u) <= settings.keypoint_window_m;
    if (!near_keypoint) continue;
    if (r.u - last_u[r.side] < settings.candidate_spacing_m - 1e-9) continue;
    last_u[r.side] = r.u;
    space.candidates.push_back(i);
  }

  // Boundary samples: the upper surface inside the wall (normal down, out of the search space)
  // and each face above its rim (outward normal).
  const double step = settings.descriptor_sample_m;
  for (double y = surface.origin().y();
       y <= surface.origin().y() + surface.cell() * (surface.rows() - 1); y += step) {
    for (double x = surface.origin().x();
         x <= surface.origin().x() + surface.cell() * (surface.columns() - 1); x += step) {
      const Vector3 p(x, y, surface.height_at(x, y));
      if (wall.outside_distance(p) > 0.0) continue;
      space.boundary_points.push_back(p);
      space.boundary_normals.push_back(-surface.normal_at(x, y));
    }
  }
  const int face_steps = std::max(1, int(std::round(wall.length() / step)));
  for (int side = 0; side < 2; ++side) {
    for (int k = 0; k <= face_steps; ++k) {
      const double u = wall.length() * k / face_steps;
      const auto& rim = space.rim[std::size_t(side) * (steps + 1) +
                                  std::size_t(std::lround(u / wall.length() * steps))];
      for (double z = rim.position.z() + 0.5 * step; z <= wall.top_z(); z += step) {
        space.boundary_points.push_back(wall.face_point(side, u, z));
        space.boundary_normals.push_back(wall.face_normal(side, u, z));
      }
    }
  }
  std::vector<Vector3> queries;
  for (auto i : space.candidates) queries.push_back(space.rim[i].position);
  space.candidate_descriptors =
      detail::compute_fpfh(space.boundary_points, space.boundary_normals, queries, fpfh_radius_m);
  return space;
}

}  // namespace drystone::planner
