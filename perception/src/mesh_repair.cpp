// Small-hole filling: boundary loops from the half-edges used by one face, split at vertices
// where loops touch, closed by a triangle or a fan from the loop's mean vertex.
#include "drystone/perception/mesh_repair.hpp"

#include <algorithm>
#include <cstdint>
#include <map>
#include <unordered_map>
#include <utility>
#include <vector>

namespace drystone::perception {
namespace {

using Edge = std::pair<std::int32_t, std::int32_t>;

Edge undirected(std::int32_t a, std::int32_t b) {
  return a < b ? Edge{a, b} : Edge{b, a};
}

}  // namespace

HoleFillReport fill_small_holes(model::TriangleMesh& mesh, std::size_t max_loop_edges) {
  HoleFillReport report;
  const auto vertex_count = static_cast<std::int32_t>(mesh.vertices.size());
  // Undirected edge use counts; faces with an out-of-range index are ignored (never touched).
  std::map<Edge, int> uses;
  auto valid = [&](const model::Face& f) {
    for (const auto v : f)
      if (v < 0 || v >= vertex_count) return false;
    return f[0] != f[1] && f[1] != f[2] && f[2] != f[0];
  };
  for (const auto& f : mesh.faces) {
    if (!valid(f)) continue;
    for (int k = 0; k < 3; ++k) ++uses[undirected(f[k], f[(k + 1) % 3])];
  }
  // Boundary half-edges in face orientation: u -> v of the one face using the edge {u, v}.
  // outgoing[u] lists the v's (ordered, so the result is deterministic).
  std::map<std::int32_t, std::vector<std::int32_t>> outgoing;
  std::size_t boundary = 0;
  for (const auto& f : mesh.faces) {
    if (!valid(f)) continue;
    for (int k = 0; k < 3; ++k) {
      const std::int32_t u = f[k], v = f[(k + 1) % 3];
      if (uses[undirected(u, v)] != 1) continue;
      outgoing[u].push_back(v);
      ++boundary;
    }
  }
  if (boundary == 0) return report;
  for (auto& [u, vs] : outgoing) std::sort(vs.begin(), vs.end());

  // Walk the boundary: consume half-edges; when the walk comes back to a vertex already on the
  // current path, the part after it is a simple loop.
  std::vector<std::vector<std::int32_t>> loops;
  auto take = [&](std::int32_t u, std::int32_t& v) {
    auto it = outgoing.find(u);
    if (it == outgoing.end() || it->second.empty()) return false;
    v = it->second.front();
    it->second.erase(it->second.begin());
    return true;
  };
  for (auto& entry : outgoing) {
    const std::int32_t start = entry.first;
    while (!outgoing[start].empty()) {
      std::vector<std::int32_t> path{start};
      std::unordered_map<std::int32_t, std::size_t> position{{start, 0}};
      std::int32_t current = start;
      while (true) {
        std::int32_t next = 0;
        if (!take(current, next)) {
          // A chain that does not close (inconsistent orientation around it): leave it.
          if (path.size() > 1) ++report.unresolved;
          break;
        }
        const auto seen = position.find(next);
        if (seen == position.end()) {
          position[next] = path.size();
          path.push_back(next);
          current = next;
          continue;
        }
        const std::size_t from = seen->second;
        loops.emplace_back(path.begin() + static_cast<std::ptrdiff_t>(from), path.end());
        for (std::size_t k = from + 1; k < path.size(); ++k) position.erase(path[k]);
        path.resize(from + 1);
        current = next;
        if (path.size() == 1 && outgoing[start].empty()) break;
      }
    }
  }

  report.loops = loops.size();
  for (const auto& loop : loops) {
    report.largest_loop_edges = std::max(report.largest_loop_edges, loop.size());
    if (loop.size() < 3 || loop.size() > max_loop_edges) {
      ++report.left_open;
      continue;
    }
    // The loop runs along the faces' half-edges l[k] -> l[k+1]; each new face uses l[k+1] -> l[k].
    if (loop.size() == 3) {
      mesh.faces.push_back({loop[0], loop[2], loop[1]});
      ++report.faces_added;
    } else {
      model::Vector3 centre = model::Vector3::Zero();
      for (const auto v : loop) centre += mesh.vertices[static_cast<std::size_t>(v)];
      centre /= static_cast<double>(loop.size());
      const auto c = static_cast<std::int32_t>(mesh.vertices.size());
      mesh.vertices.push_back(centre);
      ++report.vertices_added;
      for (std::size_t k = 0; k < loop.size(); ++k) {
        mesh.faces.push_back({c, loop[(k + 1) % loop.size()], loop[k]});
        ++report.faces_added;
      }
    }
    ++report.filled;
  }
  return report;
}

}  // namespace drystone::perception
