#include "contact_manifold.hpp"

#include <algorithm>
#include <limits>

namespace drystone::physics::detail {
namespace {

// Index of the face whose outward normal (hull frame) is most aligned with `direction`.
std::size_t most_aligned_face(const ConvexHull& hull, const Vector3& direction, double& alignment) {
  std::size_t best = 0;
  alignment = -std::numeric_limits<double>::infinity();
  for (std::size_t f = 0; f < hull.faces.size(); ++f) {
    const double d = hull.faces[f].normal.dot(direction);
    if (d > alignment) {
      alignment = d;
      best = f;
    }
  }
  return best;
}

std::vector<Vector3> posed_polygon(const ConvexHull& hull, std::size_t face,
                                   const model::Transform& pose) {
  std::vector<Vector3> polygon;
  polygon.reserve(hull.faces[face].vertices.size());
  for (std::uint32_t i : hull.faces[face].vertices) polygon.push_back(pose * hull.vertices[i]);
  return polygon;
}

// Sutherland-Hodgman against one plane: keeps the side where dot(p - origin, inward) >= 0.
void clip_against(std::vector<Vector3>& polygon, const Vector3& origin, const Vector3& inward) {
  if (polygon.empty()) return;
  std::vector<Vector3> out;
  out.reserve(polygon.size() + 2);
  for (std::size_t i = 0; i < polygon.size(); ++i) {
    const Vector3& p = polygon[i];
    const Vector3& q = polygon[(i + 1) % polygon.size()];
    const double dp = (p - origin).dot(inward);
    const double dq = (q - origin).dot(inward);
    if (dp >= 0.0) out.push_back(p);
    if ((dp >= 0.0) != (dq >= 0.0)) out.push_back(p + (q - p) * (dp / (dp - dq)));
  }
  polygon.swap(out);
}

}  // namespace

void reduce_points(std::vector<ManifoldPoint>& points, int max_points) {
  const std::size_t limit = static_cast<std::size_t>(std::max(1, max_points));
  if (points.size() <= limit) return;
  std::vector<ManifoldPoint> kept;
  kept.reserve(limit);
  std::vector<bool> used(points.size(), false);
  std::size_t deepest = 0;
  for (std::size_t i = 1; i < points.size(); ++i) {
    if (points[i].depth > points[deepest].depth) deepest = i;
  }
  kept.push_back(points[deepest]);
  used[deepest] = true;
  std::vector<double> min_distance(points.size(), std::numeric_limits<double>::infinity());
  while (kept.size() < limit) {
    std::size_t best = points.size();
    double best_distance = -1.0;
    for (std::size_t i = 0; i < points.size(); ++i) {
      if (used[i]) continue;
      min_distance[i] =
          std::min(min_distance[i], (points[i].position - kept.back().position).squaredNorm());
      if (min_distance[i] > best_distance) {
        best_distance = min_distance[i];
        best = i;
      }
    }
    if (best == points.size()) break;
    used[best] = true;
    kept.push_back(points[best]);
  }
  points.swap(kept);
}

bool clip_convex_manifold(const ConvexHull& a, const model::Transform& site_T_a,
                          const ConvexHull& b, const model::Transform& site_T_b,
                          Vector3& normal_b_to_a, int max_points, double min_alignment,
                          std::vector<ManifoldPoint>& points) {
  points.clear();
  if (a.empty() || b.empty()) return false;
  // b's contact face looks along +normal (towards a), a's along -normal.
  double align_a = 0.0;
  double align_b = 0.0;
  const std::size_t face_a =
      most_aligned_face(a, site_T_a.linear().transpose() * -normal_b_to_a, align_a);
  const std::size_t face_b =
      most_aligned_face(b, site_T_b.linear().transpose() * normal_b_to_a, align_b);
  const bool reference_is_b = align_b >= align_a;
  if (std::max(align_a, align_b) < min_alignment) return false;

  const ConvexHull& ref_hull = reference_is_b ? b : a;
  const model::Transform& ref_pose = reference_is_b ? site_T_b : site_T_a;
  const std::size_t ref_face = reference_is_b ? face_b : face_a;
  const Vector3 ref_normal = ref_pose.linear() * ref_hull.faces[ref_face].normal;
  const std::vector<Vector3> reference = posed_polygon(ref_hull, ref_face, ref_pose);

  // The incident face is the other hull's face most anti-parallel to the reference normal.
  const ConvexHull& inc_hull = reference_is_b ? a : b;
  const model::Transform& inc_pose = reference_is_b ? site_T_a : site_T_b;
  double unused = 0.0;
  const std::size_t inc_face =
      most_aligned_face(inc_hull, inc_pose.linear().transpose() * -ref_normal, unused);
  std::vector<Vector3> incident = posed_polygon(inc_hull, inc_face, inc_pose);

  // Clip by the side planes of the reference polygon (counter-clockwise about ref_normal, so
  // ref_normal x edge points inwards).
  for (std::size_t i = 0; i < reference.size() && !incident.empty(); ++i) {
    const Vector3 edge = reference[(i + 1) % reference.size()] - reference[i];
    clip_against(incident, reference[i], ref_normal.cross(edge));
  }
  const double ref_offset = ref_normal.dot(reference.front());
  constexpr double kSeparationTolerance_m = 1e-6;
  for (const Vector3& p : incident) {
    const double separation = ref_normal.dot(p) - ref_offset;
    if (separation > kSeparationTolerance_m) continue;
    points.push_back({p - 0.5 * separation * ref_normal, std::max(0.0, -separation)});
  }
  if (points.empty()) return false;
  reduce_points(points, max_points);
  normal_b_to_a = reference_is_b ? ref_normal : Vector3(-ref_normal);
  return true;
}

}  // namespace drystone::physics::detail
