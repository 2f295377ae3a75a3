// In-grapple reconstruction: accumulate, filter, normals, Poisson, clean, trim.
#include "drystone/perception/reconstruction.hpp"

#include "drystone/model/pcl_bridge.hpp"

#include <pcl/PolygonMesh.h>
#include <pcl/conversions.h>
#include <pcl/features/normal_3d.h>
#include <pcl/filters/statistical_outlier_removal.h>
#include <pcl/filters/voxel_grid.h>
#include <pcl/kdtree/kdtree_flann.h>
#include <pcl/surface/poisson.h>

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace drystone::perception {

const char* to_string(ReconstructionStatus status) {
  switch (status) {
    case ReconstructionStatus::kOk: return "ok";
    case ReconstructionStatus::kEmptyInput: return "empty_input";
    case ReconstructionStatus::kTooFewPoints: return "too_few_points";
    case ReconstructionStatus::kPoissonFailed: return "poisson_failed";
    case ReconstructionStatus::kNotClosed: return "not_closed";
  }
  return "unknown";
}

namespace {

using Xyz = pcl::PointCloud<pcl::PointXYZ>;

model::TriangleMesh to_mesh(const pcl::PolygonMesh& polygons) {
  Xyz vertices;
  pcl::fromPCLPointCloud2(polygons.cloud, vertices);
  model::TriangleMesh mesh;
  mesh.vertices.reserve(vertices.size());
  for (const auto& v : vertices) mesh.vertices.emplace_back(v.x, v.y, v.z);
  for (const auto& poly : polygons.polygons) {
    // Fan-triangulate (Poisson with output_polygons = false gives triangles already).
    for (std::size_t k = 1; k + 1 < poly.vertices.size(); ++k)
      mesh.faces.push_back({static_cast<std::int32_t>(poly.vertices[0]), static_cast<std::int32_t>(poly.vertices[k]),
                            static_cast<std::int32_t>(poly.vertices[k + 1])});
  }
  return mesh;
}

}  // namespace

ReconstructionResult reconstruct_from_cloud(const model::PointCloud& cloud_grapple,
                                            std::span<const ConvexPolytope> grapple_geometry, const std::string& stone_id,
                                            const ReconstructionParams& p) {
  ReconstructionResult r;
  r.input_points = cloud_grapple.size();
  model::PointCloud cloud = cloud_grapple;
  r.dropped_non_finite = drop_non_finite(cloud);
  {
    auto& pts = cloud.points();
    const auto before = pts.size();
    const double r2 = p.roi_radius_m * p.roi_radius_m;
    pts.erase(std::remove_if(pts.begin(), pts.end(),
                             [&](const model::CloudPoint& q) { return (q.as_vector() - p.roi_center_grapple_m).squaredNorm() > r2; }),
              pts.end());
    r.dropped_outside_roi = before - pts.size();
  }
  r.dropped_self = remove_points_inside(cloud, grapple_geometry, p.self_filter_margin_m);
  if (cloud.empty()) {
    r.status = ReconstructionStatus::kEmptyInput;
    r.message = "reconstruction: no stone points near the grapple (" + std::to_string(r.input_points) + " in, " +
                std::to_string(r.dropped_non_finite) + " NaN/Inf, " + std::to_string(r.dropped_outside_roi) +
                " outside the " + std::to_string(p.roi_radius_m) + " m region, " + std::to_string(r.dropped_self) +
                " on the grapple); is a stone held and in view of the LiDARs?";
    return r;
  }

  // Even density first: Poisson weights samples, and overlapping passes would dominate otherwise.
  auto raw = model::to_pcl(cloud);
  auto down = pcl::make_shared<Xyz>();
  pcl::VoxelGrid<pcl::PointXYZ> grid;
  grid.setInputCloud(raw);
  grid.setLeafSize(float(p.voxel_size_m), float(p.voxel_size_m), float(p.voxel_size_m));
  grid.filter(*down);
  auto clean = pcl::make_shared<Xyz>();
  if (down->size() > std::size_t(p.outlier_neighbours) + 1) {
    pcl::StatisticalOutlierRemoval<pcl::PointXYZ> sor;
    sor.setInputCloud(down);
    sor.setMeanK(p.outlier_neighbours);
    sor.setStddevMulThresh(p.outlier_stddev);
    sor.filter(*clean);
  } else {
    *clean = *down;
  }
  r.points_grapple = model::from_pcl(*clean);
  if (clean->size() < p.min_points) {
    r.status = ReconstructionStatus::kTooFewPoints;
    r.message = "reconstruction: only " + std::to_string(clean->size()) + " stone points after filtering (need " +
                std::to_string(p.min_points) + "); scan the stone longer or closer to the LiDARs";
    return r;
  }

  // Normals, oriented away from the centroid (stones are compact, nearly star-shaped about it).
  pcl::NormalEstimation<pcl::PointXYZ, pcl::Normal> ne;
  ne.setInputCloud(clean);
  ne.setSearchMethod(pcl::make_shared<pcl::search::KdTree<pcl::PointXYZ>>());
  ne.setKSearch(p.normal_neighbours);
  pcl::PointCloud<pcl::Normal> normals;
  ne.compute(normals);
  const Eigen::Vector3f centroid = r.points_grapple.centroid().cast<float>();
  auto oriented = pcl::make_shared<pcl::PointCloud<pcl::PointNormal>>();
  oriented->reserve(clean->size());
  for (std::size_t i = 0; i < clean->size(); ++i) {
    Eigen::Vector3f n = normals[i].getNormalVector3fMap();
    if (!n.allFinite() || n.squaredNorm() < 0.5f) continue;
    const Eigen::Vector3f q = (*clean)[i].getVector3fMap();
    if (n.dot(q - centroid) < 0.f) n = -n;
    pcl::PointNormal pn;
    pn.getVector3fMap() = q;
    pn.getNormalVector3fMap() = n;
    oriented->push_back(pn);
  }

  pcl::Poisson<pcl::PointNormal> poisson;
  poisson.setDepth(p.poisson_depth);
  poisson.setPointWeight(p.poisson_point_weight);
  poisson.setSamplesPerNode(p.poisson_samples_per_node);
  poisson.setManifold(true);
  poisson.setOutputPolygons(false);
  poisson.setInputCloud(oriented);
  pcl::PolygonMesh polygons;
  poisson.reconstruct(polygons);
  r.mesh_grapple = to_mesh(polygons);
  if (r.mesh_grapple.empty()) {
    r.status = ReconstructionStatus::kPoissonFailed;
    r.message = "reconstruction: Poisson produced no surface from " + std::to_string(oriented->size()) + " points";
    return r;
  }
  // Marching cubes leaves slivers whose vertices nearly coincide; dropping them as degenerate
  // would open holes, merging their vertices first collapses them cleanly.
  const double cell = r.points_grapple.bounds().size().maxCoeff() / double(1 << p.poisson_depth);
  model::weld_vertices(r.mesh_grapple, 0.05 * cell);
  const auto poisson_report = model::clean_stone_mesh(r.mesh_grapple);

  // Trim to the support: Poisson extrapolates where nothing was measured (behind the jaws, the
  // unseen underside). Vertices farther than trim_distance_m from every point are moved towards
  // the centroid by the excess: moving instead of deleting keeps the surface closed, and moving
  // radially (not onto the nearest point) keeps neighbouring vertices apart, so no face collapses.
  pcl::KdTreeFLANN<pcl::PointXYZ> tree;
  tree.setInputCloud(clean);
  pcl::Indices k(1);
  std::vector<float> d2(1);
  std::size_t trimmed = 0;
  const Eigen::Vector3d c = centroid.cast<double>();
  for (auto& v : r.mesh_grapple.vertices) {
    const pcl::PointXYZ q(float(v.x()), float(v.y()), float(v.z()));
    if (tree.nearestKSearch(q, 1, k, d2) < 1) continue;
    const double d = std::sqrt(double(d2[0]));
    if (d <= p.trim_distance_m) continue;
    const Eigen::Vector3d radial = v - c;
    const double length = radial.norm();
    if (length <= 0.0) continue;
    v = c + radial * (std::max(0.2 * length, length - (d - p.trim_distance_m)) / length);
    ++trimmed;
  }
  r.trimmed_vertex_fraction =
      r.mesh_grapple.vertices.empty() ? 0.0 : double(trimmed) / double(r.mesh_grapple.vertices.size());
  model::weld_vertices(r.mesh_grapple, 1e-4);
  r.report = model::clean_stone_mesh(r.mesh_grapple);
  if (!r.report.is_valid_solid()) {
    r.status = ReconstructionStatus::kNotClosed;
    r.message = std::string("reconstruction: the surface is not a closed solid") +
                (poisson_report.closed() ? " after trimming (" : " (Poisson output already open; ") + std::to_string(r.report.boundary_edges) + " boundary edges, " + std::to_string(r.report.non_manifold_edges) + " non-manifold edges, " +
                std::to_string(r.report.components) + " components); not added to the inventory";
    return r;
  }
  try {
    model::Stone stone = model::make_stone(stone_id, r.mesh_grapple, p.density_kg_m3);
    r.grapple_T_stone = stone.canonical_T_source.inverse();
    r.stone = std::move(stone);
  } catch (const std::invalid_argument& e) {
    r.status = ReconstructionStatus::kNotClosed;
    r.message = std::string("reconstruction: the surface is not a valid stone: ") + e.what();
    return r;
  }
  r.status = ReconstructionStatus::kOk;
  r.message = "reconstruction: closed mesh, " + std::to_string(r.mesh_grapple.faces.size()) + " faces, " +
              std::to_string(r.stone->mass_properties.volume) + " m3, " + std::to_string(r.stone->mass()) + " kg from " +
              std::to_string(clean->size()) + " points (" + std::to_string(int(100.0 * r.trimmed_vertex_fraction)) +
              "% of vertices trimmed to the support)";
  return r;
}

ReconstructionResult reconstruct_held_stone(std::span<const GrappleScan> scans,
                                            std::span<const ConvexPolytope> grapple_geometry, const std::string& stone_id,
                                            const ReconstructionParams& p) {
  model::PointCloud accumulated;
  std::size_t total = 0;
  for (const auto& s : scans) total += s.points_site.size();
  accumulated.reserve(total);
  for (const auto& s : scans) {
    if (!s.site_T_grapple.matrix().allFinite()) continue;  // a bad pose sample: skip the scan
    accumulated.append(s.points_site.transformed(s.site_T_grapple.inverse()));
  }
  auto r = reconstruct_from_cloud(accumulated, grapple_geometry, stone_id, p);
  r.input_points = total;
  return r;
}

}  // namespace drystone::perception
