#include "drystone/perception/self_filter.hpp"

#include <algorithm>
#include <cmath>

namespace drystone::perception {

ConvexPolytope ConvexPolytope::from_box(const model::OrientedBox& box) {
  ConvexPolytope p;
  const model::Matrix3 r = box.pose.linear();
  const model::Vector3 c = box.pose.translation();
  for (int axis = 0; axis < 3; ++axis) {
    for (double sign : {1.0, -1.0}) {
      const model::Vector3 n = sign * r.col(axis);
      const double d = -(n.dot(c) + box.half_extents[axis]);
      p.planes.emplace_back(n.x(), n.y(), n.z(), d);
    }
  }
  return p;
}

ConvexPolytope ConvexPolytope::from_convex_mesh(const model::TriangleMesh& mesh, const model::Transform& frame_T_mesh) {
  ConvexPolytope p;
  for (std::size_t f = 0; f < mesh.faces.size(); ++f) {
    const model::Vector3 n_mesh = mesh.face_normal(f);
    if (n_mesh.squaredNorm() < 0.5) continue;  // degenerate face
    const model::Vector3 n = frame_T_mesh.linear() * n_mesh;
    const double d = -n.dot(frame_T_mesh * mesh.vertices[mesh.faces[f][0]]);
    // Merge coplanar faces: a tessellated box has 12 faces but 6 planes.
    const bool duplicate = std::any_of(p.planes.begin(), p.planes.end(), [&](const Eigen::Vector4d& q) {
      return q.head<3>().dot(n) > 1.0 - 1e-9 && std::abs(q[3] - d) < 1e-9;
    });
    if (!duplicate) p.planes.emplace_back(n.x(), n.y(), n.z(), d);
  }
  return p;
}

ConvexPolytope ConvexPolytope::from_vertices(std::span<const model::Vector3> v) {
  ConvexPolytope p;
  const std::size_t n = v.size();
  double scale = 0.0;
  for (const auto& a : v) scale = std::max(scale, a.cwiseAbs().maxCoeff());
  const double eps = 1e-9 * std::max(1.0, scale);
  for (std::size_t i = 0; i < n; ++i)
    for (std::size_t j = i + 1; j < n; ++j)
      for (std::size_t k = j + 1; k < n; ++k) {
        model::Vector3 normal = (v[j] - v[i]).cross(v[k] - v[i]);
        if (normal.norm() < eps) continue;
        normal.normalize();
        double d = -normal.dot(v[i]);
        bool above = false, below = false;
        for (const auto& q : v) {
          const double s = normal.dot(q) + d;
          above |= s > eps;
          below |= s < -eps;
        }
        if (above && below) continue;
        if (above) {  // all on the positive side: flip so that the inside is negative
          normal = -normal;
          d = -d;
        }
        const bool duplicate = std::any_of(p.planes.begin(), p.planes.end(), [&](const Eigen::Vector4d& q) {
          return q.head<3>().dot(normal) > 1.0 - 1e-9 && std::abs(q[3] - d) < eps;
        });
        if (!duplicate) p.planes.emplace_back(normal.x(), normal.y(), normal.z(), d);
      }
  return p;
}

std::vector<ConvexPolytope> machine_self_geometry(const model::MachineModel& machine, const model::JointVector& q,
                                                  double opening, const model::Transform& site_T_base,
                                                  bool include_undercarriage) {
  std::vector<ConvexPolytope> out;
  for (const auto& c : machine.posed_collisions(q, opening)) {
    if (!include_undercarriage && (c.link == model::MachineLink::kBase || c.link == model::MachineLink::kCabin)) continue;
    const auto site = c.polytope.transformed(site_T_base);
    out.push_back(ConvexPolytope::from_vertices(site.vertices));
  }
  return out;
}

bool ConvexPolytope::contains(const model::Vector3& point, double margin_m) const {
  if (planes.empty()) return false;
  for (const auto& q : planes) {
    if (q.head<3>().dot(point) + q[3] > margin_m) return false;
  }
  return true;
}

ConvexPolytope ConvexPolytope::transformed(const model::Transform& t) const {
  ConvexPolytope out;
  out.planes.reserve(planes.size());
  for (const auto& q : planes) {
    const model::Vector3 n = t.linear() * q.head<3>();
    // A point x on the old plane maps to t*x; d' = -n' . t(x0) with x0 = -d n.
    const model::Vector3 x0 = t * model::Vector3(-q[3] * q.head<3>());
    out.planes.emplace_back(n.x(), n.y(), n.z(), -n.dot(x0));
  }
  return out;
}

std::size_t remove_points_inside(model::PointCloud& cloud, std::span<const ConvexPolytope> shapes, double margin_m) {
  if (shapes.empty()) return 0;
  auto& pts = cloud.points();
  const auto before = pts.size();
  pts.erase(std::remove_if(pts.begin(), pts.end(),
                           [&](const model::CloudPoint& p) {
                             const model::Vector3 v = p.as_vector();
                             return std::any_of(shapes.begin(), shapes.end(),
                                                [&](const ConvexPolytope& s) { return s.contains(v, margin_m); });
                           }),
            pts.end());
  return before - pts.size();
}

std::size_t drop_non_finite(model::PointCloud& cloud) { return cloud.remove_non_finite(); }

}  // namespace drystone::perception
