#include "drystone/physics/convex_hull.hpp"

#include "drystone/model/assert.hpp"

extern "C" {
#include <libqhull_r/qhull_ra.h>
}

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <limits>
#include <map>
#include <stdexcept>
#include <string>

namespace drystone::physics {

ConvexHull ConvexHull::transformed(const model::Transform& transform) const {
  ConvexHull out = *this;
  for (Vector3& v : out.vertices) v = transform * v;
  const model::Matrix3 rotation = transform.linear();
  for (HullFace& f : out.faces) {
    f.normal = rotation * f.normal;
    f.offset = f.normal.dot(out.vertices[f.vertices.front()]);
  }
  return out;
}

double ConvexHull::radius_about(const Vector3& center) const {
  double r = 0.0;
  for (const Vector3& v : vertices) r = std::max(r, (v - center).norm());
  return r;
}

namespace {

// qhull reports errors on a FILE*; collect them so the exception can name the problem.
class MemoryStream {
 public:
  MemoryStream() : file_(open_memstream(&buffer_, &size_)) {}
  ~MemoryStream() {
    if (file_ != nullptr) std::fclose(file_);
    std::free(buffer_);
  }
  MemoryStream(const MemoryStream&) = delete;
  MemoryStream& operator=(const MemoryStream&) = delete;
  FILE* file() { return file_; }
  std::string text() {
    if (file_ != nullptr) std::fflush(file_);
    return buffer_ != nullptr ? std::string(buffer_, size_) : std::string();
  }

 private:
  char* buffer_{nullptr};
  std::size_t size_{0};
  FILE* file_{nullptr};
};

}  // namespace

ConvexHull compute_convex_hull(std::span<const Vector3> points) {
  if (points.size() < 4) {
    throw std::invalid_argument("compute_convex_hull: need at least 4 points, got " +
                                std::to_string(points.size()));
  }
  std::vector<coordT> coords;
  coords.reserve(points.size() * 3);
  for (const Vector3& p : points) {
    if (!p.allFinite()) throw std::invalid_argument("compute_convex_hull: non-finite point");
    coords.insert(coords.end(), {p.x(), p.y(), p.z()});
  }

  MemoryStream errors;
  qhT qh_storage;
  qhT* qh = &qh_storage;
  qh_zero(qh, errors.file());
  // Default options merge coplanar facets (so a box has 6 quads, not 12 triangles), which the
  // clipping contact manifold needs; "Qt" would triangulate and halve reference faces.
  char options[] = "qhull";
  const int exit_code = qh_new_qhull(qh, 3, static_cast<int>(points.size()), coords.data(), False,
                                     options, nullptr, errors.file());
  ConvexHull hull;
  if (exit_code == 0) {
    std::map<int, std::uint32_t> remap;  // qhull point id -> our vertex index
    vertexT* vertex = nullptr;
    FORALLvertices {
      const int id = qh_pointid(qh, vertex->point);
      remap.emplace(id, 0);
    }
    // Number vertices in input order so the result does not depend on qhull's internal lists.
    for (auto& [id, index] : remap) {
      index = static_cast<std::uint32_t>(hull.vertices.size());
      hull.vertices.push_back(points[static_cast<std::size_t>(id)]);
    }
    facetT* facet = nullptr;
    FORALLfacets {
      HullFace face;
      face.normal = Vector3(facet->normal[0], facet->normal[1], facet->normal[2]).normalized();
      vertexT** vertexp = nullptr;
      FOREACHvertex_(facet->vertices) {
        face.vertices.push_back(remap.at(qh_pointid(qh, vertex->point)));
      }
      // qhull's non-simplicial facets carry an unordered vertex set: order counter-clockwise
      // about the outward normal (u x v == normal).
      Vector3 centroid = Vector3::Zero();
      for (std::uint32_t i : face.vertices) centroid += hull.vertices[i];
      centroid /= static_cast<double>(face.vertices.size());
      const Vector3 u = (hull.vertices[face.vertices.front()] - centroid).normalized();
      const Vector3 v = face.normal.cross(u);
      std::sort(face.vertices.begin(), face.vertices.end(), [&](std::uint32_t a, std::uint32_t b) {
        const Vector3 da = hull.vertices[a] - centroid;
        const Vector3 db = hull.vertices[b] - centroid;
        return std::atan2(da.dot(v), da.dot(u)) < std::atan2(db.dot(v), db.dot(u));
      });
      face.offset = face.normal.dot(centroid);
      hull.faces.push_back(std::move(face));
    }
  }
  qh_freeqhull(qh, !qh_ALL);
  int current_long = 0;
  int total_long = 0;
  qh_memfreeshort(qh, &current_long, &total_long);

  if (exit_code != 0 || hull.faces.size() < 4) {
    std::string message = errors.text();
    const auto line_end = message.find('\n', message.find_first_not_of('\n'));
    if (line_end != std::string::npos) message.resize(line_end);
    throw std::invalid_argument("compute_convex_hull: points span no volume (qhull exit " +
                                std::to_string(exit_code) + ": " + message + ")");
  }
  // Deterministic face order, independent of qhull's facet list order.
  for (HullFace& f : hull.faces) {
    std::rotate(f.vertices.begin(), std::min_element(f.vertices.begin(), f.vertices.end()),
                f.vertices.end());
  }
  std::sort(hull.faces.begin(), hull.faces.end(),
            [](const HullFace& a, const HullFace& b) { return a.vertices < b.vertices; });
  return hull;
}

namespace {

// Unit directions of an icosahedron subdivided `level` times (vertices only).
std::vector<Vector3> sphere_directions(int level) {
  const double t = (1.0 + std::sqrt(5.0)) / 2.0;
  std::vector<Vector3> v = {{-1, t, 0}, {1, t, 0}, {-1, -t, 0}, {1, -t, 0},
                            {0, -1, t}, {0, 1, t}, {0, -1, -t}, {0, 1, -t},
                            {t, 0, -1}, {t, 0, 1}, {-t, 0, -1}, {-t, 0, 1}};
  std::vector<std::array<std::uint32_t, 3>> f = {
      {0, 11, 5},  {0, 5, 1},  {0, 1, 7},  {0, 7, 10}, {0, 10, 11}, {1, 5, 9}, {5, 11, 4},
      {11, 10, 2}, {10, 7, 6}, {7, 1, 8},  {3, 9, 4},  {3, 4, 2},   {3, 2, 6}, {3, 6, 8},
      {3, 8, 9},   {4, 9, 5},  {2, 4, 11}, {6, 2, 10}, {8, 6, 7},   {9, 8, 1}};
  for (Vector3& p : v) p.normalize();
  for (int l = 0; l < level; ++l) {
    std::map<std::pair<std::uint32_t, std::uint32_t>, std::uint32_t> midpoints;
    auto midpoint = [&](std::uint32_t a, std::uint32_t b) {
      const auto key = std::minmax(a, b);
      auto [it, inserted] = midpoints.emplace(key, static_cast<std::uint32_t>(v.size()));
      if (inserted) v.push_back((v[a] + v[b]).normalized());
      return it->second;
    };
    std::vector<std::array<std::uint32_t, 3>> next;
    for (const auto& tri : f) {
      const std::uint32_t ab = midpoint(tri[0], tri[1]);
      const std::uint32_t bc = midpoint(tri[1], tri[2]);
      const std::uint32_t ca = midpoint(tri[2], tri[0]);
      next.push_back({tri[0], ab, ca});
      next.push_back({tri[1], bc, ab});
      next.push_back({tri[2], ca, bc});
      next.push_back({ab, bc, ca});
    }
    f.swap(next);
  }
  return v;
}

}  // namespace

ConvexHull compute_simplified_hull(std::span<const Vector3> points, int level) {
  DRYSTONE_DEMAND(level >= 0 && level <= 5, "simplified hull level must be in [0, 5]");
  if (level == 0 || points.size() < 4) return compute_convex_hull(points);
  // Support points of the exact hull's vertices only (fewer than the input, same supports).
  const ConvexHull exact = compute_convex_hull(points);
  std::vector<bool> chosen(exact.vertices.size(), false);
  for (const Vector3& d : sphere_directions(level)) {
    std::size_t best = 0;
    double best_dot = -std::numeric_limits<double>::infinity();
    for (std::size_t i = 0; i < exact.vertices.size(); ++i) {
      const double dot = exact.vertices[i].dot(d);
      if (dot > best_dot) {
        best_dot = dot;
        best = i;
      }
    }
    chosen[best] = true;
  }
  std::vector<Vector3> support;
  for (std::size_t i = 0; i < exact.vertices.size(); ++i) {
    if (chosen[i]) support.push_back(exact.vertices[i]);
  }
  if (support.size() == exact.vertices.size()) return exact;
  try {
    return compute_convex_hull(support);
  } catch (const std::invalid_argument&) {
    return exact;  // e.g. a very flat hull whose supports collapse onto a plane
  }
}

ConvexHull make_box_hull(const Vector3& half_extents) {
  DRYSTONE_DEMAND((half_extents.array() > 0.0).all(), "box half extents must be positive");
  ConvexHull hull;
  for (int i = 0; i < 8; ++i) {
    hull.vertices.emplace_back((i & 1) ? half_extents.x() : -half_extents.x(),
                               (i & 2) ? half_extents.y() : -half_extents.y(),
                               (i & 4) ? half_extents.z() : -half_extents.z());
  }
  // Vertex bit 0 = +x, bit 1 = +y, bit 2 = +z; each quad counter-clockwise from outside.
  const std::uint32_t quads[6][4] = {{0, 2, 3, 1}, {4, 5, 7, 6}, {0, 1, 5, 4},
                                     {2, 6, 7, 3}, {0, 4, 6, 2}, {1, 3, 7, 5}};
  const Vector3 normals[6] = {-Vector3::UnitZ(), Vector3::UnitZ(),  -Vector3::UnitY(),
                              Vector3::UnitY(),  -Vector3::UnitX(), Vector3::UnitX()};
  for (int f = 0; f < 6; ++f) {
    HullFace face;
    face.vertices.assign(std::begin(quads[f]), std::end(quads[f]));
    face.normal = normals[f];
    face.offset = normals[f].cwiseAbs().dot(half_extents);
    hull.faces.push_back(std::move(face));
  }
  return hull;
}

}  // namespace drystone::physics
