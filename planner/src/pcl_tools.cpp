// The only translation unit of the planner that includes PCL (FPFH features, ICP).
#include "pcl_tools.hpp"

#include <pcl/features/fpfh.h>
#include <pcl/kdtree/kdtree_flann.h>
#include <pcl/registration/icp.h>
#include <pcl/search/kdtree.h>

namespace drystone::planner::detail {
namespace {

pcl::PointCloud<pcl::PointNormal>::Ptr to_point_normals(const std::vector<model::Vector3>& points,
                                                        const std::vector<model::Vector3>& normals) {
  auto cloud = pcl::make_shared<pcl::PointCloud<pcl::PointNormal>>();
  cloud->resize(points.size());
  for (std::size_t i = 0; i < points.size(); ++i) {
    auto& p = (*cloud)[i];
    p.x = float(points[i].x());
    p.y = float(points[i].y());
    p.z = float(points[i].z());
    p.normal_x = float(normals[i].x());
    p.normal_y = float(normals[i].y());
    p.normal_z = float(normals[i].z());
  }
  return cloud;
}

}  // namespace

std::vector<Fpfh> compute_fpfh(const std::vector<model::Vector3>& surface_points,
                               const std::vector<model::Vector3>& surface_normals,
                               const std::vector<model::Vector3>& query_points, double radius_m) {
  std::vector<Fpfh> out(query_points.size());
  for (auto& f : out) f.fill(0.f);
  if (query_points.empty() || surface_points.size() < 5) return out;
  auto surface = pcl::make_shared<pcl::PointCloud<pcl::PointXYZ>>();
  auto normals = pcl::make_shared<pcl::PointCloud<pcl::Normal>>();
  surface->resize(surface_points.size());
  normals->resize(surface_points.size());
  for (std::size_t i = 0; i < surface_points.size(); ++i) {
    (*surface)[i] = pcl::PointXYZ(float(surface_points[i].x()), float(surface_points[i].y()), float(surface_points[i].z()));
    (*normals)[i] = pcl::Normal(float(surface_normals[i].x()), float(surface_normals[i].y()), float(surface_normals[i].z()));
  }
  auto queries = pcl::make_shared<pcl::PointCloud<pcl::PointXYZ>>();
  for (const auto& q : query_points) queries->push_back(pcl::PointXYZ(float(q.x()), float(q.y()), float(q.z())));
  pcl::FPFHEstimation<pcl::PointXYZ, pcl::Normal, pcl::FPFHSignature33> fpfh;
  fpfh.setInputCloud(queries);
  fpfh.setSearchSurface(surface);
  fpfh.setInputNormals(normals);
  fpfh.setSearchMethod(pcl::make_shared<pcl::search::KdTree<pcl::PointXYZ>>());
  fpfh.setRadiusSearch(radius_m);
  pcl::PointCloud<pcl::FPFHSignature33> features;
  fpfh.compute(features);
  for (std::size_t i = 0; i < features.size() && i < out.size(); ++i) {
    bool finite = true;
    for (int b = 0; b < 33; ++b) finite = finite && std::isfinite(features[i].histogram[b]);
    if (!finite) continue;  // PCL marks queries without enough neighbours with NaN
    std::copy(features[i].histogram, features[i].histogram + 33, out[i].begin());
  }
  return out;
}

IcpOutcome point_to_plane_icp(const std::vector<model::Vector3>& source_points,
                              const std::vector<model::Vector3>& source_normals,
                              const std::vector<model::Vector3>& target_points,
                              const std::vector<model::Vector3>& target_normals, double max_correspondence_m,
                              int max_iterations) {
  IcpOutcome outcome;
  if (source_points.size() < 10 || target_points.size() < 10) return outcome;
  auto source = to_point_normals(source_points, source_normals);
  auto target = to_point_normals(target_points, target_normals);
  // Point-to-point (SVD) ICP: a stone in the rim corner is matched against two planes, which
  // leaves the slide along the edge unconstrained; PCL's point-to-plane LLS solve turns that
  // rank deficiency into NaN, while the SVD estimate stays well defined.
  pcl::IterativeClosestPoint<pcl::PointNormal, pcl::PointNormal> icp;
  icp.setInputSource(source);
  icp.setInputTarget(target);
  icp.setMaxCorrespondenceDistance(max_correspondence_m);
  icp.setMaximumIterations(max_iterations);
  icp.setTransformationEpsilon(1e-8);
  icp.setEuclideanFitnessEpsilon(1e-8);
  pcl::PointCloud<pcl::PointNormal> aligned;
  icp.align(aligned);
  outcome.converged = icp.hasConverged();
  const Eigen::Matrix4d correction = icp.getFinalTransformation().cast<double>();
  // A degenerate point-to-plane system (e.g. all target normals parallel) can yield NaN.
  if (!correction.allFinite()) {
    outcome.converged = false;
    return outcome;
  }
  outcome.target_T_source.matrix() = correction;
  for (const auto& p : aligned) {
    if (!std::isfinite(p.x) || !std::isfinite(p.y) || !std::isfinite(p.z)) {
      outcome.converged = false;
      return outcome;
    }
  }
  // Fitness and inlier share over correspondences within range, after alignment.
  pcl::KdTreeFLANN<pcl::PointNormal> tree;
  tree.setInputCloud(target);
  std::vector<int> index(1);
  std::vector<float> distance(1);
  double sum = 0.0;
  std::size_t inliers = 0;
  const double max_sq = max_correspondence_m * max_correspondence_m;
  for (const auto& p : aligned) {
    if (tree.nearestKSearch(p, 1, index, distance) > 0 && distance[0] <= max_sq) {
      sum += distance[0];
      ++inliers;
    }
  }
  outcome.inlier_fraction = double(inliers) / double(aligned.size());
  outcome.fitness_m2 = inliers > 0 ? sum / double(inliers) : std::numeric_limits<double>::infinity();
  return outcome;
}

}  // namespace drystone::planner::detail
