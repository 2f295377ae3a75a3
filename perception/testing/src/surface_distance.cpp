#include "drystone/perception/testing/surface_distance.hpp"

#include <pcl/kdtree/kdtree_flann.h>
#include <pcl/point_types.h>

#include <random>

namespace drystone::perception::testing {

model::Vector3 closest_point_on_triangle(const model::Vector3& p, const model::Vector3& a, const model::Vector3& b,
                                         const model::Vector3& c) {
  const model::Vector3 ab = b - a, ac = c - a, ap = p - a;
  const double d1 = ab.dot(ap), d2 = ac.dot(ap);
  if (d1 <= 0 && d2 <= 0) return a;
  const model::Vector3 bp = p - b;
  const double d3 = ab.dot(bp), d4 = ac.dot(bp);
  if (d3 >= 0 && d4 <= d3) return b;
  const double vc = d1 * d4 - d3 * d2;
  if (vc <= 0 && d1 >= 0 && d3 <= 0) return a + ab * (d1 / (d1 - d3));
  const model::Vector3 cp = p - c;
  const double d5 = ab.dot(cp), d6 = ac.dot(cp);
  if (d6 >= 0 && d5 <= d6) return c;
  const double vb = d5 * d2 - d1 * d6;
  if (vb <= 0 && d2 >= 0 && d6 <= 0) return a + ac * (d2 / (d2 - d6));
  const double va = d3 * d6 - d5 * d4;
  if (va <= 0 && (d4 - d3) >= 0 && (d5 - d6) >= 0) return b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6)));
  const double denom = 1.0 / (va + vb + vc);
  return a + ab * (vb * denom) + ac * (vc * denom);
}

struct SurfaceDistance::Impl {
  model::TriangleMesh mesh;
  pcl::KdTreeFLANN<pcl::PointXYZ> tree;
  int k{16};
};

SurfaceDistance::SurfaceDistance(const model::TriangleMesh& mesh, int candidates) : impl_(std::make_unique<Impl>()) {
  impl_->mesh = mesh;
  impl_->k = candidates;
  auto centroids = pcl::make_shared<pcl::PointCloud<pcl::PointXYZ>>();
  for (std::size_t f = 0; f < mesh.faces.size(); ++f) {
    const model::Vector3 c = mesh.face_centroid(f);
    centroids->push_back(pcl::PointXYZ(float(c.x()), float(c.y()), float(c.z())));
  }
  impl_->tree.setInputCloud(centroids);
}
SurfaceDistance::~SurfaceDistance() = default;

double SurfaceDistance::distance(const model::Vector3& p) const {
  pcl::Indices idx;
  std::vector<float> d2;
  impl_->tree.nearestKSearch(pcl::PointXYZ(float(p.x()), float(p.y()), float(p.z())), impl_->k, idx, d2);
  double best = 1e300;
  for (int f : idx) {
    const auto& face = impl_->mesh.faces[f];
    const auto& v = impl_->mesh.vertices;
    best = std::min(best, (closest_point_on_triangle(p, v[face[0]], v[face[1]], v[face[2]]) - p).norm());
  }
  return best;
}

double SurfaceDistance::mean_distance(const model::PointCloud& cloud) const {
  if (cloud.empty()) return 0.0;
  double sum = 0.0;
  for (const auto& q : cloud) sum += distance(q.as_vector());
  return sum / double(cloud.size());
}

namespace {
model::PointCloud samples(const model::TriangleMesh& mesh, std::size_t count, std::uint64_t seed) {
  std::vector<double> cumulative(mesh.faces.size());
  double total = 0.0;
  for (std::size_t f = 0; f < mesh.faces.size(); ++f) cumulative[f] = (total += mesh.face_area(f));
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  model::PointCloud out;
  for (std::size_t i = 0; i < count; ++i) {
    const auto f = std::min<std::size_t>(std::lower_bound(cumulative.begin(), cumulative.end(), u(rng) * total) -
                                             cumulative.begin(),
                                         mesh.faces.size() - 1);
    double a = u(rng), b = u(rng);
    if (a + b > 1) a = 1 - a, b = 1 - b;
    const auto& v = mesh.vertices;
    const auto& face = mesh.faces[f];
    out.push_back(model::Vector3(v[face[0]] + a * (v[face[1]] - v[face[0]]) + b * (v[face[2]] - v[face[0]])));
  }
  return out;
}
}  // namespace

double mean_surface_distance(const model::TriangleMesh& a, const model::TriangleMesh& b, std::size_t count) {
  const SurfaceDistance to_a(a), to_b(b);
  return 0.5 * (to_b.mean_distance(samples(a, count, 1)) + to_a.mean_distance(samples(b, count, 2)));
}

}  // namespace drystone::perception::testing
