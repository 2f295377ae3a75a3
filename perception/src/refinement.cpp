// ICP refinement of a known stone: scene preparation (crop, local ground, known stones, clusters),
// scene -> model point-to-plane ICP in stages, multi-start over the cube's rotations.
#include "drystone/perception/refinement.hpp"

#include "drystone/model/assert.hpp"
#include "drystone/model/pcl_bridge.hpp"
#include "drystone/perception/self_filter.hpp"
#include "pcl_ops.hpp"

#include <pcl/kdtree/kdtree_flann.h>
#include <pcl/registration/icp.h>
#include <pcl/registration/transformation_estimation_point_to_plane_lls.h>
#include <Eigen/Eigenvalues>

#include <algorithm>
#include <array>
#include <cmath>
#include <memory>
#include <tuple>

namespace drystone::perception {

const char* to_string(RefinementStatus status) {
  switch (status) {
    case RefinementStatus::kConverged:
      return "converged";
    case RefinementStatus::kAmbiguous:
      return "ambiguous";
    case RefinementStatus::kNotFound:
      return "not_found";
  }
  return "unknown";
}

std::span<const model::Matrix3> cube_rotations() {
  static const std::vector<model::Matrix3> rotations = [] {
    std::vector<model::Matrix3> out;
    // Signed permutation matrices with determinant +1.
    const std::array<std::array<int, 3>, 6> perms{
        {{0, 1, 2}, {0, 2, 1}, {1, 0, 2}, {1, 2, 0}, {2, 0, 1}, {2, 1, 0}}};
    for (const auto& perm : perms)
      for (int signs = 0; signs < 8; ++signs) {
        model::Matrix3 m = model::Matrix3::Zero();
        for (int row = 0; row < 3; ++row) m(row, perm[row]) = (signs >> row) & 1 ? -1.0 : 1.0;
        if (m.determinant() > 0.0) out.push_back(m);
      }
    return out;
  }();
  return rotations;
}

namespace {

using NormalCloud = pcl::PointCloud<pcl::PointNormal>;
using Icp = pcl::IterativeClosestPointWithNormals<pcl::PointNormal, pcl::PointNormal, double>;

// PCL's point-to-plane step solves its 6 x 6 normal equations with an inverse: on a view that
// leaves a direction unconstrained (a box's top and one side: the slide along both) the matrix is
// singular, the step is NaN, and the next correspondence search aborts in PCL's k-d tree. Here
// the step is the minimum-norm least-squares solution (eigen-decomposition, directions with a
// negligible eigenvalue dropped): no motion along what the points do not constrain.
class PointToPlaneMinimumNorm final
    : public pcl::registration::TransformationEstimationPointToPlaneLLS<pcl::PointNormal,
                                                                        pcl::PointNormal, double> {
 public:
  using Base = pcl::registration::TransformationEstimationPointToPlaneLLS<pcl::PointNormal,
                                                                          pcl::PointNormal, double>;
  using Base::estimateRigidTransformation;

  void estimateRigidTransformation(const pcl::PointCloud<pcl::PointNormal>& source,
                                   const pcl::PointCloud<pcl::PointNormal>& target,
                                   const pcl::Correspondences& correspondences,
                                   Matrix4& transformation) const override {
    using Vector6 = Eigen::Matrix<double, 6, 1>;
    using Matrix6 = Eigen::Matrix<double, 6, 6>;
    Matrix6 ata = Matrix6::Zero();
    Vector6 atb = Vector6::Zero();
    for (const auto& c : correspondences) {
      const Eigen::Vector3d p = source[c.index_query].getVector3fMap().cast<double>();
      const Eigen::Vector3d q = target[c.index_match].getVector3fMap().cast<double>();
      const Eigen::Vector3d n = target[c.index_match].getNormalVector3fMap().cast<double>();
      if (!p.allFinite() || !q.allFinite() || !n.allFinite()) continue;
      Vector6 a;
      a << p.cross(n), n;  // d(residual) / d(alpha, beta, gamma, tx, ty, tz)
      ata.noalias() += a * a.transpose();
      atb.noalias() += a * n.dot(q - p);
    }
    Vector6 x = Vector6::Zero();
    const Eigen::SelfAdjointEigenSolver<Matrix6> eigen(ata);
    const double largest = eigen.eigenvalues().maxCoeff();
    for (int i = 0; i < 6 && largest > 0.0; ++i) {
      const double lambda = eigen.eigenvalues()(i);
      if (lambda <= 1e-10 * largest) continue;
      const Vector6 v = eigen.eigenvectors().col(i);
      x += v * (v.dot(atb) / lambda);
    }
    constructTransformationMatrix(x(0), x(1), x(2), x(3), x(4), x(5), transformation);
  }
};

struct Model {
  NormalCloud::Ptr cloud;  // canonical frame, with face normals
  pcl::KdTreeFLANN<pcl::PointNormal> tree;
  double radius{0.0};
  double spacing{0.0};
};

Model make_model(const model::Stone& stone, const RefinementParams& p) {
  Model m;
  const auto samples = detail::sample_surface(stone.mesh, p.model_samples, p.seed);
  m.cloud = pcl::make_shared<NormalCloud>();
  m.cloud->reserve(samples.points.size());
  for (std::size_t i = 0; i < samples.points.size(); ++i) {
    pcl::PointNormal q;
    q.getVector3fMap() = samples.points[i].cast<float>();
    q.getNormalVector3fMap() = samples.normals[i].cast<float>();
    m.cloud->push_back(q);
  }
  m.tree.setInputCloud(m.cloud);
  m.radius = detail::mesh_radius(stone.mesh);
  m.spacing = std::sqrt(stone.mesh.surface_area() /
                        double(std::max<std::size_t>(1, samples.points.size())));
  return m;
}

// Distance of a canonical-frame point to the model surface: point-to-plane to the nearest sample
// when it is close (the samples are sparser than the inlier distance), else point-to-point.
double model_distance(const Model& m, const Eigen::Vector3d& q) {
  pcl::Indices k(1);
  std::vector<float> d2(1);
  pcl::PointNormal s;
  s.getVector3fMap() = q.cast<float>();
  if (m.tree.nearestKSearch(s, 1, k, d2) < 1) return 1e9;
  const auto& t = (*m.cloud)[k[0]];
  const double euclid = std::sqrt(double(d2[0]));
  if (euclid > 1.5 * m.spacing) return euclid;
  return std::abs(
      t.getNormalVector3fMap().cast<double>().dot(q - t.getVector3fMap().cast<double>()));
}

struct Fit {
  model::Transform pose{model::Transform::Identity()};  // frame_T_stone
  double fitness{0.0};
  double rmse{0.0};
  std::size_t start{0};
};

void score(const Model& m, const std::vector<Eigen::Vector3d>& scene, double inlier_distance,
           Fit& fit) {
  const model::Transform stone_T_frame = fit.pose.inverse();
  std::size_t inliers = 0;
  double sq = 0.0;
  for (const auto& q : scene) {
    const double d = model_distance(m, stone_T_frame * q);
    if (d < inlier_distance) {
      ++inliers;
      sq += d * d;
    }
  }
  fit.fitness = scene.empty() ? 0.0 : double(inliers) / double(scene.size());
  fit.rmse = inliers ? std::sqrt(sq / double(inliers)) : 0.0;
}

// Registers the scene to the model from `initial` through the given correspondence distances.
model::Transform run_icp(Icp& icp, const std::vector<Eigen::Vector3d>& scene,
                         const model::Transform& initial, std::span<const double> schedule,
                         int iterations) {
  // Scene moved into the initial canonical frame; ICP then finds delta with model ~ delta * scene.
  auto source = pcl::make_shared<NormalCloud>();
  source->reserve(scene.size());
  const model::Transform stone_T_frame = initial.inverse();
  for (const auto& q : scene) {
    pcl::PointNormal s;
    s.getVector3fMap() = (stone_T_frame * q).cast<float>();
    s.getNormalVector3fMap() =
        Eigen::Vector3f::UnitZ();  // unused by point-to-plane (target normals)
    source->push_back(s);
  }
  icp.setInputSource(source);
  icp.setMaximumIterations(iterations);
  Eigen::Matrix4d delta = Eigen::Matrix4d::Identity();
  NormalCloud aligned;
  for (double distance : schedule) {
    icp.setMaxCorrespondenceDistance(distance);
    icp.align(aligned, delta);
    const Eigen::Matrix4d next = icp.getFinalTransformation();
    if (!next.allFinite()) break;
    delta = next;
  }
  model::Transform d;
  d.matrix() = delta;
  // Re-orthonormalise (accumulated float/double round-off).
  d.linear() = Eigen::Quaterniond(d.linear()).normalized().toRotationMatrix();
  return initial * d.inverse();
}

// Degeneracy-aware solution remapping (Zhang, Kaess and Singh, ICRA 2016): the point-to-plane
// information matrix at the converged pose, H = sum J_i^T J_i with J_i = [(q_i x n_i)/L, n_i^T]
// (rotation scaled by the stone's radius L, so both halves are in metres), has near-zero
// eigenvalues along the directions the observed surface does not constrain (a single flat face:
// the slide in its plane and the turn about its normal). The move from the prior is kept only
// along the directions whose eigenvalue / N is at least `min_eigenvalue`; along the others the
// prior stands. The matrix is taken at the prior (scene points within max_distance of the model).
// Returns the remapped pose and how many directions were reset.
std::pair<model::Transform, int> remap_degenerate(const Model& m,
                                                  const std::vector<Eigen::Vector3d>& scene,
                                                  const model::Transform& prior,
                                                  const model::Transform& fitted,
                                                  double max_distance, double min_eigenvalue) {
  // At the prior: a drift along a free direction can carry the view onto an edge, where the
  // fitted pose would look constrained.
  const model::Transform stone_T_frame = prior.inverse();
  const double length = std::max(m.radius, 1e-3);
  Eigen::Matrix<double, 6, 6> h = Eigen::Matrix<double, 6, 6>::Zero();
  std::size_t used = 0;
  pcl::Indices k(1);
  std::vector<float> d2(1);
  for (const auto& q : scene) {
    const Eigen::Vector3d x = stone_T_frame * q;
    pcl::PointNormal s;
    s.getVector3fMap() = x.cast<float>();
    if (m.tree.nearestKSearch(s, 1, k, d2) < 1 || std::sqrt(double(d2[0])) > max_distance) continue;
    const Eigen::Vector3d n = (*m.cloud)[k[0]].getNormalVector3fMap().cast<double>();
    Eigen::Matrix<double, 6, 1> j;
    j << x.cross(n) / length, n;
    h += j * j.transpose();
    ++used;
  }
  if (used < 6) return {fitted, 0};
  h /= double(used);
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix<double, 6, 6>> eig(h);
  // The move from the prior as a twist in the stone's frame (prior^-1 * fitted), same scaling.
  const model::Transform delta = prior.inverse() * fitted;
  const Eigen::AngleAxisd turn(delta.linear());
  Eigen::Matrix<double, 6, 1> xi;
  xi << turn.angle() * turn.axis() * length, delta.translation();
  Eigen::Matrix<double, 6, 1> kept = Eigen::Matrix<double, 6, 1>::Zero();
  int reset = 0;
  for (int i = 0; i < 6; ++i) {
    const Eigen::Matrix<double, 6, 1> u = eig.eigenvectors().col(i);
    if (eig.eigenvalues()(i) >= min_eigenvalue)
      kept += u.dot(xi) * u;
    else
      ++reset;
  }
  if (reset == 0) return {fitted, 0};
  model::Transform remapped_delta = model::Transform::Identity();
  const Eigen::Vector3d w = kept.head<3>() / length;
  if (w.norm() > 1e-12)
    remapped_delta.linear() = Eigen::AngleAxisd(w.norm(), w.normalized()).toRotationMatrix();
  remapped_delta.translation() = kept.tail<3>();
  return {prior * remapped_delta, reset};
}

bool distinct(const model::Transform& a, const model::Transform& b, const RefinementParams& p) {
  return (a.translation() - b.translation()).norm() > p.ambiguity_translation_m ||
         model::rotation_angle_between(a, b) > p.ambiguity_rotation_rad;
}

RefinementResult register_stone(const Model& m, const model::Transform& prior,
                                std::vector<Eigen::Vector3d> scene, OrientationPrior orientation,
                                const RefinementParams& p, std::string context) {
  RefinementResult r;
  r.pose = prior;
  r.scene_points = scene.size();
  if (scene.size() < p.min_scene_points) {
    r.status = RefinementStatus::kNotFound;
    r.message = "refinement: " + std::to_string(scene.size()) +
                " scene points near the prior (need " + std::to_string(p.min_scene_points) +
                "); the stone is not in view" + context;
    return r;
  }
  Icp icp;
  icp.setTransformationEstimation(std::make_shared<PointToPlaneMinimumNorm>());
  icp.setInputTarget(m.cloud);
  icp.setTransformationEpsilon(1e-10);
  icp.setEuclideanFitnessEpsilon(1e-12);

  std::vector<Fit> fits;
  if (orientation == OrientationPrior::kKnown) {
    Fit at_prior;
    at_prior.pose = prior;
    score(m, scene, p.inlier_distance_m, at_prior);
    r.prior_fitness = at_prior.fitness;
    Fit f;
    f.pose = run_icp(icp, scene, prior, p.correspondence_schedule_m, p.max_iterations_per_stage);
    if (p.degenerate_min_eigenvalue > 0.0) {
      const double widest = p.correspondence_schedule_m.empty()
                                ? p.inlier_distance_m
                                : *std::max_element(p.correspondence_schedule_m.begin(),
                                                    p.correspondence_schedule_m.end());
      std::tie(f.pose, r.degenerate_directions) =
          remap_degenerate(m, scene, prior, f.pose, widest, p.degenerate_min_eigenvalue);
    }
    score(m, scene, p.inlier_distance_m, f);
    fits.push_back(f);
    r.starts = 1;
  } else {
    // Starts: every cube rotation of the canonical axes (x yaw steps about the frame's z), placed
    // so that the model's centre sits at the scene's centroid pushed back by the visible-side bias.
    Eigen::Vector3d centroid = Eigen::Vector3d::Zero();
    for (const auto& q : scene) centroid += q;
    centroid /= double(scene.size());
    std::vector<Fit> coarse;
    const auto rotations = cube_rotations();
    for (int y = 0; y < p.multistart_yaw_steps; ++y) {
      const model::Matrix3 yaw = Eigen::AngleAxisd(2.0 * M_PI * y / (4.0 * p.multistart_yaw_steps),
                                                   Eigen::Vector3d::UnitZ())
                                     .toRotationMatrix();
      for (std::size_t c = 0; c < rotations.size(); ++c) {
        Fit f;
        f.start = coarse.size();
        model::Transform start = model::Transform::Identity();
        start.linear() = yaw * prior.linear() * rotations[c];
        start.translation() = Eigen::Vector3d(centroid.x(), centroid.y(), prior.translation().z());
        const std::array<double, 1> first{p.correspondence_schedule_m.front()};
        f.pose = run_icp(icp, scene, start, first, p.max_iterations_per_stage);
        score(m, scene, 2.0 * p.inlier_distance_m, f);
        coarse.push_back(f);
      }
    }
    r.starts = coarse.size();
    std::sort(coarse.begin(), coarse.end(), [](const Fit& a, const Fit& b) {
      return a.fitness != b.fitness ? a.fitness > b.fitness : a.start < b.start;
    });
    // Refine the best few distinct coarse poses to the end of the schedule.
    for (const auto& c : coarse) {
      if (fits.size() >= p.multistart_keep) break;
      if (std::any_of(fits.begin(), fits.end(),
                      [&](const Fit& f) { return !distinct(f.pose, c.pose, p); }))
        continue;
      Fit f = c;
      f.pose = run_icp(icp, scene, c.pose, p.correspondence_schedule_m, p.max_iterations_per_stage);
      score(m, scene, p.inlier_distance_m, f);
      fits.push_back(f);
    }
  }
  std::sort(fits.begin(), fits.end(), [](const Fit& a, const Fit& b) {
    return a.fitness != b.fitness ? a.fitness > b.fitness : a.rmse < b.rmse;
  });
  const Fit& best = fits.front();
  r.pose = best.pose;
  r.fitness = best.fitness;
  r.rmse_m = best.rmse;
  for (std::size_t i = 1; i < fits.size(); ++i)
    if (distinct(fits[i].pose, best.pose, p) && fits[i].fitness > r.runner_up_fitness) {
      r.runner_up_fitness = fits[i].fitness;
      r.runner_up_pose = fits[i].pose;
    }
  char buf[160];
  if (best.fitness < p.min_fitness) {
    r.status = RefinementStatus::kNotFound;
    r.pose = prior;
    std::snprintf(buf, sizeof buf,
                  "refinement: no pose fits (best fitness %.2f < %.2f, %zu scene points)",
                  best.fitness, p.min_fitness, scene.size());
    r.message = buf + context;
  } else if (r.runner_up_fitness > 0.0 && best.fitness - r.runner_up_fitness < p.ambiguity_margin) {
    r.status = RefinementStatus::kAmbiguous;
    std::snprintf(buf, sizeof buf,
                  "refinement: ambiguous (fitness %.3f vs %.3f for a distinct pose)", best.fitness,
                  r.runner_up_fitness);
    r.message = buf;
  } else {
    r.status = RefinementStatus::kConverged;
    std::snprintf(buf, sizeof buf,
                  "refinement: converged (fitness %.3f, rmse %.4f m, %zu points, %zu starts)",
                  best.fitness, best.rmse, scene.size(), r.starts);
    r.message = buf;
  }
  return r;
}

std::vector<Eigen::Vector3d> crop(const model::PointCloud& cloud, const Eigen::Vector3d& centre,
                                  double radius) {
  std::vector<Eigen::Vector3d> out;
  const double r2 = radius * radius;
  for (const auto& q : cloud) {
    if (!q.finite()) continue;
    const Eigen::Vector3d v = q.as_vector();
    if ((v - centre).squaredNorm() <= r2) out.push_back(v);
  }
  return out;
}

// Keeps the clusters that come close to where the stone is believed to be: near the prior's
// surface when the orientation is known, near its bounding sphere otherwise.
std::vector<Eigen::Vector3d> keep_near_clusters(const std::vector<Eigen::Vector3d>& pts,
                                                const Model& m, const model::Transform& prior,
                                                OrientationPrior orientation,
                                                const RefinementParams& p) {
  if (pts.empty()) return pts;
  auto cloud = pcl::make_shared<detail::PclCloud>();
  for (const auto& q : pts)
    cloud->push_back(pcl::PointXYZ(float(q.x()), float(q.y()), float(q.z())));
  const auto clusters =
      detail::euclidean_clusters(cloud, p.cluster_tolerance_m, p.min_cluster_points, pts.size());
  std::vector<Eigen::Vector3d> out;
  const model::Transform stone_T_frame = prior.inverse();
  for (const auto& c : clusters) {
    bool near = false;
    for (int i : c) {
      const double d = orientation == OrientationPrior::kKnown
                           ? model_distance(m, stone_T_frame * pts[i])
                           : std::max(0.0, (pts[i] - prior.translation()).norm() - m.radius);
      if (d <= p.max_cluster_distance_m) {
        near = true;
        break;
      }
    }
    if (near)
      for (int i : c) out.push_back(pts[i]);
  }
  return out;
}

}  // namespace

RefinementResult refine_in_map(const model::Stone& stone, const model::Transform& prior,
                               const model::PointCloud& map_site,
                               std::span<const KnownStonePose> refined_stones,
                               OrientationPrior orientation, const RefinementParams& p) {
  DRYSTONE_DEMAND(!stone.mesh.empty(), "refine_in_map: the stone has no mesh");
  DRYSTONE_DEMAND(!p.correspondence_schedule_m.empty(),
                  "refine_in_map: empty correspondence schedule");
  const Model m = make_model(stone, p);
  const Eigen::Vector3d centre = prior.translation();
  std::vector<Eigen::Vector3d> scene = crop(map_site, centre, m.radius + p.prior_error_margin_m);
  std::string context;

  // Local ground: RANSAC on the wider neighbourhood; only a plane under the stone's centre counts
  // (in a wall the lower course's tops must not be taken for the ground).
  const auto neighbourhood = crop(map_site, centre, m.radius + p.ground_search_margin_m);
  if (neighbourhood.size() >= 10) {
    auto cloud = pcl::make_shared<detail::PclCloud>();
    for (const auto& q : neighbourhood)
      cloud->push_back(pcl::PointXYZ(float(q.x()), float(q.y()), float(q.z())));
    const auto plane = detail::fit_ground_plane(cloud, {}, p.ground_distance_m,
                                                p.ground_max_tilt_rad, p.ransac_iterations);
    if (plane && plane->height_at(centre.x(), centre.y()) < centre.z()) {
      scene.erase(std::remove_if(scene.begin(), scene.end(),
                                 [&](const Eigen::Vector3d& q) {
                                   return plane->signed_distance(q) < p.ground_distance_m;
                                 }),
                  scene.end());
    } else {
      context = " (no local ground plane found)";
    }
  }
  // Points on stones that are already refined (their surfaces sampled densely).
  std::vector<Eigen::Vector3d> known;
  for (const auto& k : refined_stones) {
    DRYSTONE_DEMAND(k.stone != nullptr, "refine_in_map: KnownStonePose without a stone");
    const double reach = detail::mesh_radius(k.stone->mesh) + m.radius + p.prior_error_margin_m;
    if ((k.frame_T_stone.translation() - centre).norm() > reach) continue;
    const double spacing = 0.6 * p.refined_stone_margin_m;
    const auto count =
        static_cast<std::size_t>(k.stone->mesh.surface_area() / (spacing * spacing)) + 1;
    for (const auto& s : detail::sample_surface(k.stone->mesh, count, p.seed).points)
      known.push_back(k.frame_T_stone * s);
  }
  detail::drop_points_near(scene, known, p.refined_stone_margin_m);
  scene = keep_near_clusters(scene, m, prior, orientation, p);
  return register_stone(m, prior, std::move(scene), orientation, p, context);
}

RefinementResult refine_in_cloud(const model::Stone& stone, const model::Transform& prior,
                                 const model::PointCloud& cloud, OrientationPrior orientation,
                                 const RefinementParams& p) {
  DRYSTONE_DEMAND(!stone.mesh.empty(), "refine_in_cloud: the stone has no mesh");
  DRYSTONE_DEMAND(!p.correspondence_schedule_m.empty(),
                  "refine_in_cloud: empty correspondence schedule");
  const Model m = make_model(stone, p);
  auto scene = crop(cloud, prior.translation(), m.radius + p.prior_error_margin_m);
  scene = keep_near_clusters(scene, m, prior, orientation, p);
  return register_stone(m, prior, std::move(scene), orientation, p, "");
}

}  // namespace drystone::perception
