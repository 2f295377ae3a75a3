// Stone detection: tile-wise RANSAC ground planes, Euclidean clusters, association.
#include "drystone/perception/detection.hpp"

#include "drystone/model/assert.hpp"
#include "drystone/model/pcl_bridge.hpp"
#include "drystone/perception/self_filter.hpp"
#include "pcl_ops.hpp"

#include <pcl/ModelCoefficients.h>
#include <pcl/kdtree/kdtree_flann.h>
#include <pcl/search/kdtree.h>
#include <pcl/segmentation/extract_clusters.h>
#include <pcl/segmentation/sac_segmentation.h>

#include <Eigen/Eigenvalues>

#include <algorithm>
#include <cmath>
#include <numeric>

namespace drystone::perception {

const char* to_string(DetectionStatus status) {
  switch (status) {
    case DetectionStatus::kOk: return "ok";
    case DetectionStatus::kEmptyInput: return "empty_input";
    case DetectionStatus::kTooFewPoints: return "too_few_points";
    case DetectionStatus::kNoGround: return "no_ground";
  }
  return "unknown";
}

namespace detail {

std::optional<Plane> fit_ground_plane(const PclCloud::ConstPtr& cloud, const std::vector<int>& indices,
                                      double threshold_m, double max_tilt_rad, int iterations,
                                      std::vector<int>* inliers) {
  const std::size_t n = indices.empty() ? cloud->size() : indices.size();
  if (n < 3) return std::nullopt;
  pcl::SACSegmentation<pcl::PointXYZ> seg;  // random = false: fixed seed, reproducible
  seg.setOptimizeCoefficients(true);
  seg.setModelType(pcl::SACMODEL_PERPENDICULAR_PLANE);
  seg.setMethodType(pcl::SAC_RANSAC);
  seg.setAxis(Eigen::Vector3f::UnitZ());
  seg.setEpsAngle(max_tilt_rad);
  seg.setDistanceThreshold(threshold_m);
  seg.setMaxIterations(iterations);
  seg.setInputCloud(cloud);
  if (!indices.empty()) seg.setIndices(pcl::make_shared<pcl::Indices>(indices.begin(), indices.end()));
  pcl::PointIndices in;
  pcl::ModelCoefficients coefficients;
  seg.segment(in, coefficients);
  if (in.indices.size() < 3 || coefficients.values.size() != 4) return std::nullopt;
  Plane plane;
  plane.normal = Eigen::Vector3d(coefficients.values[0], coefficients.values[1], coefficients.values[2]);
  const double norm = plane.normal.norm();
  if (!(norm > 0.0)) return std::nullopt;
  plane.normal /= norm;
  plane.d = coefficients.values[3] / norm;
  if (plane.normal.z() < 0.0) {
    plane.normal = -plane.normal;
    plane.d = -plane.d;
  }
  // The least-squares refinement may tilt past the RANSAC constraint on tiny tiles.
  if (std::acos(std::clamp(plane.normal.z(), -1.0, 1.0)) > max_tilt_rad + 1e-6) return std::nullopt;
  if (inliers) inliers->assign(in.indices.begin(), in.indices.end());
  return plane;
}

void drop_points_near(std::vector<Eigen::Vector3d>& points,
                      const std::vector<Eigen::Vector3d>& surface, double margin_m) {
  if (surface.empty() || points.empty()) return;
  auto cloud = pcl::make_shared<PclCloud>();
  for (const auto& q : surface)
    cloud->push_back(pcl::PointXYZ(float(q.x()), float(q.y()), float(q.z())));
  pcl::KdTreeFLANN<pcl::PointXYZ> tree;
  tree.setInputCloud(cloud);
  pcl::Indices k(1);
  std::vector<float> d2(1);
  const float margin2 = float(margin_m * margin_m);
  points.erase(std::remove_if(points.begin(), points.end(),
                              [&](const Eigen::Vector3d& q) {
                                const pcl::PointXYZ s(float(q.x()), float(q.y()), float(q.z()));
                                return tree.nearestKSearch(s, 1, k, d2) > 0 && d2[0] < margin2;
                              }),
               points.end());
}

std::vector<std::vector<int>> euclidean_clusters(const PclCloud::ConstPtr& cloud, double tolerance_m,
                                                 std::size_t min_points, std::size_t max_points) {
  std::vector<std::vector<int>> out;
  if (cloud->empty()) return out;
  auto tree = pcl::make_shared<pcl::search::KdTree<pcl::PointXYZ>>();
  tree->setInputCloud(cloud);
  pcl::EuclideanClusterExtraction<pcl::PointXYZ> ec;
  ec.setClusterTolerance(tolerance_m);
  ec.setMinClusterSize(static_cast<pcl::uindex_t>(std::max<std::size_t>(1, min_points)));
  ec.setMaxClusterSize(static_cast<pcl::uindex_t>(max_points));
  ec.setSearchMethod(tree);
  ec.setInputCloud(cloud);
  std::vector<pcl::PointIndices> clusters;
  ec.extract(clusters);
  for (auto& c : clusters) out.emplace_back(c.indices.begin(), c.indices.end());
  return out;
}

}  // namespace detail

namespace {

using detail::Plane;

struct TileGrid {
  Eigen::Vector2d origin;
  double size{1.0};
  int nx{0}, ny{0};
  int index(double x, double y) const {
    const int i = std::clamp(static_cast<int>(std::floor((x - origin.x()) / size)), 0, nx - 1);
    const int j = std::clamp(static_cast<int>(std::floor((y - origin.y()) / size)), 0, ny - 1);
    return j * nx + i;
  }
  Eigen::Vector2d center(int t) const {
    return origin + size * Eigen::Vector2d((t % nx) + 0.5, (t / nx) + 0.5);
  }
};

std::vector<int> neighbours(const TileGrid& g, int t) {
  std::vector<int> out;
  const int i = t % g.nx, j = t / g.nx;
  for (int dj = -1; dj <= 1; ++dj)
    for (int di = -1; di <= 1; ++di) {
      if (di == 0 && dj == 0) continue;
      const int a = i + di, b = j + dj;
      if (a >= 0 && b >= 0 && a < g.nx && b < g.ny) out.push_back(b * g.nx + a);
    }
  return out;
}

// Fits one tile's ground plane. A candidate with many points clearly below it is the top of a
// stone (or of the wall), not the ground: its inliers are set aside and RANSAC runs again.
std::optional<Plane> fit_tile(const detail::PclCloud::ConstPtr& cloud, std::vector<int> indices,
                              const DetectionParams& p) {
  for (int attempt = 0; attempt < 4 && indices.size() >= p.min_tile_points; ++attempt) {
    std::vector<int> inliers;
    const auto plane =
        detail::fit_ground_plane(cloud, indices, p.ground_distance_m, p.ground_max_tilt_rad, p.ransac_iterations, &inliers);
    if (!plane) return std::nullopt;
    std::size_t below = 0;
    for (int i : indices)
      if (plane->signed_distance((*cloud)[i].getVector3fMap().cast<double>()) < -3.0 * p.ground_distance_m) ++below;
    if (double(below) <= p.max_below_fraction * double(indices.size())) return plane;
    std::sort(inliers.begin(), inliers.end());
    std::vector<int> rest;
    std::set_difference(indices.begin(), indices.end(), inliers.begin(), inliers.end(), std::back_inserter(rest));
    indices = std::move(rest);
  }
  return std::nullopt;
}

double median(std::vector<double> v) {
  std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
  return v[v.size() / 2];
}

}  // namespace

std::vector<std::string> associate_detections(std::vector<Detection>& detections,
                                              std::span<const InventoryPrior> inventory, const DetectionParams& p) {
  struct Candidate {
    double cost;
    std::size_t detection, prior;
  };
  std::vector<Candidate> candidates;
  for (std::size_t d = 0; d < detections.size(); ++d) {
    const auto& det = detections[d];
    const Eigen::Vector3d det_size = det.box.extents();
    for (std::size_t s = 0; s < inventory.size(); ++s) {
      const Eigen::Vector3d prior = inventory[s].site_T_stone.translation();
      const double distance = (det.box.pose.translation().head<2>() - prior.head<2>()).norm();
      if (distance > p.association_max_distance_m) continue;
      // Compare sorted extents: the detection's box axes are not the canonical axes.
      Eigen::Vector3d a = det_size, b = inventory[s].extents_m;
      std::sort(a.data(), a.data() + 3);
      std::sort(b.data(), b.data() + 3);
      // Only the two larger extents are seen reliably from above.
      const double size_difference = (a.tail<2>() - b.tail<2>()).cwiseAbs().sum() / 2.0;
      candidates.push_back({distance + p.association_size_weight * size_difference, d, s});
    }
  }
  std::sort(candidates.begin(), candidates.end(), [](const Candidate& x, const Candidate& y) {
    return x.cost != y.cost ? x.cost < y.cost : std::tie(x.detection, x.prior) < std::tie(y.detection, y.prior);
  });
  std::vector<bool> detection_used(detections.size(), false), prior_used(inventory.size(), false);
  for (const auto& c : candidates) {
    if (detection_used[c.detection] || prior_used[c.prior]) continue;
    detection_used[c.detection] = prior_used[c.prior] = true;
    detections[c.detection].stone_id = inventory[c.prior].id;
    detections[c.detection].association_cost = c.cost;
  }
  std::vector<std::string> unmatched;
  for (std::size_t s = 0; s < inventory.size(); ++s)
    if (!prior_used[s]) unmatched.push_back(inventory[s].id);
  return unmatched;
}

DetectionResult detect_stones(const model::PointCloud& map_site, std::span<const InventoryPrior> inventory,
                              const DetectionParams& p) {
  DetectionResult result;
  result.input_points = map_site.size();
  model::PointCloud cloud = map_site;
  result.dropped_non_finite = drop_non_finite(cloud);
  if (!p.region.empty()) {
    auto& pts = cloud.points();
    pts.erase(std::remove_if(pts.begin(), pts.end(), [&](const model::CloudPoint& q) { return !p.region.contains(q.as_vector()); }),
              pts.end());
  }
  if (cloud.empty()) {
    result.status = DetectionStatus::kEmptyInput;
    result.message = "detection: no valid map points" +
                     std::string(p.region.empty() ? "" : " inside the search region") +
                     (result.dropped_non_finite ? " (" + std::to_string(result.dropped_non_finite) + " NaN/Inf dropped)" : "");
    result.unmatched_stones = associate_detections(result.detections, inventory, p);
    return result;
  }
  if (cloud.size() < 3 * p.min_tile_points) {
    result.status = DetectionStatus::kTooFewPoints;
    result.message = "detection: only " + std::to_string(cloud.size()) + " map points; at least " +
                     std::to_string(3 * p.min_tile_points) + " are needed to find the ground";
    result.unmatched_stones = associate_detections(result.detections, inventory, p);
    return result;
  }
  const auto pcl_cloud = model::to_pcl(cloud);
  const model::Aabb bounds = cloud.bounds();
  TileGrid grid;
  grid.origin = bounds.min.head<2>();
  grid.size = p.tile_size_m;
  grid.nx = std::max(1, static_cast<int>(std::ceil((bounds.max.x() - bounds.min.x()) / p.tile_size_m + 1e-9)));
  grid.ny = std::max(1, static_cast<int>(std::ceil((bounds.max.y() - bounds.min.y()) / p.tile_size_m + 1e-9)));
  const int tiles = grid.nx * grid.ny;
  std::vector<std::vector<int>> tile_points(tiles);
  std::vector<int> tile_of(cloud.size());
  for (std::size_t i = 0; i < cloud.size(); ++i) {
    tile_of[i] = grid.index(cloud[i].x, cloud[i].y);
    tile_points[tile_of[i]].push_back(static_cast<int>(i));
  }

  std::vector<std::optional<Plane>> planes(tiles);
  for (int t = 0; t < tiles; ++t)
    if (tile_points[t].size() >= p.min_tile_points) planes[t] = fit_tile(pcl_cloud, tile_points[t], p);

  // A tile whose plane stands clearly above its neighbours' (a tile covered by one big stone) is
  // rejected; then empty and rejected tiles borrow the median neighbour plane, pass by pass.
  std::vector<std::optional<Plane>> checked = planes;
  for (int t = 0; t < tiles; ++t) {
    if (!planes[t]) continue;
    const Eigen::Vector2d c = grid.center(t);
    std::vector<double> heights;
    for (int n : neighbours(grid, t))
      if (planes[n]) heights.push_back(planes[n]->height_at(c.x(), c.y()));
    if (heights.size() >= 2 && planes[t]->height_at(c.x(), c.y()) - median(heights) > p.max_tile_step_m) checked[t].reset();
  }
  if (std::none_of(checked.begin(), checked.end(), [](const auto& q) { return q.has_value(); })) {
    result.status = DetectionStatus::kNoGround;
    result.message = "detection: no ground plane found in any " + std::to_string(p.tile_size_m) +
                     " m tile (is the ground in view?)";
    result.unmatched_stones = associate_detections(result.detections, inventory, p);
    return result;
  }
  for (bool changed = true; changed;) {
    changed = false;
    auto next = checked;
    for (int t = 0; t < tiles; ++t) {
      if (checked[t]) continue;
      const Eigen::Vector2d c = grid.center(t);
      std::vector<std::pair<double, int>> options;
      for (int n : neighbours(grid, t))
        if (checked[n]) options.emplace_back(checked[n]->height_at(c.x(), c.y()), n);
      if (options.empty()) continue;
      std::sort(options.begin(), options.end());
      next[t] = checked[options[(options.size() - 1) / 2].second];
      changed = true;
    }
    checked = std::move(next);
  }

  // Classify: above the tile's ground plane by more than the RANSAC distance -> object.
  std::vector<double> height(cloud.size(), 0.0);
  auto objects = pcl::make_shared<detail::PclCloud>();
  std::vector<int> object_source;
  for (std::size_t i = 0; i < cloud.size(); ++i) {
    height[i] = checked[tile_of[i]]->signed_distance(cloud[i].as_vector());
    if (height[i] > p.ground_distance_m) {
      objects->push_back((*pcl_cloud)[i]);
      object_source.push_back(static_cast<int>(i));
    }
  }
  result.object_points = objects->size();
  result.ground_points = cloud.size() - objects->size();

  for (const auto& cluster : detail::euclidean_clusters(objects, p.cluster_tolerance_m, p.min_cluster_points,
                                                         p.max_cluster_points)) {
    Detection det;
    double top = 0.0;
    std::vector<model::Vector3> pts;
    pts.reserve(cluster.size());
    for (int k : cluster) {
      const int i = object_source[k];
      pts.push_back(cloud[i].as_vector());
      top = std::max(top, height[i]);
    }
    det.points = model::PointCloud(pts);
    det.centroid = det.points.centroid();
    det.height_above_ground_m = top;
    // Yaw from the xy covariance; z from the local ground to the top.
    Eigen::Matrix2d cov = Eigen::Matrix2d::Zero();
    for (const auto& q : pts) {
      const Eigen::Vector2d d = q.head<2>() - det.centroid.head<2>();
      cov += d * d.transpose();
    }
    Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> eig(cov);
    const Eigen::Vector2d major = eig.eigenvectors().col(1);
    const double yaw = std::atan2(major.y(), major.x());
    const Eigen::Matrix3d r = Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()).toRotationMatrix();
    Eigen::Vector3d lo = Eigen::Vector3d::Constant(1e300), hi = Eigen::Vector3d::Constant(-1e300);
    for (const auto& q : pts) {
      const Eigen::Vector3d l = r.transpose() * q;
      lo = lo.cwiseMin(l);
      hi = hi.cwiseMax(l);
    }
    const auto& ground = checked[grid.index(det.centroid.x(), det.centroid.y())];
    det.ground_z_m = ground->height_at(det.centroid.x(), det.centroid.y());
    Eigen::Vector3d centre_local = 0.5 * (lo + hi);
    const double z_top = hi.z();
    const double z_bottom = std::min(lo.z(), det.ground_z_m);
    centre_local.z() = 0.5 * (z_top + z_bottom);
    det.box.pose = model::Transform::Identity();
    det.box.pose.linear() = r;
    det.box.pose.translation() = r * centre_local;
    det.box.half_extents = 0.5 * Eigen::Vector3d(hi.x() - lo.x(), hi.y() - lo.y(), z_top - z_bottom);
    if (top < p.min_object_height_m || det.box.extents().head<2>().maxCoeff() > p.max_object_extent_m) {
      ++result.rejected_clusters;
      continue;
    }
    result.detections.push_back(std::move(det));
  }
  // Deterministic output order: by x then y of the centroid.
  std::sort(result.detections.begin(), result.detections.end(), [](const Detection& a, const Detection& b) {
    return a.centroid.x() != b.centroid.x() ? a.centroid.x() < b.centroid.x() : a.centroid.y() < b.centroid.y();
  });
  result.unmatched_stones = associate_detections(result.detections, inventory, p);
  result.status = DetectionStatus::kOk;
  const auto associated = std::count_if(result.detections.begin(), result.detections.end(),
                                        [](const Detection& d) { return d.stone_id.has_value(); });
  result.message = "detection: " + std::to_string(result.detections.size()) + " stones (" + std::to_string(associated) +
                   " associated, " + std::to_string(result.unmatched_stones.size()) + " inventory stones not seen, " +
                   std::to_string(result.rejected_clusters) + " clusters rejected)";
  return result;
}

DetectionResult detect_unexplained_objects(const model::PointCloud& map_site,
                                           std::span<const KnownStonePose> known,
                                           double explained_margin_m,
                                           const DetectionParams& params) {
  // The known stones' surfaces sampled densely enough that a point on one is within the margin
  // of a sample (spacing 0.6 margin, as refine_in_map's removal of refined stones).
  const double spacing = 0.6 * explained_margin_m;
  std::vector<Eigen::Vector3d> surface;
  for (std::size_t n = 0; n < known.size(); ++n) {
    const auto& k = known[n];
    DRYSTONE_DEMAND(k.stone != nullptr,
                    "detect_unexplained_objects: KnownStonePose without a stone");
    const auto count =
        static_cast<std::size_t>(k.stone->mesh.surface_area() / (spacing * spacing)) + 1;
    for (const auto& q : detail::sample_surface(k.stone->mesh, count, 0x5eedULL + n).points)
      surface.push_back(k.frame_T_stone * q);
  }
  std::vector<Eigen::Vector3d> points;
  points.reserve(map_site.size());
  for (const auto& q : map_site) points.push_back(q.as_vector());
  detail::drop_points_near(points, surface, explained_margin_m);
  return detect_stones(model::PointCloud(points), {}, params);
}

}  // namespace drystone::perception
