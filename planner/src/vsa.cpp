#include "drystone/planner/vsa.hpp"

#include "drystone/model/assert.hpp"

#include <algorithm>
#include <cmath>
#include <map>
#include <numeric>
#include <queue>

namespace drystone::planner {

using model::Vector3;

std::vector<std::array<int, 3>> triangle_adjacency(const model::TriangleMesh& mesh) {
  std::vector<std::array<int, 3>> adjacency(mesh.faces.size(), {-1, -1, -1});
  std::map<std::pair<int, int>, std::pair<int, int>> edge_owner;  // edge -> (face, slot)
  for (std::size_t f = 0; f < mesh.faces.size(); ++f) {
    for (int k = 0; k < 3; ++k) {
      const int a = mesh.faces[f][k], b = mesh.faces[f][(k + 1) % 3];
      const auto key = std::minmax(a, b);
      auto it = edge_owner.find(key);
      if (it == edge_owner.end()) {
        edge_owner.emplace(key, std::make_pair(static_cast<int>(f), k));
      } else {
        adjacency[f][k] = it->second.first;
        adjacency[it->second.first][it->second.second] = static_cast<int>(f);
      }
    }
  }
  return adjacency;
}

namespace {

struct Proxy {
  Vector3 normal;
  int seed{-1};
};

double l21_error(double area, const Vector3& face_normal, const Vector3& proxy_normal) {
  return area * (face_normal - proxy_normal).squaredNorm();
}

// One Lloyd round: partition by flood fill from each proxy's best triangle, then refit normals.
void partition(const std::vector<Vector3>& normals, const std::vector<double>& areas,
               const std::vector<std::array<int, 3>>& adjacency, std::vector<Proxy>& proxies,
               std::vector<int>& label) {
  const std::size_t n = normals.size();
  struct Item {
    double error;
    int face;
    int proxy;
    bool operator>(const Item& o) const {
      // Ties broken by face then proxy index so the result is deterministic.
      if (error != o.error) return error > o.error;
      if (face != o.face) return face > o.face;
      return proxy > o.proxy;
    }
  };
  std::priority_queue<Item, std::vector<Item>, std::greater<>> queue;
  std::fill(label.begin(), label.end(), -1);
  for (std::size_t p = 0; p < proxies.size(); ++p) {
    const int seed = proxies[p].seed;
    label[seed] = static_cast<int>(p);
    for (int neighbour : adjacency[seed])
      if (neighbour >= 0) queue.push({l21_error(areas[neighbour], normals[neighbour], proxies[p].normal), neighbour, int(p)});
  }
  while (!queue.empty()) {
    const Item item = queue.top();
    queue.pop();
    if (label[item.face] >= 0) continue;
    label[item.face] = item.proxy;
    for (int neighbour : adjacency[item.face])
      if (neighbour >= 0 && label[neighbour] < 0)
        queue.push({l21_error(areas[neighbour], normals[neighbour], proxies[item.proxy].normal), neighbour, item.proxy});
  }
  // Triangles unreachable from any seed (separate components) join the best-fitting proxy.
  for (std::size_t f = 0; f < n; ++f) {
    if (label[f] >= 0) continue;
    double best = 1e300;
    for (std::size_t p = 0; p < proxies.size(); ++p) {
      const double e = l21_error(areas[f], normals[f], proxies[p].normal);
      if (e < best) best = e, label[f] = static_cast<int>(p);
    }
  }
}

void refit(const std::vector<Vector3>& normals, const std::vector<double>& areas, const std::vector<int>& label,
           std::vector<Proxy>& proxies) {
  std::vector<Vector3> sums(proxies.size(), Vector3::Zero());
  for (std::size_t f = 0; f < normals.size(); ++f) sums[label[f]] += areas[f] * normals[f];
  std::vector<double> best(proxies.size(), 1e300);
  for (std::size_t p = 0; p < proxies.size(); ++p)
    if (sums[p].norm() > 0) proxies[p].normal = sums[p].normalized();
  // New seed: the triangle of each region that fits its proxy best.
  for (std::size_t f = 0; f < normals.size(); ++f) {
    const int p = label[f];
    const double e = (normals[f] - proxies[p].normal).squaredNorm();
    if (e < best[p]) best[p] = e, proxies[p].seed = static_cast<int>(f);
  }
}

}  // namespace

VsaResult variational_shape_approximation(const model::TriangleMesh& mesh, const VsaSettings& settings) {
  DRYSTONE_DEMAND(!mesh.faces.empty(), "VSA on an empty mesh");
  const std::size_t n = mesh.faces.size();
  std::vector<Vector3> normals(n);
  std::vector<double> areas(n);
  for (std::size_t f = 0; f < n; ++f) {
    normals[f] = mesh.face_normal(f);
    areas[f] = mesh.face_area(f);
  }
  const auto adjacency = triangle_adjacency(mesh);
  const double cos_bound = std::cos(settings.max_normal_deviation_rad);

  // Start with one proxy: the area-weighted mean normal, seeded at its best triangle.
  std::vector<Proxy> proxies(1);
  proxies[0].normal = Vector3::UnitZ();
  proxies[0].seed = 0;
  std::vector<int> label(n, 0);
  refit(normals, areas, label, proxies);

  VsaResult result;
  while (true) {
    for (int it = 0; it < settings.iterations_per_step; ++it) {
      partition(normals, areas, adjacency, proxies, label);
      refit(normals, areas, label, proxies);
    }
    // Worst triangle overall (largest deviation from its proxy).
    int worst_face = -1;
    double worst_cos = 1.0;
    for (std::size_t f = 0; f < n; ++f) {
      const double c = normals[f].dot(proxies[label[f]].normal);
      if (areas[f] > 0 && c < worst_cos) worst_cos = c, worst_face = static_cast<int>(f);
    }
    if (worst_cos >= cos_bound || static_cast<int>(proxies.size()) >= settings.max_regions || worst_face < 0) break;
    proxies.push_back({normals[worst_face], worst_face});
    ++result.steps;
  }

  // Merge small regions (rounded arrises) into the adjacent region with the closest normal.
  const double total_area = std::accumulate(areas.begin(), areas.end(), 0.0);
  bool merged = true;
  while (merged) {
    merged = false;
    std::vector<double> region_area(proxies.size(), 0.0);
    for (std::size_t f = 0; f < n; ++f) region_area[label[f]] += areas[f];
    int smallest = -1;
    for (std::size_t p = 0; p < proxies.size(); ++p)
      if (region_area[p] > 0 && region_area[p] < settings.min_region_area_share * total_area &&
          (smallest < 0 || region_area[p] < region_area[smallest]))
        smallest = static_cast<int>(p);
    if (smallest < 0) break;
    int target = -1;
    double best_cos = -2.0;
    for (std::size_t f = 0; f < n; ++f) {
      if (label[f] != smallest) continue;
      for (int neighbour : adjacency[f]) {
        if (neighbour < 0 || label[neighbour] == smallest) continue;
        const double c = proxies[label[neighbour]].normal.dot(proxies[smallest].normal);
        if (c > best_cos) best_cos = c, target = label[neighbour];
      }
    }
    if (target < 0) break;  // an isolated component: keep it
    for (auto& l : label)
      if (l == smallest) l = target;
    Vector3 sum = Vector3::Zero();
    for (std::size_t f = 0; f < n; ++f)
      if (label[f] == target) sum += areas[f] * normals[f];
    proxies[target].normal = sum.normalized();
    merged = true;
  }

  // Compact labels and fill region statistics.
  std::vector<int> remap(proxies.size(), -1);
  for (std::size_t f = 0; f < n; ++f) {
    if (remap[label[f]] < 0) {
      remap[label[f]] = static_cast<int>(result.regions.size());
      result.regions.push_back({});
      result.regions.back().normal = proxies[label[f]].normal;
    }
  }
  result.face_region.resize(n);
  for (std::size_t f = 0; f < n; ++f) {
    const int r = remap[label[f]];
    result.face_region[f] = r;
    auto& region = result.regions[r];
    region.area += areas[f];
    region.centroid += areas[f] * mesh.face_centroid(f);
    region.face_count += 1;
    region.max_deviation_rad = std::max(region.max_deviation_rad, std::acos(std::clamp(normals[f].dot(region.normal), -1.0, 1.0)));
  }
  for (auto& region : result.regions) region.centroid /= std::max(region.area, 1e-300);
  return result;
}

}  // namespace drystone::planner
