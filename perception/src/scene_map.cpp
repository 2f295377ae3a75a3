// Scene map: voxel-mean accumulation with scan-to-map point-to-plane ICP.
#include "drystone/perception/scene_map.hpp"

#include "cloud_ops.hpp"
#include "drystone/model/assert.hpp"

#include <pcl/point_types.h>
#include <pcl/kdtree/kdtree_flann.h>
#include <pcl/search/kdtree.h>

#include <Eigen/Eigenvalues>

#include <algorithm>
#include <limits>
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

// Normals for point-to-plane. A single VLP-16 ring on the ground is a line: its neighbourhood's
// covariance has two small eigenvalues and PCL's normal (and "curvature") would look fine but point
// anywhere about the line. Only neighbourhoods that are really planar get a normal.
NormalCloud::Ptr with_normals(const model::PointCloud& cloud, int k) {
  auto out = pcl::make_shared<NormalCloud>();
  if (cloud.size() < 3) return out;
  auto xyz = pcl::make_shared<pcl::PointCloud<pcl::PointXYZ>>();
  xyz->resize(cloud.size());
  for (std::size_t i = 0; i < cloud.size(); ++i) (*xyz)[i] = pcl::PointXYZ(cloud[i].x, cloud[i].y, cloud[i].z);
  pcl::KdTreeFLANN<pcl::PointXYZ> tree;
  tree.setInputCloud(xyz);
  const int kk = std::min<int>(k, static_cast<int>(cloud.size()));
  pcl::Indices idx(kk);
  std::vector<float> d2(kk);
  out->reserve(cloud.size());
  for (std::size_t i = 0; i < cloud.size(); ++i) {
    if (tree.nearestKSearch((*xyz)[i], kk, idx, d2) < 3) continue;
    Eigen::Vector3d mean = Eigen::Vector3d::Zero();
    for (int j : idx) mean += cloud[j].as_vector();
    mean /= double(idx.size());
    Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
    for (int j : idx) {
      const Eigen::Vector3d d = cloud[j].as_vector() - mean;
      cov += d * d.transpose();
    }
    Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(cov);
    const Eigen::Vector3d l = eig.eigenvalues();  // ascending
    pcl::PointNormal p;
    p.getVector3fMap() = cloud[i].as_vector().cast<float>();
    // Kept without a normal (NaN): it still answers "nearest map point", but is not used.
    p.getNormalVector3fMap() = (l[1] >= 0.05 * l[2] && l[0] <= 0.3 * l[1])
                                   ? Eigen::Vector3f(eig.eigenvectors().col(0).cast<float>())
                                   : Eigen::Vector3f::Constant(std::numeric_limits<float>::quiet_NaN());
    p.curvature = float(l[0] / l.sum());
    out->push_back(p);
  }
  return out;
}

}  // namespace

namespace {

// Point-to-plane Gauss-Newton ICP with a zero-mean Gaussian prior on the step. Terrain-dominated
// scans leave x, y and yaw weakly observed; the prior keeps those directions at the machine's pose
// estimate instead of letting them slide, while well-observed directions follow the data.
model::Transform register_point_to_plane(const model::PointCloud& source, const NormalCloud& target, const MapParams& p,
                                         std::size_t& inliers, double& sq) {
  pcl::KdTreeFLANN<pcl::PointNormal> tree;
  tree.setInputCloud(pcl::make_shared<NormalCloud>(target));
  const double sigma_r = 0.5 * p.inlier_distance_m;
  Eigen::Matrix<double, 6, 6> prior = Eigen::Matrix<double, 6, 6>::Zero();
  prior.diagonal().head<3>().setConstant(1.0 / (p.prior_rotation_sigma_rad * p.prior_rotation_sigma_rad));
  prior.diagonal().tail<3>().setConstant(1.0 / (p.prior_translation_sigma_m * p.prior_translation_sigma_m));
  Eigen::Matrix<double, 6, 1> total = Eigen::Matrix<double, 6, 1>::Zero();  // rotation vector, translation
  model::Transform t = model::Transform::Identity();
  pcl::Indices k(1);
  std::vector<float> d2(1);
  const double distances[2] = {p.registration_max_correspondence_m, p.registration_max_correspondence_m / 3.0};
  for (double max_distance : distances) {
    for (int iteration = 0; iteration < p.registration_max_iterations; ++iteration) {
      Eigen::Matrix<double, 6, 6> h = prior;
      Eigen::Matrix<double, 6, 1> b = -prior * total;
      for (const auto& q : source) {
        const Eigen::Vector3d x = t * q.as_vector();
        pcl::PointNormal s;
        s.getVector3fMap() = x.cast<float>();
        if (tree.nearestKSearch(s, 1, k, d2) < 1 || d2[0] > max_distance * max_distance) continue;
        const auto& m = target[k[0]];
        const Eigen::Vector3d n = m.getNormalVector3fMap().cast<double>();
        if (!n.allFinite()) continue;
        const double r = n.dot(x - m.getVector3fMap().cast<double>());
        Eigen::Matrix<double, 6, 1> j;
        j << x.cross(n), n;
        // Huber weight: robust to the points on surfaces the map has not seen yet.
        const double w = (std::abs(r) < 2.0 * sigma_r ? 1.0 : 2.0 * sigma_r / std::abs(r)) / (sigma_r * sigma_r);
        h += w * j * j.transpose();
        b -= w * j * r;
      }
      const Eigen::Matrix<double, 6, 1> dx = h.ldlt().solve(b);
      if (!dx.allFinite()) return model::Transform::Identity();
      model::Transform step = model::Transform::Identity();
      if (dx.head<3>().norm() > 0.0)
        step.linear() = Eigen::AngleAxisd(dx.head<3>().norm(), dx.head<3>().normalized()).toRotationMatrix();
      step.translation() = dx.tail<3>();
      t = step * t;
      total.head<3>() = Eigen::AngleAxisd(t.linear()).angle() * Eigen::AngleAxisd(t.linear()).axis();
      total.tail<3>() = t.translation();
      if (dx.head<3>().norm() < 1e-6 && dx.tail<3>().norm() < 1e-5) break;
    }
  }
  inliers = 0;
  sq = 0.0;
  for (const auto& q : source) {
    const Eigen::Vector3d x = t * q.as_vector();
    pcl::PointNormal s;
    s.getVector3fMap() = x.cast<float>();
    if (tree.nearestKSearch(s, 1, k, d2) < 1 || d2[0] > float(4.0 * p.registration_voxel_m * p.registration_voxel_m)) continue;
    const auto& m = target[k[0]];
    if (!m.getNormalVector3fMap().allFinite()) continue;
    const double e = std::abs(m.getNormalVector3fMap().cast<double>().dot(x - m.getVector3fMap().cast<double>()));
    if (e < p.inlier_distance_m) {
      ++inliers;
      sq += e * e;
    }
  }
  return t;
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
  // Running sums of the accepted corrections (rotation vector, translation) for re-anchoring.
  Eigen::Vector3d sum_rotation{Eigen::Vector3d::Zero()}, sum_translation{Eigen::Vector3d::Zero()};
  std::size_t anchored{0};

  // The first scan would otherwise fix the map frame with its own pose error for good. The
  // machine's pose estimate is unbiased, so the mean of all accepted corrections estimates the
  // map frame's error; the whole map is moved back by it (exact for voxel sums: a rigid map of
  // each sum) and re-keyed.
  void reanchor(const model::Transform& accepted) {
    const Eigen::AngleAxisd aa(accepted.linear());
    sum_rotation += aa.angle() * aa.axis();
    sum_translation += accepted.translation();
    ++anchored;
    const Eigen::Vector3d w = sum_rotation / double(anchored), t = sum_translation / double(anchored);
    model::Transform mean = model::Transform::Identity();
    if (w.norm() > 0.0) mean.linear() = Eigen::AngleAxisd(w.norm(), w.normalized()).toRotationMatrix();
    mean.translation() = t;
    const model::Transform a = mean.inverse();
    std::unordered_map<std::uint64_t, Voxel> moved;
    moved.reserve(voxels.size());
    for (auto& [key, v] : voxels) {
      Voxel m = v;
      m.sum = a.linear() * v.sum + double(v.count) * a.translation();
      auto [it, inserted] = moved.try_emplace(detail::voxel_key(m.sum / double(m.count), params.voxel_size_m), m);
      if (!inserted) {
        it->second.sum += m.sum;
        it->second.count += m.count;
        it->second.order = std::min(it->second.order, m.order);
      }
    }
    voxels = std::move(moved);
    correction = a * correction;
    sum_rotation -= double(anchored) * w;
    sum_translation -= double(anchored) * t;
  }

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
  impl_->sum_rotation.setZero();
  impl_->sum_translation.setZero();
  impl_->anchored = 0;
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
    auto target_n = with_normals(target, p.normal_neighbours);
    model::Transform delta = model::Transform::Identity();
    std::size_t inliers = 0;
    double sq = 0.0;
    const bool icp_ok = source.size() >= 20 && target_n->size() >= 20;
    if (icp_ok) delta = register_point_to_plane(source, *target_n, p, inliers, sq);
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
  if (p.anchor_to_prior_mean && (u.status == MapStatus::kInitialised || u.status == MapStatus::kRegistered)) {
    impl_->reanchor(u.correction);
    u.correction = impl_->correction;
  }
  u.inserted_points = corrected.size();
  if (u.message.empty())
    u.message = std::string("map: scan ") + to_string(u.status) + ", " + std::to_string(u.inserted_points) +
                " points, overlap " + std::to_string(u.overlap_fraction);
  return u;
}

}  // namespace drystone::perception
