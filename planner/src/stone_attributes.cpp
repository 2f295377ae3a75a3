#include "drystone/planner/stone_attributes.hpp"

#include "drystone/model/assert.hpp"
#include "pcl_tools.hpp"

#include <Eigen/Eigenvalues>

#include <algorithm>
#include <functional>
#include <map>
#include <random>
#include <set>

namespace drystone::planner {

using model::Vector3;

void sample_surface(const model::TriangleMesh& mesh, double spacing_m, std::uint64_t seed,
                    std::vector<Vector3>& points, std::vector<Vector3>& normals) {
  points.clear();
  normals.clear();
  std::vector<double> cumulative(mesh.faces.size());
  double total = 0.0;
  for (std::size_t f = 0; f < mesh.faces.size(); ++f) cumulative[f] = (total += mesh.face_area(f));
  if (total <= 0.0) return;
  const auto count = static_cast<std::size_t>(std::ceil(total / (spacing_m * spacing_m)));
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  points.reserve(count);
  normals.reserve(count);
  for (std::size_t i = 0; i < count; ++i) {
    const double pick = unit(rng) * total;
    const auto f = static_cast<std::size_t>(std::lower_bound(cumulative.begin(), cumulative.end(), pick) - cumulative.begin());
    const auto& face = mesh.faces[std::min(f, mesh.faces.size() - 1)];
    double u = unit(rng), v = unit(rng);
    if (u + v > 1.0) u = 1.0 - u, v = 1.0 - v;
    const Vector3& a = mesh.vertices[face[0]];
    points.push_back(a + u * (mesh.vertices[face[1]] - a) + v * (mesh.vertices[face[2]] - a));
    normals.push_back(mesh.face_normal(std::min(f, mesh.faces.size() - 1)));
  }
}

StoneAttributes compute_stone_attributes(const model::Stone& stone, const AttributeSettings& settings) {
  const auto& mesh = stone.mesh;
  DRYSTONE_DEMAND(!mesh.faces.empty(), "attributes of a stone without a mesh");
  StoneAttributes attributes;
  attributes.stone = &stone;
  attributes.faces = variational_shape_approximation(mesh, settings.vsa);
  const auto& region = attributes.faces.face_region;
  const auto region_count = attributes.faces.regions.size();

  // Boundary segments between regions, grouped by region pair.
  struct Boundary {
    std::vector<std::pair<Vector3, Vector3>> segments;
  };
  std::map<std::pair<int, int>, Boundary> boundaries;
  const auto adjacency = triangle_adjacency(mesh);
  for (std::size_t f = 0; f < mesh.faces.size(); ++f) {
    for (int k = 0; k < 3; ++k) {
      const int g = adjacency[f][k];
      if (g < 0 || g < static_cast<int>(f)) continue;  // each shared edge once
      const int ra = region[f], rb = region[g];
      if (ra == rb) continue;
      const Vector3& p = mesh.vertices[mesh.faces[f][k]];
      const Vector3& q = mesh.vertices[mesh.faces[f][(k + 1) % 3]];
      boundaries[std::minmax(ra, rb)].segments.emplace_back(p, q);
    }
  }
  attributes.face_adjacency.assign(region_count, {});
  for (const auto& [pair, boundary] : boundaries) {
    attributes.face_adjacency[pair.first].push_back(pair.second);
    attributes.face_adjacency[pair.second].push_back(pair.first);
    const Vector3 na = attributes.faces.regions[pair.first].normal;
    const Vector3 nb = attributes.faces.regions[pair.second].normal;
    StoneEdge edge;
    edge.region_a = pair.first;
    edge.region_b = pair.second;
    edge.normal_a = na;
    edge.normal_b = nb;
    edge.dihedral_rad = std::acos(std::clamp(na.dot(nb), -1.0, 1.0));
    Vector3 mean = Vector3::Zero();
    for (const auto& [p, q] : boundary.segments) {
      const double length = (q - p).norm();
      edge.length_m += length;
      mean += length * 0.5 * (p + q);
    }
    if (edge.length_m <= 0.0) continue;
    mean /= edge.length_m;
    // The boundary may be curved: put the midpoint on it, nearest the length-weighted mean.
    double best = 1e300;
    Eigen::Matrix3d scatter = Eigen::Matrix3d::Zero();
    for (const auto& [p, q] : boundary.segments) {
      const Vector3 c = 0.5 * (p + q);
      // Closest point of this segment to the mean.
      const Vector3 d = q - p;
      const double t = d.squaredNorm() > 0 ? std::clamp((mean - p).dot(d) / d.squaredNorm(), 0.0, 1.0) : 0.0;
      const Vector3 foot = p + t * d;
      if ((foot - mean).squaredNorm() < best) best = (foot - mean).squaredNorm(), edge.midpoint = foot;
      scatter += (c - mean) * (c - mean).transpose() * d.norm();
    }
    Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> solver(scatter);
    Vector3 along = solver.eigenvectors().col(2);
    const Vector3 crease = na.cross(nb);
    edge.direction = crease.norm() > 0.3 ? Vector3(crease.normalized()) : along;
    // Deterministic sign: the edge runs along the boundary's principal direction.
    if (edge.direction.dot(along) < 0) edge.direction = -edge.direction;
    if (along.cwiseAbs().maxCoeff() > 0) {
      Eigen::Index axis;
      along.cwiseAbs().maxCoeff(&axis);
      if (along[axis] < 0) edge.direction = -edge.direction;
    }
    if (edge.dihedral_rad >= settings.min_edge_dihedral_rad && edge.length_m >= settings.min_edge_length_m)
      attributes.edges.push_back(edge);
  }
  for (auto& list : attributes.face_adjacency) std::sort(list.begin(), list.end());

  sample_surface(mesh, settings.sample_spacing_m, std::hash<std::string>{}(stone.id), attributes.samples,
                 attributes.sample_normals);
  std::vector<Vector3> midpoints;
  for (const auto& e : attributes.edges) midpoints.push_back(e.midpoint);
  attributes.edge_descriptors =
      detail::compute_fpfh(attributes.samples, attributes.sample_normals, midpoints, settings.fpfh_radius_m);
  attributes.hull = physics::compute_simplified_hull(mesh.vertices, settings.hull_level);
  attributes.caster = std::make_shared<model::RayCaster>();
  attributes.caster->add_mesh(mesh);
  attributes.caster->commit();
  return attributes;
}

}  // namespace drystone::planner
