#include "drystone/model/mesh.hpp"

#include <algorithm>
#include <cmath>
#include <map>
#include <numeric>
#include <unordered_map>

namespace drystone::model {

Vector3 TriangleMesh::face_normal(std::size_t f) const {
  const auto& face = faces[f];
  const Vector3 n =
      (vertices[face[1]] - vertices[face[0]]).cross(vertices[face[2]] - vertices[face[0]]);
  const double length = n.norm();
  return length > 0.0 ? Vector3(n / length) : Vector3::Zero();
}

double TriangleMesh::face_area(std::size_t f) const {
  const auto& face = faces[f];
  return 0.5 *
         (vertices[face[1]] - vertices[face[0]]).cross(vertices[face[2]] - vertices[face[0]]).norm();
}

Vector3 TriangleMesh::face_centroid(std::size_t f) const {
  const auto& face = faces[f];
  return (vertices[face[0]] + vertices[face[1]] + vertices[face[2]]) / 3.0;
}

double TriangleMesh::surface_area() const {
  double area = 0.0;
  for (std::size_t f = 0; f < faces.size(); ++f) area += face_area(f);
  return area;
}

void TriangleMesh::transform(const Transform& t) {
  for (auto& v : vertices) v = t * v;
}

TriangleMesh TriangleMesh::transformed(const Transform& t) const {
  TriangleMesh copy = *this;
  copy.transform(t);
  return copy;
}

void TriangleMesh::scale(double factor) {
  for (auto& v : vertices) v *= factor;
}

void TriangleMesh::append(const TriangleMesh& other) {
  const auto offset = static_cast<std::int32_t>(vertices.size());
  vertices.insert(vertices.end(), other.vertices.begin(), other.vertices.end());
  faces.reserve(faces.size() + other.faces.size());
  for (const auto& f : other.faces) faces.push_back({f[0] + offset, f[1] + offset, f[2] + offset});
}

TriangleMesh box_mesh(const Vector3& half) {
  TriangleMesh mesh;
  for (int i = 0; i < 8; ++i) {
    mesh.vertices.emplace_back((i & 1) ? half.x() : -half.x(), (i & 2) ? half.y() : -half.y(),
                               (i & 4) ? half.z() : -half.z());
  }
  // Quads counter-clockwise seen from outside, two triangles each.
  const int quads[6][4] = {{0, 2, 3, 1}, {4, 5, 7, 6}, {0, 1, 5, 4},
                           {2, 6, 7, 3}, {0, 4, 6, 2}, {1, 3, 7, 5}};
  for (const auto& q : quads) {
    mesh.faces.push_back({q[0], q[1], q[2]});
    mesh.faces.push_back({q[0], q[2], q[3]});
  }
  return mesh;
}

namespace {

using EdgeKey = std::pair<std::int32_t, std::int32_t>;

// Union-find over faces, joined through shared vertices.
class DisjointSets {
 public:
  explicit DisjointSets(std::size_t n) : parent_(n) { std::iota(parent_.begin(), parent_.end(), 0); }
  std::size_t find(std::size_t x) {
    while (parent_[x] != x) x = parent_[x] = parent_[parent_[x]];
    return x;
  }
  void unite(std::size_t a, std::size_t b) { parent_[find(a)] = find(b); }

 private:
  std::vector<std::size_t> parent_;
};

std::vector<std::size_t> face_component_labels(const TriangleMesh& mesh, std::size_t& count) {
  DisjointSets sets(mesh.faces.size());
  std::vector<std::int64_t> first_face_of_vertex(mesh.vertices.size(), -1);
  for (std::size_t f = 0; f < mesh.faces.size(); ++f) {
    for (auto v : mesh.faces[f]) {
      if (first_face_of_vertex[v] < 0) {
        first_face_of_vertex[v] = static_cast<std::int64_t>(f);
      } else {
        sets.unite(f, static_cast<std::size_t>(first_face_of_vertex[v]));
      }
    }
  }
  std::unordered_map<std::size_t, std::size_t> root_to_label;
  std::vector<std::size_t> labels(mesh.faces.size());
  for (std::size_t f = 0; f < mesh.faces.size(); ++f) {
    const auto root = sets.find(f);
    auto [it, inserted] = root_to_label.emplace(root, root_to_label.size());
    labels[f] = it->second;
  }
  count = root_to_label.size();
  return labels;
}

bool indices_valid(const TriangleMesh& mesh) {
  const auto n = static_cast<std::int32_t>(mesh.vertices.size());
  return std::all_of(mesh.faces.begin(), mesh.faces.end(), [n](const Face& f) {
    return f[0] >= 0 && f[1] >= 0 && f[2] >= 0 && f[0] < n && f[1] < n && f[2] < n;
  });
}

}  // namespace

MeshReport analyze_mesh(const TriangleMesh& mesh) {
  MeshReport report;
  report.vertex_count = mesh.vertices.size();
  report.face_count = mesh.faces.size();
  if (!indices_valid(mesh)) {
    // Callers load through mesh_io, which rejects bad indices; guard anyway.
    report.degenerate_faces = mesh.faces.size();
    return report;
  }
  // Undirected edge -> (uses, directed uses a->b with a<b minus b->a).
  struct EdgeUse {
    int count{0};
    int forward{0};
  };
  std::map<EdgeKey, EdgeUse> edges;
  for (std::size_t f = 0; f < mesh.faces.size(); ++f) {
    const auto& face = mesh.faces[f];
    if (face[0] == face[1] || face[1] == face[2] || face[0] == face[2] ||
        mesh.face_area(f) < 1e-12) {
      ++report.degenerate_faces;
    }
    for (int k = 0; k < 3; ++k) {
      const auto a = face[k];
      const auto b = face[(k + 1) % 3];
      if (a == b) continue;
      auto& use = edges[{std::min(a, b), std::max(a, b)}];
      ++use.count;
      use.forward += (a < b) ? 1 : -1;
    }
  }
  for (const auto& [key, use] : edges) {
    if (use.count == 1) ++report.boundary_edges;
    if (use.count > 2) ++report.non_manifold_edges;
    // Two faces sharing an edge must traverse it in opposite directions.
    if (use.count == 2 && use.forward != 0) ++report.inconsistent_edges;
  }
  face_component_labels(mesh, report.components);
  return report;
}

void weld_vertices(TriangleMesh& mesh, double tolerance) {
  if (mesh.vertices.empty()) return;
  // Hash on a grid of cell `tolerance`, checking the 27 neighbouring cells.
  const double cell = std::max(tolerance, 1e-15);
  auto key_of = [cell](const Vector3& p) {
    return std::array<std::int64_t, 3>{static_cast<std::int64_t>(std::floor(p.x() / cell)),
                                       static_cast<std::int64_t>(std::floor(p.y() / cell)),
                                       static_cast<std::int64_t>(std::floor(p.z() / cell))};
  };
  std::map<std::array<std::int64_t, 3>, std::vector<std::int32_t>> grid;
  std::vector<std::int32_t> remap(mesh.vertices.size());
  std::vector<Vector3> kept;
  for (std::size_t i = 0; i < mesh.vertices.size(); ++i) {
    const Vector3& p = mesh.vertices[i];
    const auto k = key_of(p);
    std::int32_t found = -1;
    for (int dx = -1; dx <= 1 && found < 0; ++dx)
      for (int dy = -1; dy <= 1 && found < 0; ++dy)
        for (int dz = -1; dz <= 1 && found < 0; ++dz) {
          auto it = grid.find({k[0] + dx, k[1] + dy, k[2] + dz});
          if (it == grid.end()) continue;
          for (auto candidate : it->second) {
            if ((kept[candidate] - p).norm() <= tolerance) {
              found = candidate;
              break;
            }
          }
        }
    if (found < 0) {
      found = static_cast<std::int32_t>(kept.size());
      kept.push_back(p);
      grid[k].push_back(found);
    }
    remap[i] = found;
  }
  for (auto& f : mesh.faces)
    for (auto& v : f) v = remap[v];
  mesh.vertices = std::move(kept);
}

std::size_t remove_degenerate_faces(TriangleMesh& mesh, double min_area) {
  const auto before = mesh.faces.size();
  std::vector<Face> kept;
  kept.reserve(before);
  for (std::size_t f = 0; f < mesh.faces.size(); ++f) {
    const auto& face = mesh.faces[f];
    if (face[0] == face[1] || face[1] == face[2] || face[0] == face[2]) continue;
    if (mesh.face_area(f) < min_area) continue;
    kept.push_back(face);
  }
  mesh.faces = std::move(kept);
  return before - mesh.faces.size();
}

void remove_unreferenced_vertices(TriangleMesh& mesh) {
  std::vector<std::int32_t> remap(mesh.vertices.size(), -1);
  std::vector<Vector3> kept;
  for (auto& f : mesh.faces) {
    for (auto& v : f) {
      if (remap[v] < 0) {
        remap[v] = static_cast<std::int32_t>(kept.size());
        kept.push_back(mesh.vertices[v]);
      }
      v = remap[v];
    }
  }
  mesh.vertices = std::move(kept);
}

std::vector<TriangleMesh> split_components(const TriangleMesh& mesh) {
  std::size_t count = 0;
  const auto labels = face_component_labels(mesh, count);
  std::vector<TriangleMesh> parts(count);
  for (auto& part : parts) part.vertices = mesh.vertices;
  for (std::size_t f = 0; f < mesh.faces.size(); ++f) parts[labels[f]].faces.push_back(mesh.faces[f]);
  for (auto& part : parts) remove_unreferenced_vertices(part);
  return parts;
}

std::size_t keep_largest_component(TriangleMesh& mesh) {
  auto parts = split_components(mesh);
  if (parts.size() <= 1) return 0;
  const auto largest = std::max_element(parts.begin(), parts.end(), [](const auto& a, const auto& b) {
    return a.surface_area() < b.surface_area();
  });
  mesh = std::move(*largest);
  return parts.size() - 1;
}

double signed_volume(const TriangleMesh& mesh) {
  double six_volume = 0.0;
  for (const auto& f : mesh.faces) {
    six_volume += mesh.vertices[f[0]].dot(mesh.vertices[f[1]].cross(mesh.vertices[f[2]]));
  }
  return six_volume / 6.0;
}

void flip_faces(TriangleMesh& mesh) {
  for (auto& f : mesh.faces) std::swap(f[1], f[2]);
}

MeshReport clean_stone_mesh(TriangleMesh& mesh) {
  weld_vertices(mesh, 1e-9);
  remove_degenerate_faces(mesh);
  keep_largest_component(mesh);
  remove_unreferenced_vertices(mesh);
  if (signed_volume(mesh) < 0.0) flip_faces(mesh);
  return analyze_mesh(mesh);
}

}  // namespace drystone::model
