// Scene map: voxel-mean accumulation with scan-to-map point-to-plane ICP.
#include "drystone/perception/scene_map.hpp"

#include "cloud_ops.hpp"
#include "drystone/model/assert.hpp"

#include <pcl/features/normal_3d.h>
#include <pcl/point_types.h>
#include <pcl/registration/icp.h>
#include <pcl/search/kdtree.h>

#include <algorithm>
#include <cmath>
#include <unordered_map>

namespace drystone::perception {

const char* to_string(MapStatus status) {
  switch (status) {
    case MapStatus::kInitialised: return "initialised";
    case MapStatus::kRegistered: return "registered";
    case MapStatus::kPriorOnly: return "prior_only";
    case MapStatus::kRegistrationRejected: return "registration_rejected";
    case MapStatus::kEmptyScan: return "empty_scan";
    case MapStatus::kTooFewPoints: return "too_few_points";
  }
  return "unknown";
}

namespace {

using NormalCloud = pcl::PointCloud<pcl::PointNormal>;

NormalCloud::Ptr with_normals(const model::PointCloud& cloud, int k) {
  auto xyz = pcl::make_shared<pcl::PointCloud<pcl::PointXYZ>>();
  xyz->resize(cloud.size());
  for (std::size_t i = 0; i < cloud.size(); ++i) (*xyz)[i] = pcl::PointXYZ(cloud[i].x, cloud[i].y, cloud[i].z);
  pcl::NormalEstimation<pcl::PointXYZ, pcl::Normal> ne;
  ne.setInputCloud(xyz);
  ne.setSearchMethod(pcl::make_shared<pcl::search::KdTree<pcl::PointXYZ>>());
  ne.setKSearch(std::min<int>(k, static_cast<int>(cloud.size()) - 1));
  pcl::PointCloud<pcl::Normal> normals;
  ne.compute(normals);
  auto out = pcl::make_shared<NormalCloud>();
  out->reserve(cloud.size());
  for (std::size_t i = 0; i < cloud.size(); ++i) {
    if (!std::isfinite(normals[i].normal_x)) continue;  // too few neighbours: useless for point-to-plane
    pcl::PointNormal p;
    p.x = cloud[i].x;
    p.y = cloud[i].y;
    p.z = cloud[i].z;
    p.normal_x = normals[i].normal_x;
    p.normal_y = normals[i].normal_y;
    p.normal_z = normals[i].normal_z;
    p.curvature = normals[i].curvature;
    out->push_back(p);
  }
  return out;
}

}  // namespace

struct SceneMap::Impl {
  struct Voxel {
    Eigen::Vector3d sum{Eigen::Vector3d::Zero()};
    std::uint32_t count{0};
    std::size_t order{0};
  };
  MapParams params;
  std::unordered_map<std::uint64_t, Voxel> voxels;
  std::size_t next_order{0};
  model::Transform correction{model::Transform::Identity()};

  void add(const model::PointCloud& cloud) {
    for (const auto& p : cloud) {
      const Eigen::Vector3d v = p.as_vector();
      auto [it, inserted] = voxels.try_emplace(detail::voxel_key(v, params.voxel_size_m));
      if (inserted) it->second.order = next_order++;
      it->second.sum += v;
      ++it->second.count;
    }
  }

  model::PointCloud points(const model::Aabb* within) const {
    std::vector<std::pair<std::size_t, Eigen::Vector3d>> ordered;
    ordered.reserve(voxels.size());
    for (const auto& [key, v] : voxels) {
      const Eigen::Vector3d mean = v.sum / double(v.count);
      if (within && !within->contains(mean)) continue;
      ordered.emplace_back(v.order, mean);
    }
    // Insertion order, so that the output never depends on the hash table's layout.
    std::sort(ordered.begin(), ordered.end(), [](const auto& a, const auto& b) { return a.first < b.first; });
    model::PointCloud out;
    out.reserve(ordered.size());
    for (const auto& [order, mean] : ordered) out.push_back(model::Vector3(mean));
    return out;
  }
};

SceneMap::SceneMap(MapParams params) : impl_(std::make_unique<Impl>()) {
  DRYSTONE_DEMAND(params.voxel_size_m > 0.0 && params.registration_voxel_m > 0.0, "SceneMap: voxel sizes must be > 0");
  impl_->params = params;
}
SceneMap::~SceneMap() = default;
SceneMap::SceneMap(SceneMap&&) noexcept = default;
SceneMap& SceneMap::operator=(SceneMap&&) noexcept = default;

const MapParams& SceneMap::params() const { return impl_->params; }
std::size_t SceneMap::size() const { return impl_->voxels.size(); }
model::PointCloud SceneMap::cloud() const { return impl_->points(nullptr); }
model::Transform SceneMap::last_correction() const { return impl_->correction; }
void SceneMap::clear() {
  impl_->voxels.clear();
  impl_->correction = model::Transform::Identity();
}
void SceneMap::erase(const model::Aabb& region) {
  for (auto it = impl_->voxels.begin(); it != impl_->voxels.end();) {
    if (region.contains(it->second.sum / double(it->second.count)))
      it = impl_->voxels.erase(it);
    else
      ++it;
  }
}

MapUpdate SceneMap::insert(const model::PointCloud& scan_site, const model::Vector3& origin,
                           std::span<const ConvexPolytope> self_geometry) {
  const MapParams& p = impl_->params;
  MapUpdate u;
  u.input_points = scan_site.size();
  model::PointCloud scan = scan_site;
  u.dropped_non_finite = drop_non_finite(scan);
  {
    auto& pts = scan.points();
    const auto before = pts.size();
    const double lo2 = p.min_range_m * p.min_range_m, hi2 = p.max_range_m * p.max_range_m;
    pts.erase(std::remove_if(pts.begin(), pts.end(),
                             [&](const model::CloudPoint& q) {
                               const double r2 = (q.as_vector() - origin).squaredNorm();
                               return r2 < lo2 || r2 > hi2;
                             }),
              pts.end());
    u.dropped_range = before - pts.size();
  }
  u.dropped_self = remove_points_inside(scan, self_geometry, p.self_filter_margin_m);
  if (scan.empty()) {
    u.status = MapStatus::kEmptyScan;
    u.message = "map: scan has no usable returns (" + std::to_string(u.input_points) + " in, " +
                std::to_string(u.dropped_non_finite) + " NaN/Inf, " + std::to_string(u.dropped_range) +
                " out of range, " + std::to_string(u.dropped_self) + " on the machine)";
    return u;
  }
  if (scan.size() < p.min_scan_points) {
    u.status = MapStatus::kTooFewPoints;
    u.message = "map: scan has only " + std::to_string(scan.size()) + " usable returns (need " +
                std::to_string(p.min_scan_points) + "); not inserted";
    return u;
  }

  if (impl_->voxels.empty()) {
    u.status = MapStatus::kInitialised;
    u.correction = model::Transform::Identity();
    impl_->correction = u.correction;
  } else if (!p.register_scans) {
    u.status = MapStatus::kPriorOnly;
    u.correction = impl_->correction;
  } else {
    // Initial guess: the previous correction (drift changes slowly between scans).
    const model::PointCloud source = detail::voxel_downsample(scan.transformed(impl_->correction), p.registration_voxel_m);
    model::Aabb crop = source.bounds();
    crop.min.array() -= p.registration_crop_margin_m;
    crop.max.array() += p.registration_crop_margin_m;
    const model::PointCloud target = detail::voxel_downsample(impl_->points(&crop), p.registration_voxel_m);
    auto source_n = with_normals(source, p.normal_neighbours);
    auto target_n = with_normals(target, p.normal_neighbours);
    model::Transform delta = model::Transform::Identity();
    bool icp_ok = source_n->size() >= 20 && target_n->size() >= 20;
    if (icp_ok) {
      pcl::IterativeClosestPointWithNormals<pcl::PointNormal, pcl::PointNormal, double> icp;
      icp.setInputSource(source_n);
      icp.setInputTarget(target_n);
      icp.setMaximumIterations(p.registration_max_iterations);
      icp.setTransformationEpsilon(1e-10);
      icp.setEuclideanFitnessEpsilon(1e-10);
      Eigen::Matrix4d guess = Eigen::Matrix4d::Identity();
      NormalCloud aligned;
      for (double distance : {p.registration_max_correspondence_m, p.registration_max_correspondence_m / 3.0}) {
        icp.setMaxCorrespondenceDistance(distance);
        icp.align(aligned, guess);
        guess = icp.getFinalTransformation();
      }
      delta.matrix() = guess;
      icp_ok = guess.allFinite();
    }
    // Overlap and RMSE after the step (point-to-plane distance to the nearest map point).
    std::size_t inliers = 0;
    double sq = 0.0;
    if (icp_ok) {
      pcl::search::KdTree<pcl::PointNormal> tree;
      tree.setInputCloud(target_n);
      pcl::Indices k(1);
      std::vector<float> d2(1);
      for (const auto& q : source) {
        const Eigen::Vector3d v = delta * q.as_vector();
        pcl::PointNormal s;
        s.x = float(v.x());
        s.y = float(v.y());
        s.z = float(v.z());
        if (tree.nearestKSearch(s, 1, k, d2) < 1) continue;
        const auto& t = (*target_n)[k[0]];
        if (d2[0] > float(4.0 * p.registration_voxel_m * p.registration_voxel_m)) continue;
        const double e = std::abs(t.getNormalVector3fMap().cast<double>().dot(v - t.getVector3fMap().cast<double>()));
        if (e < p.inlier_distance_m) {
          ++inliers;
          sq += e * e;
        }
      }
    }
    u.overlap_fraction = source.empty() ? 0.0 : double(inliers) / double(source.size());
    u.rmse_m = inliers ? std::sqrt(sq / double(inliers)) : 0.0;
    const double step_t = delta.translation().norm();
    const double step_r = Eigen::AngleAxisd(delta.linear()).angle();
    if (icp_ok && step_t <= p.max_correction_translation_m && step_r <= p.max_correction_rotation_rad &&
        u.overlap_fraction >= p.min_overlap_fraction) {
      u.status = MapStatus::kRegistered;
      impl_->correction = delta * impl_->correction;
    } else {
      u.status = MapStatus::kRegistrationRejected;
      u.message = !icp_ok ? "map: registration had too few structured points; scan inserted at the prior pose"
                          : "map: registration rejected (step " + std::to_string(step_t) + " m, " +
                                std::to_string(step_r * 180.0 / M_PI) + " deg, overlap " +
                                std::to_string(u.overlap_fraction) + "); scan inserted at the prior pose";
    }
    u.correction = impl_->correction;
  }
  const model::PointCloud corrected = scan.transformed(u.correction);
  impl_->add(corrected);
  u.inserted_points = corrected.size();
  if (u.message.empty())
    u.message = std::string("map: scan ") + to_string(u.status) + ", " + std::to_string(u.inserted_points) +
                " points, overlap " + std::to_string(u.overlap_fraction);
  return u;
}

}  // namespace drystone::perception
