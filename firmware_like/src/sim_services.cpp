// The world and grasp/motion services of `drystone simulate` (sim_services.hpp says which steps
// use the simulator's ground truth instead of perception). Planning wall-clock times are measured
// here, in the runtime layer; the planners read no clock.
#include "drystone/firmware_like/sim_services.hpp"

#include "drystone/model/assert.hpp"

#include "drystone/perception/detection.hpp"
#include "drystone/perception/reconstruction.hpp"
#include "drystone/perception/refinement.hpp"
#include "drystone/physics/convex_hull.hpp"
#include "drystone/planner/grasp_planner.hpp"
#include "drystone/planner/planning_scene.hpp"

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <tuple>

namespace drystone::firmware_like {

namespace {

double seconds_since(std::chrono::steady_clock::time_point start) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
}

double rotation_deg(const model::Transform& a, const model::Transform& b) {
  return Eigen::AngleAxisd(a.linear().transpose() * b.linear()).angle() * 180.0 / M_PI;
}

// One point per occupied cell of `voxel_m`: the mean of its points (the scan's noise averages).
model::PointCloud voxel_means(const model::PointCloud& cloud, double voxel_m) {
  struct Cell {
    model::Vector3 sum{model::Vector3::Zero()};
    int n{0};
  };
  std::map<std::array<std::int64_t, 3>, Cell> cells;
  for (const auto& p : cloud) {
    const model::Vector3 v = p.as_vector();
    const std::array<std::int64_t, 3> key{static_cast<std::int64_t>(std::floor(v.x() / voxel_m)),
                                          static_cast<std::int64_t>(std::floor(v.y() / voxel_m)),
                                          static_cast<std::int64_t>(std::floor(v.z() / voxel_m))};
    Cell& c = cells[key];
    c.sum += v;
    ++c.n;
  }
  model::PointCloud out;
  out.reserve(cells.size());
  for (const auto& [key, c] : cells) out.push_back(model::Vector3(c.sum / c.n));
  return out;
}

// The turned stone's returns are fitted as means of voxels this large: the 72-start ICP costs
// about linearly in the points (2 cm: 3451 points, 20 s on one shared core, same error).
constexpr double kFlippedVoxelM = 0.04;
// How far (xy) from its estimate a stone gone from the wall is searched for among the objects of
// the rescan's sweep (session 23's 40-stone run: rolled off 0.46-3.24 m).
constexpr double kFallenSearchM = 3.5;
// A placed stone found with its centre this far outside the target volume fell off the wall.
constexpr double kOffTheWallM = 0.05;
// A scan point within this of a known stone's surface is that stone (the reconstructions are
// within a few cm of the truth, the wall estimates within 3 cm).
constexpr double kExplainedM = 0.08;
// A wall stone's estimate the rays see with at most this share of them going through it is
// kept by the rescan without a search (a moved pose could not be confirmed better).
constexpr double kPriorConfirmedShare = 0.05;

// A placed stone whose rescan fit lands this far from its last estimate has rolled or turned
// (placed stones settle by at most ~3 cm, the planner's settle limit).
constexpr double kRolledOffM = 0.06;
constexpr double kRolledOffDeg = 8.0;

// One accepted fit into a set of figures: the count, the lowest fitness, the largest errors.
void record_accepted_fit(std::size_t& accepted, double& fitness_min, double& error_max_m,
                         double& error_max_deg, double fitness, double error_m, double error_deg) {
  ++accepted;
  fitness_min = accepted == 1 ? fitness : std::min(fitness_min, fitness);
  error_max_m = std::max(error_max_m, error_m);
  error_max_deg = std::max(error_max_deg, error_deg);
}

double max_joint_difference(const model::JointVector& a, const model::JointVector& b) {
  double d = 0.0;
  for (std::size_t k = 0; k < model::kJointCount; ++k) {
    double e = std::abs(a[k] - b[k]);
    if (k == 0 || k == 6) e = std::abs(std::remainder(a[k] - b[k], 2.0 * M_PI));  // continuous
    d = std::max(d, e);
  }
  return d;
}

}  // namespace

// ---------------------------------------------------------------- SimGroundTruth

SimGroundTruth::SimGroundTruth(std::vector<model::Stone> stones) : stones_(std::move(stones)) {
  for (std::size_t i = 0; i < stones_.size(); ++i) {
    index_[stones_[i].id] = i;
    models_.push_back(std::make_shared<const model::Stone>(stones_[i]));
  }
  true_T_model_.assign(stones_.size(), model::Transform::Identity());
  snapshot_.site_T_stone.assign(stones_.size(), model::Transform::Identity());
}

std::shared_ptr<const model::Stone> SimGroundTruth::model(std::size_t index) const {
  std::lock_guard lock(mutex_);
  return models_.at(index);
}

void SimGroundTruth::set_model(std::size_t index, model::Stone stone,
                               const model::Transform& true_T_model, bool digitized) {
  DRYSTONE_DEMAND(stone.id == stones_.at(index).id, "a stone's model keeps the stone's id");
  std::lock_guard lock(mutex_);
  models_.at(index) = std::make_shared<const model::Stone>(std::move(stone));
  true_T_model_.at(index) = true_T_model;
  if (digitized) digitized_.insert(index);
  if (digitized)
    proxies_.erase(index);
  else
    proxies_.insert(index);
  // The estimates of the old model's frame mean nothing for the new one.
  estimate_.erase(index);
  loose_estimate_.erase(index);
}

model::Transform SimGroundTruth::true_T_model(std::size_t index) const {
  std::lock_guard lock(mutex_);
  return true_T_model_.at(index);
}

bool SimGroundTruth::is_digitized(std::size_t index) const {
  std::lock_guard lock(mutex_);
  return digitized_.count(index) > 0;
}

bool SimGroundTruth::is_proxy(std::size_t index) const {
  std::lock_guard lock(mutex_);
  return proxies_.count(index) > 0;
}

model::Transform SimGroundTruth::true_model_pose(std::size_t index,
                                                 const Snapshot& snapshot) const {
  std::lock_guard lock(mutex_);
  return snapshot.site_T_stone.at(index) * true_T_model_.at(index);
}

void SimGroundTruth::publish(Snapshot snapshot) {
  std::lock_guard lock(mutex_);
  snapshot_ = std::move(snapshot);
  // A loose stone's estimate holds until the machine picks the stone up.
  if (snapshot_.held) loose_estimate_.erase(*snapshot_.held);
}

SimGroundTruth::Snapshot SimGroundTruth::snapshot() const {
  std::lock_guard lock(mutex_);
  return snapshot_;
}

std::optional<std::size_t> SimGroundTruth::index_of(const std::string& id) const {
  const auto it = index_.find(id);
  if (it == index_.end()) return std::nullopt;
  return it->second;
}

void SimGroundTruth::mark_placed(std::size_t index) {
  std::lock_guard lock(mutex_);
  if (std::find(placed_.begin(), placed_.end(), index) == placed_.end()) placed_.push_back(index);
}

void SimGroundTruth::exclude(std::size_t index) {
  std::lock_guard lock(mutex_);
  excluded_.insert(index);
}

std::vector<std::size_t> SimGroundTruth::placed() const {
  std::lock_guard lock(mutex_);
  return placed_;
}

bool SimGroundTruth::is_placed(std::size_t index) const {
  std::lock_guard lock(mutex_);
  return std::find(placed_.begin(), placed_.end(), index) != placed_.end();
}

void SimGroundTruth::mark_lost(std::size_t index) {
  std::lock_guard lock(mutex_);
  lost_.insert(index);
}

void SimGroundTruth::set_unexplained_objects(std::vector<model::TriangleMesh> site_hulls) {
  std::lock_guard lock(mutex_);
  unexplained_ = std::move(site_hulls);
}

std::vector<model::TriangleMesh> SimGroundTruth::unexplained_objects() const {
  std::lock_guard lock(mutex_);
  return unexplained_;
}

void SimGroundTruth::unplace(std::size_t index) {
  std::lock_guard lock(mutex_);
  placed_.erase(std::remove(placed_.begin(), placed_.end(), index), placed_.end());
  estimate_.erase(index);
  lost_.erase(index);
}

bool SimGroundTruth::is_lost(std::size_t index) const {
  std::lock_guard lock(mutex_);
  return lost_.count(index) > 0;
}

bool SimGroundTruth::is_excluded(std::size_t index) const {
  std::lock_guard lock(mutex_);
  return excluded_.count(index) > 0;
}

void SimGroundTruth::set_plan(const std::string& id, const model::Transform& grapple_T_stone,
                              const model::Transform& site_T_target) {
  std::lock_guard lock(mutex_);
  planned_grasp_[id] = grapple_T_stone;
  target_[id] = site_T_target;
  measured_grasp_.erase(id);
}

std::optional<model::Transform> SimGroundTruth::planned_grasp(const std::string& id) const {
  std::lock_guard lock(mutex_);
  const auto it = planned_grasp_.find(id);
  if (it == planned_grasp_.end()) return std::nullopt;
  return it->second;
}

void SimGroundTruth::set_measured_grasp(const std::string& id,
                                        const model::Transform& grapple_T_stone) {
  std::lock_guard lock(mutex_);
  measured_grasp_[id] = grapple_T_stone;
}

std::optional<model::Transform> SimGroundTruth::measured_grasp(const std::string& id) const {
  std::lock_guard lock(mutex_);
  const auto it = measured_grasp_.find(id);
  if (it == measured_grasp_.end()) return std::nullopt;
  return it->second;
}

void SimGroundTruth::set_target(const std::string& id, const model::Transform& site_T_target) {
  std::lock_guard lock(mutex_);
  target_[id] = site_T_target;
}

std::optional<model::Transform> SimGroundTruth::target(const std::string& id) const {
  std::lock_guard lock(mutex_);
  const auto it = target_.find(id);
  if (it == target_.end()) return std::nullopt;
  return it->second;
}

void SimGroundTruth::set_estimate(std::size_t index, const model::Transform& site_T_stone) {
  std::lock_guard lock(mutex_);
  estimate_[index] = site_T_stone;
}

std::optional<model::Transform> SimGroundTruth::estimate(std::size_t index) const {
  std::lock_guard lock(mutex_);
  const auto it = estimate_.find(index);
  if (it == estimate_.end()) return std::nullopt;
  return it->second;
}

void SimGroundTruth::set_loose_estimate(std::size_t index, const model::Transform& site_T_stone) {
  std::lock_guard lock(mutex_);
  loose_estimate_[index] = site_T_stone;
}

std::optional<model::Transform> SimGroundTruth::loose_estimate(std::size_t index) const {
  std::lock_guard lock(mutex_);
  const auto it = loose_estimate_.find(index);
  if (it == loose_estimate_.end()) return std::nullopt;
  return it->second;
}

void SimGroundTruth::set_flip_request(std::size_t index, const FlipRequest& request) {
  std::lock_guard lock(mutex_);
  flip_request_[index] = request;
}

std::optional<SimGroundTruth::FlipRequest> SimGroundTruth::flip_request(std::size_t index) const {
  std::lock_guard lock(mutex_);
  const auto it = flip_request_.find(index);
  if (it == flip_request_.end()) return std::nullopt;
  return it->second;
}

model::Transform SimGroundTruth::believed_pose(std::size_t index, const Snapshot& snapshot) const {
  if (auto e = estimate(index)) return *e;
  if (snapshot.held != index && !is_placed(index))
    if (auto e = loose_estimate(index)) return *e;
  return true_model_pose(index, snapshot);
}

// ---------------------------------------------------------------- SimWorldService

SimWorldService::SimWorldService(SimGroundTruth& truth, const model::SiteSpec& site,
                                 const model::Heightfield& terrain,
                                 planner::PlannerSettings settings)
    : truth_(truth),
      terrain_(terrain),
      wall_(site.wall, terrain),
      planner_(wall_, terrain_, settings),
      attributes_(truth.stones().size()),
      attribute_models_(truth.stones().size()) {
  attribute_settings_.fpfh_radius_m = settings.fpfh_radius_m;
}

void SimWorldService::set_spin_scan_digitize(bool on) {
  std::lock_guard lock(mutex_);
  spin_scan_digitize_ = on;
}

tasks::SurveyResult SimWorldService::survey(const tasks::CancellationToken& cancel) {
  if (cancel.cancelled()) return {tasks::ServiceStatus::kCancelled, {}, {}};
  tasks::SurveyResult r;
  if (!lidar_) {
    // GROUND TRUTH: the simulator's inventory stands in for the sweep + detect_stones.
    r.status = tasks::ServiceStatus::kOk;
    for (const auto& s : truth_.stones()) r.stones.push_back(s.id);
    r.detail = "ground truth: simulator inventory";
    std::lock_guard lock(mutex_);
    digitized_ = 0;
    return r;
  }
  // Paper 3.2: ground segmentation and Euclidean clustering on the map of the site. The
  // returns: the full cabin turn Survey streamed (MotionGoal::kSurveySweep), else a scan from
  // here; the machine's own returns were dropped by the feed.
  std::optional<LidarScan> scan;
  bool from_sweep = false;
  {
    const std::size_t sweep = lidar_->sweeps_started();
    std::lock_guard lock(mutex_);
    if (sweep != sweep_used_) {
      scan = lidar_->last_sweep();
      sweep_used_ = sweep;
      from_sweep = !scan->site_points.empty();
    }
  }
  if (!from_sweep) scan = lidar_->request_scan(3.0 * scan_s_, cancel);
  if (!scan) return {tasks::ServiceStatus::kCancelled, {}, {}};
  const model::PointCloud cloud = voxel_means(scan->site_points, 0.02);
  if (cancel.cancelled()) return {tasks::ServiceStatus::kCancelled, {}, {}};
  const auto started = std::chrono::steady_clock::now();
  const perception::DetectionResult detected =
      perception::detect_stones(cloud, {}, survey_detection_params_);
  if (detected.status != perception::DetectionStatus::kOk) {
    r.status = tasks::ServiceStatus::kFailed;
    r.detail = fmt::format("stone detection: {}: {}", perception::to_string(detected.status),
                           detected.message);
    return r;
  }
  // Which stone each detection is: the digitize stand-in (see the header). Greedy on the xy
  // distance between the detection's box centre and the loose stones' true centres.
  const auto snap = truth_.snapshot();
  const auto& stones = truth_.stones();
  struct Pair {
    double distance_m;
    std::size_t detection, stone;
  };
  std::vector<Pair> pairs;
  for (std::size_t d = 0; d < detected.detections.size(); ++d) {
    const model::Vector3 c = detected.detections[d].box.pose.translation();
    for (std::size_t k = 0; k < stones.size(); ++k) {
      if (truth_.is_placed(k) || truth_.is_excluded(k) || snap.held == k) continue;
      const double dist = (snap.site_T_stone[k].translation() - c).head<2>().norm();
      if (dist <= survey_gate_.max_identity_m) pairs.push_back({dist, d, k});
    }
  }
  std::sort(pairs.begin(), pairs.end(), [](const Pair& a, const Pair& b) {
    return std::tie(a.distance_m, a.detection, a.stone) <
           std::tie(b.distance_m, b.detection, b.stone);
  });
  // What the ICP of each stone sees: its cluster and the points around it that are no stone's
  // (the ground, whose RANSAC plane the refinement removes itself: on the cluster alone it took
  // a broad facet of the stone for the ground and cut the stone away; other detections' points
  // are left out, as relocalize_stone leaves out the other stones).
  const auto key = [](const model::Vector3& v) {
    return std::array<std::int64_t, 3>{std::llround(v.x() * 1000.0), std::llround(v.y() * 1000.0),
                                       std::llround(v.z() * 1000.0)};
  };
  std::set<std::array<std::int64_t, 3>> on_a_stone;
  for (const auto& d : detected.detections)
    for (const auto& q : d.points) on_a_stone.insert(key(q.as_vector()));
  std::vector<model::Vector3> free_points;
  for (const auto& q : cloud)
    if (!on_a_stone.count(key(q.as_vector()))) free_points.push_back(q.as_vector());
  std::vector<bool> detection_used(detected.detections.size(), false);
  std::map<std::size_t, SurveyedStone> surveyed;
  for (const Pair& p : pairs) {
    if (detection_used[p.detection] || surveyed.count(p.stone)) continue;
    detection_used[p.detection] = true;
    const perception::Detection& d = detected.detections[p.detection];
    SurveyedStone& out = surveyed[p.stone];
    out = {d.points, d.points, d.box.pose.translation(), d.box.extents(), d.ground_z_m};
    const double reach = 0.5 * d.box.extents().norm() + survey_params_.prior_error_margin_m +
                         survey_params_.ground_search_margin_m;
    for (const auto& v : free_points)
      if ((v - out.box_centre).head<2>().norm() <= reach) out.points.push_back(v);
  }
  const std::size_t ghosts =
      static_cast<std::size_t>(std::count(detection_used.begin(), detection_used.end(), false));
  std::vector<std::string> missed;
  for (std::size_t k = 0; k < stones.size(); ++k) {
    if (truth_.is_placed(k) || truth_.is_excluded(k) || snap.held == k) continue;
    if (surveyed.count(k)) {
      r.stones.push_back(stones[k].id);
      continue;
    }
    double nearest = std::numeric_limits<double>::infinity();
    for (const auto& d : detected.detections)
      nearest = std::min(
          nearest,
          (snap.site_T_stone[k].translation() - d.box.pose.translation()).head<2>().norm());
    missed.push_back(fmt::format("{} (nearest detection {:.2f} m away)", stones[k].id, nearest));
    truth_.exclude(k);  // the controller does not know it is there
  }
  const double detect_s = seconds_since(started);
  {
    std::lock_guard lock(mutex_);
    surveyed_ = std::move(surveyed);
    digitized_ = 0;
    figures_.survey_from_sweep = from_sweep;
    figures_.survey_returns = scan->site_points.size();
    figures_.survey_points = cloud.size();
    figures_.survey_detections = detected.detections.size();
    figures_.survey_ghosts = ghosts;
    figures_.survey_missed = missed.size();
  }
  for (const auto& id : missed)
    spdlog::warn("survey: no detection at stone {}: it is left out of the build", id);
  for (std::size_t d = 0; d < detected.detections.size(); ++d)
    if (!detection_used[d])
      spdlog::info("survey: detection at ({:.2f}, {:.2f}), {} points: no stone lies there",
                   detected.detections[d].box.pose.translation().x(),
                   detected.detections[d].box.pose.translation().y(),
                   detected.detections[d].points.size());
  r.status = tasks::ServiceStatus::kOk;
  r.detail = fmt::format(
      "{} detections on {} points ({} returns, {}), {} stones, {} ignored, {} missed; {:.1f} s",
      detected.detections.size(), cloud.size(), scan->site_points.size(),
      from_sweep ? "survey sweep" : "fixed scan", r.stones.size(), ghosts, missed.size(), detect_s);
  spdlog::info("survey: {}", r.detail);
  return r;
}

namespace {

// A put-back fit below this ICP fitness (the share of scene points within the inlier distance)
// that moved more than these from the set-down is not believed.
constexpr double kPutBackTrustedFitness = 0.95;
constexpr double kPutBackAstrayM = 0.03;
constexpr double kPutBackAstrayDeg = 5.0;

/// What the survey saw of a stone, as a solid to plan its pick-up on (paper 3.2: "an initial
/// grasp configuration on the not yet reconstructed stone segments"): the hull of its cluster and
/// of the cluster's shadow on the ground under it (the side on the ground is never seen).
/// Returns the stone (canonical frame) and its site pose; nullopt for a cluster with no volume.
std::optional<std::pair<model::Stone, model::Transform>> survey_proxy(
    const std::string& id, const model::PointCloud& cluster, const model::Heightfield& terrain,
    double density_kg_m3) {
  std::vector<model::Vector3> points;
  for (const auto& q : cluster) {
    const model::Vector3 p = q.as_vector();
    points.push_back(p);
    points.emplace_back(p.x(), p.y(), terrain.height_at(p.x(), p.y()));
  }
  try {
    const physics::ConvexHull hull = physics::compute_convex_hull(points);
    model::TriangleMesh mesh;
    mesh.vertices = hull.vertices;
    for (const auto& f : hull.faces)
      for (std::size_t k = 1; k + 1 < f.vertices.size(); ++k)
        mesh.faces.push_back({static_cast<int>(f.vertices[0]), static_cast<int>(f.vertices[k]),
                              static_cast<int>(f.vertices[k + 1])});
    model::Stone stone = model::make_stone(id, std::move(mesh), density_kg_m3);
    const model::Transform site_T_stone = stone.canonical_T_source.inverse(Eigen::Isometry);
    return std::make_pair(std::move(stone), site_T_stone);
  } catch (const std::invalid_argument&) {
    return std::nullopt;
  }
}

// Resting on the terrain: `pose` moved vertically until the stone's lowest vertex is at the
// terrain height under it.
void rest_on_terrain(const model::Stone& stone, const model::Heightfield& terrain,
                     model::Transform& pose) {
  double lift = -std::numeric_limits<double>::infinity();
  for (const auto& v : stone.mesh.vertices) {
    const model::Vector3 p = pose * v;
    lift = std::max(lift, terrain.height_at(p.x(), p.y()) - p.z());
  }
  if (std::isfinite(lift)) pose.translation().z() += lift;
}

}  // namespace

model::PointCloud SimWorldService::stone_scene(const model::PointCloud& site_points,
                                               const model::Stone& stone,
                                               const model::Vector3& centre,
                                               const perception::RefinementParams& params,
                                               double voxel_m) const {
  // The returns the refinement's own crop and ground search can use, above the terrain model;
  // voxel means.
  double radius = 0.0;
  for (const auto& v : stone.mesh.vertices) radius = std::max(radius, v.norm());
  const double keep_m =
      radius + std::max(params.prior_error_margin_m, params.ground_search_margin_m);
  model::PointCloud cloud;
  for (const auto& q : site_points) {
    const model::Vector3 p = q.as_vector();
    if ((p - centre).norm() > keep_m) continue;
    if (p.z() < terrain_.height_at(p.x(), p.y()) + params.ground_distance_m) continue;
    cloud.push_back(p);
  }
  return voxel_means(cloud, voxel_m);
}

std::vector<perception::KnownStonePose> SimWorldService::stones_near(
    std::size_t index, const model::Vector3& centre, const SimGroundTruth::Snapshot& snapshot,
    std::vector<std::shared_ptr<const model::Stone>>& pinned) const {
  std::vector<perception::KnownStonePose> others;
  for (std::size_t k = 0; k < truth_.stones().size(); ++k) {
    if (k == index || truth_.is_lost(k)) continue;
    const model::Transform pose = truth_.believed_pose(k, snapshot);
    if ((pose.translation() - centre).head<2>().norm() < 4.0) {
      pinned.push_back(truth_.model(k));
      others.push_back({pinned.back().get(), pose});
    }
  }
  return others;
}

SimWorldService::DetectionSearch SimWorldService::search_detections(
    const model::Stone& stone, const model::Transform& prior, const model::PointCloud& site_points,
    std::span<const perception::KnownStonePose> others, double radius_m,
    const std::function<bool(const model::Vector3&)>& admit,
    const std::function<bool(const perception::RefinementResult&)>& accept,
    const tasks::CancellationToken& cancel) const {
  DetectionSearch out;
  model::PointCloud area;
  for (const auto& q : site_points)
    if ((q.as_vector() - prior.translation()).head<2>().norm() <= radius_m) area.push_back(q);
  area = voxel_means(area, 0.02);
  const auto detected = perception::detect_stones(area, {}, survey_detection_params_);
  out.detections = detected.detections.size();
  std::vector<std::pair<double, model::Vector3>> starts;
  for (const auto& d : detected.detections) {
    const model::Vector3 c = d.box.pose.translation();
    const bool other = std::any_of(others.begin(), others.end(), [&](const auto& k) {
      return (k.frame_T_stone.translation() - c).template head<2>().norm() <
             flipped_gate_.other_stone_m;
    });
    if (!other && admit(c)) starts.emplace_back((c - prior.translation()).head<2>().norm(), c);
  }
  std::sort(starts.begin(), starts.end(),
            [](const auto& a, const auto& b) { return a.first < b.first; });
  if (starts.size() > flipped_gate_.wide_search_starts)
    starts.resize(flipped_gate_.wide_search_starts);
  out.candidates = starts.size();
  for (const auto& [distance_m, c] : starts) {
    if (cancel.cancelled()) break;
    model::Transform at = prior;
    at.translation() = model::Vector3(c.x(), c.y(), prior.translation().z());
    rest_on_terrain(stone, terrain_, at);
    const model::PointCloud near =
        stone_scene(site_points, stone, at.translation(), flipped_params_, kFlippedVoxelM);
    auto fit = perception::refine_in_map(stone, at, near, others,
                                         perception::OrientationPrior::kUnknown, flipped_params_);
    ++out.fits;
    const double from_detection = (fit.pose.translation() - c).head<2>().norm();
    spdlog::debug("search for {}: at the object {:.2f} m away: {} ({:.2f} m from it)", stone.id,
                  distance_m, fit.message, from_detection);
    if (fit.status == perception::RefinementStatus::kConverged &&
        from_detection <= flipped_gate_.max_offset_m &&
        (!out.found || fit.fitness > out.found->fitness) && accept(fit))
      out.found = std::move(fit);
  }
  return out;
}

tasks::DigitizeTarget SimWorldService::digitize_next(const tasks::CancellationToken& cancel) {
  tasks::DigitizeTarget out;
  if (cancel.cancelled()) {
    out.status = tasks::ServiceStatus::kCancelled;
    return out;
  }
  const auto to_do = [&](std::size_t k) { return !attributes_[k] && !truth_.is_excluded(k); };
  const auto count_to_do = [&](std::optional<std::size_t> but) {
    std::size_t n = 0;
    for (std::size_t k = 0; k < attributes_.size(); ++k)
      if (k != but && to_do(k)) ++n;
    return n;
  };
  std::optional<std::size_t> next;
  bool spin = false;
  std::optional<SurveyedStone> surveyed;
  {
    std::lock_guard lock(mutex_);
    for (std::size_t k = digitized_; k < attributes_.size() && !next; ++k)
      if (to_do(k)) next = k;
    if (!next) {
      out.status = tasks::ServiceStatus::kOk;
      out.remaining = 0;
      out.detail = "every stone digitized";
      return out;
    }
    digitized_ = *next + 1;
    if (lidar_ && surveyed_.count(*next)) surveyed = surveyed_.at(*next);
    spin = spin_scan_digitize_ && surveyed.has_value();
  }
  const std::size_t k = *next;
  const model::Stone& truth_stone = truth_.stones()[k];  // its id (the simulator's label)
  if (spin) {
    // Paper 3.2: pick the stone up on what the survey saw of it; the runtime then spins it in
    // front of the LiDARs (reconstruct_held) and sets it back down (locate_digitized).
    auto proxy = survey_proxy(truth_stone.id, surveyed->cluster, terrain_,
                              reconstruction_params_.density_kg_m3);
    std::lock_guard lock(mutex_);
    if (!proxy) {
      spdlog::warn("digitize {}: its survey cluster ({} points) spans no volume; left out",
                   truth_stone.id, surveyed->cluster.size());
      truth_.exclude(k);
      out.status = tasks::ServiceStatus::kOk;
      out.remaining = count_to_do(std::nullopt);
      out.detail = truth_stone.id + " left out (no volume in its survey cluster)";
      return out;
    }
    // GROUND TRUTH for the stand-ins and error figures only: the proxy's frame in the stone's.
    const model::Transform true_T_proxy =
        truth_.snapshot().site_T_stone[k].inverse(Eigen::Isometry) * proxy->second;
    const double proxy_volume = proxy->first.mass_properties.volume;
    truth_.set_model(k, std::move(proxy->first), true_T_proxy, false);
    truth_.set_loose_estimate(k, proxy->second);
    out.status = tasks::ServiceStatus::kOk;
    out.stone_id = truth_stone.id;
    out.scan_needed = true;
    out.remaining = count_to_do(k);
    out.detail = fmt::format("{}: pick-up planned on its survey hull ({} points, {:.2f} m3)",
                             truth_stone.id, surveyed->cluster.size(), proxy_volume);
    spdlog::info("digitize {}", out.detail);
    return out;
  }
  // GROUND TRUTH: the simulator's mesh stands in for the spin scan + reconstruct_held_stone; the
  // planner's attributes are computed from it (real work), and with the LiDARs the stone is then
  // localised where it lies (localize_surveyed, real work).
  auto model = truth_.model(k);
  auto a = planner::compute_stone_attributes(*model, attribute_settings_);
  {
    std::lock_guard lock(mutex_);
    attributes_[k] = std::move(a);
    attribute_models_[k] = model;
  }
  if (surveyed) localize_surveyed(k, cancel);
  if (cancel.cancelled()) {
    out.status = tasks::ServiceStatus::kCancelled;
    return out;
  }
  std::lock_guard lock(mutex_);
  out.status = tasks::ServiceStatus::kOk;
  out.remaining = count_to_do(std::nullopt);
  out.detail = truth_stone.id + ": the simulator's mesh (ground truth)";
  return out;
}

tasks::ServiceStatus SimWorldService::reconstruct_held(const std::string& stone_id,
                                                       const tasks::CancellationToken& cancel) {
  if (cancel.cancelled()) return tasks::ServiceStatus::kCancelled;
  const auto i = truth_.index_of(stone_id);
  if (!i || !lidar_) return tasks::ServiceStatus::kFailed;
  // Paper 3.2 "Reconstruction": the returns of the held stone recorded while the rotator spun it
  // (the feed dropped the machine's own, the grapple and jaws included), each step in the
  // grapple's pose by forward kinematics; perception filters the grapple once more, cleans,
  // Poisson-reconstructs and closes the surface.
  LidarScan sweep = lidar_->last_sweep();
  {
    // A recording used before (no spin since) is no scan of this stone.
    const std::size_t started = lidar_->sweeps_started();
    std::lock_guard lock(mutex_);
    if (started == sweep_used_) sweep = LidarScan{};
    sweep_used_ = started;
  }
  std::vector<perception::ConvexPolytope> grapple;
  for (const auto& shape : machine_->grapple_collision(sweep.opening_m))
    grapple.push_back(perception::ConvexPolytope::from_vertices(shape.vertices));
  std::size_t points = 0;
  for (const auto& g : sweep.grapple_scans) points += g.points_site.size();
  const auto started = std::chrono::steady_clock::now();
  const auto rec = perception::reconstruct_held_stone(sweep.grapple_scans, grapple, stone_id,
                                                      reconstruction_params_);
  const double reconstruct_s = seconds_since(started);
  if (cancel.cancelled()) return tasks::ServiceStatus::kCancelled;
  const auto snap = truth_.snapshot();
  std::lock_guard lock(mutex_);
  ++figures_.digitize_scanned;
  figures_.digitize_scan_points_min =
      figures_.digitize_scanned == 1 ? points : std::min(figures_.digitize_scan_points_min, points);
  figures_.digitize_reconstruct_s_max =
      std::max(figures_.digitize_reconstruct_s_max, reconstruct_s);
  if (rec.status != perception::ReconstructionStatus::kOk || !rec.stone) {
    ++figures_.digitize_not_reconstructed;
    spdlog::warn(
        "digitize {}: no stone reconstructed from the spin scan ({}: {}; {} returns in {} "
        "steps, {:.1f} s); it is put back and left out of the build",
        stone_id, perception::to_string(rec.status), rec.message, points,
        sweep.grapple_scans.size(), sweep.duration_s);
    truth_.exclude(*i);
    return tasks::ServiceStatus::kNotFound;
  }
  // Where it lay: the grapple at the pick (the pick-up's goal and planned grasp, on the proxy),
  // with the stone where the reconstruction has it in the jaws. The set-down aims there.
  const model::Transform grapple_T_model = rec.grapple_T_stone;
  const auto planned = truth_.planned_grasp(stone_id);
  const auto goal = truth_.target(stone_id);
  if (!planned || !goal) return tasks::ServiceStatus::kFailed;
  const model::Transform site_T_grapple_pick = *goal * planned->inverse(Eigen::Isometry);
  const model::Transform put_back = site_T_grapple_pick * grapple_T_model;
  // GROUND TRUTH for the stand-ins and error figures only.
  const model::Transform true_T_model =
      snap.site_T_stone[*i].inverse(Eigen::Isometry) * snap.site_T_grapple * grapple_T_model;
  const double true_volume = truth_.stones()[*i].mass_properties.volume;
  const double volume = rec.stone->mass_properties.volume;
  const double volume_error = std::abs(volume - true_volume) / std::max(1e-9, true_volume);
  truth_.set_model(*i, *rec.stone, true_T_model, true);
  truth_.set_plan(stone_id, grapple_T_model, put_back);
  truth_.set_measured_grasp(stone_id, grapple_T_model);
  auto model = truth_.model(*i);
  attributes_[*i] = planner::compute_stone_attributes(*model, attribute_settings_);
  attribute_models_[*i] = model;
  ++figures_.digitize_reconstructed;
  figures_.digitize_volume_error_max = std::max(figures_.digitize_volume_error_max, volume_error);
  spdlog::info(
      "digitize {}: reconstructed from {} returns in {} steps ({:.1f} s of spin, Poisson depth "
      "{}, {} holes filled, {:.1f} s): {:.3f} m3, {:.0f} kg (true {:.3f} m3: {:+.1f} %)",
      stone_id, points, sweep.grapple_scans.size(), sweep.duration_s, rec.poisson_depth_used,
      rec.holes_filled, reconstruct_s, volume, model->mass(), true_volume,
      100.0 * (volume - true_volume) / std::max(1e-9, true_volume));
  return tasks::ServiceStatus::kOk;
}

tasks::ServiceStatus SimWorldService::locate_digitized(const std::string& stone_id,
                                                       const tasks::CancellationToken& cancel) {
  if (cancel.cancelled()) return tasks::ServiceStatus::kCancelled;
  const auto i = truth_.index_of(stone_id);
  if (!i || !lidar_) return tasks::ServiceStatus::kFailed;
  if (truth_.is_excluded(*i)) return tasks::ServiceStatus::kNotFound;
  const auto prior = truth_.target(stone_id);
  if (!prior) return tasks::ServiceStatus::kFailed;
  // ICP of the new model, orientation known (it was just set down as held), on the returns
  // recorded during the retreat, else a scan from here; the terrain and the other stones near it
  // (where the services believe them) are left out.
  std::optional<LidarScan> scan;
  {
    const std::size_t sweep = lidar_->sweeps_started();
    std::lock_guard lock(mutex_);
    if (sweep != sweep_used_) {
      scan = lidar_->last_sweep();
      sweep_used_ = sweep;
      if (scan->site_points.empty()) scan.reset();
    }
  }
  if (!scan) scan = lidar_->request_scan(3.0 * scan_s_, cancel);
  if (!scan) return tasks::ServiceStatus::kCancelled;
  const auto model = truth_.model(*i);
  const model::PointCloud cloud =
      stone_scene(scan->site_points, *model, prior->translation(), put_back_params_, 0.02);
  const auto snap = truth_.snapshot();
  std::vector<std::shared_ptr<const model::Stone>> other_models;
  const auto others = stones_near(*i, prior->translation(), snap, other_models);
  auto r = perception::refine_in_map(*model, *prior, cloud, others,
                                     perception::OrientationPrior::kKnown, put_back_params_);
  const bool known_ok = r.ok();
  if (!known_ok)
    r = perception::refine_in_map(*model, *prior, cloud, others,
                                  perception::OrientationPrior::kUnknown, flipped_params_);
  // The set-down is a strong prior (the grasp was measured in the jaws; put-backs land within
  // 1-2 cm and 2 deg). A poor fit that moved far from it is ICP gone astray, not the stone: a
  // 12-stone run's put-back, set down 1.1 cm / 1.9 deg from the truth, fitted at 0.88 after
  // moving 3.7 cm / 8.8 deg, and that stone's grasps and set-downs went wrong from there. A
  // stone that rolled away fits well where it lies.
  bool kept_set_down = false;
  if (known_ok && r.fitness < kPutBackTrustedFitness &&
      ((r.pose.translation() - prior->translation()).norm() > kPutBackAstrayM ||
       rotation_deg(r.pose, *prior) > kPutBackAstrayDeg)) {
    spdlog::warn(
        "digitize {}: ICP fitted at {:.3f} after moving {:.3f} m / {:.1f} deg from the "
        "set-down; the set-down pose is kept",
        stone_id, r.fitness, (r.pose.translation() - prior->translation()).norm(),
        rotation_deg(r.pose, *prior));
    r.pose = *prior;
    kept_set_down = true;
  }
  const double offset_m = (r.pose.translation() - prior->translation()).head<2>().norm();
  std::string why;
  if (!r.ok())
    why = r.message;
  else if (offset_m > flipped_gate_.max_offset_m)
    why = fmt::format("{:.2f} m from where it was set down (limit {:.2f} m)", offset_m,
                      flipped_gate_.max_offset_m);
  const model::Transform truth = truth_.true_model_pose(*i, snap);
  const double error_m = (r.pose.translation() - truth.translation()).norm();
  const double error_deg = rotation_deg(r.pose, truth);
  std::lock_guard lock(mutex_);
  if (!why.empty()) {
    ++figures_.digitize_not_located;
    spdlog::warn(
        "digitize {}: not found where it was set down ({}; {} points of {} returns, set down at "
        "({:.2f}, {:.2f}, {:.2f}), {:.2f} m from the truth); it is left out of the build",
        stone_id, why, cloud.size(), scan->returns, prior->translation().x(),
        prior->translation().y(), prior->translation().z(),
        (prior->translation() - truth.translation()).norm());
    truth_.exclude(*i);
    return tasks::ServiceStatus::kNotFound;
  }
  ++figures_.digitize_located;
  figures_.digitize_locate_error_max_m = std::max(figures_.digitize_locate_error_max_m, error_m);
  figures_.digitize_locate_error_max_deg =
      std::max(figures_.digitize_locate_error_max_deg, error_deg);
  truth_.set_loose_estimate(*i, r.pose);
  spdlog::info(
      "digitize {}: found where it was set down ({}ICP{}, fitness {:.3f}, {} points); {:.3f} m / "
      "{:.1f} deg from the set-down; error {:.3f} m / {:.1f} deg (the set-down {:.3f} m / {:.1f} "
      "deg from the truth)",
      stone_id, known_ok ? "" : "multi-start ", kept_set_down ? " refused, set-down kept" : "",
      r.fitness, cloud.size(), (r.pose.translation() - prior->translation()).norm(),
      rotation_deg(r.pose, *prior), error_m, error_deg,
      (prior->translation() - truth.translation()).norm(), rotation_deg(*prior, truth));
  return tasks::ServiceStatus::kOk;
}

void SimWorldService::localize_surveyed(std::size_t index, const tasks::CancellationToken& cancel) {
  // Multi-start ICP of the stone's mesh on its cluster (the ground is already off it); the
  // orientation is unknown: 24 cube rotations x yaws from the box centre.
  SurveyedStone surveyed;
  {
    std::lock_guard lock(mutex_);
    surveyed = surveyed_.at(index);
  }
  const auto model = truth_.model(index);
  const model::Stone& stone = *model;
  model::Transform prior = model::Transform::Identity();
  prior.translation() = surveyed.box_centre;
  const model::PointCloud cloud = voxel_means(surveyed.points, kFlippedVoxelM);
  if (cancel.cancelled()) return;
  const auto started = std::chrono::steady_clock::now();
  const auto r = perception::refine_in_map(stone, prior, cloud, {},
                                           perception::OrientationPrior::kUnknown, survey_params_);
  const double icp_s = seconds_since(started);
  const double offset_m = (r.pose.translation() - prior.translation()).head<2>().norm();
  std::string why;
  if (r.status != perception::RefinementStatus::kConverged)
    why = r.message;
  else if (offset_m > survey_gate_.max_offset_m)
    why = fmt::format("{:.2f} m from its detection (limit {:.2f} m)", offset_m,
                      survey_gate_.max_offset_m);
  // Error figures against the simulator's truth (read for the report and the log only).
  const model::Transform truth = truth_.true_model_pose(index, truth_.snapshot());
  const double error_m = (r.pose.translation() - truth.translation()).norm();
  const double error_deg = rotation_deg(r.pose, truth);
  {
    std::lock_guard lock(mutex_);
    figures_.survey_icp_s_max = std::max(figures_.survey_icp_s_max, icp_s);
    if (why.empty()) {
      record_accepted_fit(figures_.survey_localized, figures_.survey_fitness_min,
                          figures_.survey_error_max_m, figures_.survey_error_max_deg, r.fitness,
                          error_m, error_deg);
    } else {
      ++figures_.survey_not_localized;
    }
  }
  if (!why.empty()) {
    spdlog::warn(
        "digitize {}: not localised where it lies ({}; {} points, {} starts, fitness {:.3f}, "
        "{:.1f} s ICP; detection box {:.2f} x {:.2f} x {:.2f} m, its centre {:.2f} m from the "
        "stone's); it is left out of the build",
        stone.id, why, cloud.size(), r.starts, r.fitness, icp_s, surveyed.box_extents_m.x(),
        surveyed.box_extents_m.y(), surveyed.box_extents_m.z(),
        (surveyed.box_centre - truth.translation()).norm());
    truth_.exclude(index);
    return;
  }
  truth_.set_loose_estimate(index, r.pose);
  spdlog::info(
      "digitize {}: localised by multi-start ICP ({} starts, fitness {:.3f}, runner-up {:.3f}, "
      "{} points, {:.1f} s); error {:.3f} m / {:.1f} deg",
      stone.id, r.starts, r.fitness, r.runner_up_fitness, cloud.size(), icp_s, error_m, error_deg);
}

tasks::PlacementResult SimWorldService::plan_placement(std::size_t top_k,
                                                       const tasks::AvoidByStone& avoid_for_stone,
                                                       const tasks::CancellationToken& cancel) {
  return plan_among({}, {}, top_k, cancel, avoid_for_stone);
}

tasks::PlacementResult SimWorldService::plan_placement_for(
    const std::string& stone_id, const std::vector<model::Vector3>& avoid_m, std::size_t top_k,
    const tasks::CancellationToken& cancel) {
  return plan_among(stone_id, avoid_m, top_k, cancel);
}

tasks::PlacementResult SimWorldService::plan_among(const std::string& only,
                                                   const std::vector<model::Vector3>& avoid_m,
                                                   std::size_t top_k,
                                                   const tasks::CancellationToken& cancel,
                                                   const tasks::AvoidByStone& avoid_for_stone) {
  if (cancel.cancelled()) return {tasks::ServiceStatus::kCancelled, {}, {}};
  const auto& stones = truth_.stones();
  // plan() takes one attributes list; stones not digitized yet are simply not available.
  std::vector<planner::StoneAttributes> attributes(stones.size());
  std::vector<std::shared_ptr<const model::Stone>> pinned;  // the models the attributes point at
  std::vector<std::size_t> available;
  {
    std::lock_guard lock(mutex_);
    for (std::size_t i = 0; i < stones.size(); ++i) {
      if (!attributes_[i]) continue;
      attributes[i] = *attributes_[i];
      pinned.push_back(attribute_models_[i]);
      if (truth_.is_placed(i)) continue;
      // The held stone is planned for even if excluded meanwhile: it is in the jaws.
      if (only.empty() ? !truth_.is_excluded(i) : stones[i].id == only) available.push_back(i);
    }
  }
  if (available.empty())
    return {tasks::ServiceStatus::kEmpty,
            {},
            only.empty() ? "no stone left (placed or excluded)"
                         : "stone " + only + " has no model to plan with"};
  // The as-built wall: the placed stones' models where the services believe them (the wall
  // rescan's estimates; GROUND TRUTH poses without LiDARs).
  const auto snap = truth_.snapshot();
  std::vector<std::shared_ptr<const model::Stone>> placed_models;
  std::vector<physics::PlacedStone> placed;
  for (std::size_t i : truth_.placed()) {
    if (truth_.is_lost(i)) continue;  // gone from the wall, where to unknown
    placed_models.push_back(truth_.model(i));
    placed.push_back({placed_models.back().get(), truth_.believed_pose(i, snap)});
  }

  const auto started = std::chrono::steady_clock::now();
  std::vector<planner::StoneAvoid> stone_avoid;
  for (const auto& [id, targets] : avoid_for_stone)
    if (const auto i = truth_.index_of(id))
      for (const auto& target : targets) stone_avoid.push_back({*i, target});
  const planner::PlanResult result =
      planner_.plan(attributes, available, placed, avoid_m, stone_avoid);
  const double planning_s = seconds_since(started);
  if (cancel.cancelled()) return {tasks::ServiceStatus::kCancelled, {}, {}};

  tasks::PlacementResult r;
  switch (result.status) {
    case planner::PlanStatus::kPlaced:
      r.status = tasks::ServiceStatus::kOk;
      break;
    case planner::PlanStatus::kInventoryEmpty:
      r.status = tasks::ServiceStatus::kEmpty;
      break;
    case planner::PlanStatus::kNoCandidate:
    case planner::PlanStatus::kAllRejected:
    case planner::PlanStatus::kAllUnstable:
      r.status = tasks::ServiceStatus::kNoSolution;
      break;
  }
  r.detail = std::string(planner::to_string(result.status)) +
             (result.reason.empty() ? "" : ": " + result.reason);
  if (r.status != tasks::ServiceStatus::kOk) {
    // The candidates each stage left, so that a stopped build can be read from its log.
    spdlog::info("plan: {} after {:.1f} s [{}]", r.detail, planning_s,
                 planner::stage_summary(result));
    return r;
  }
  for (const auto& p : result.ranked) {
    if (r.ranked.size() >= top_k) break;
    r.ranked.push_back(
        {p.stone_id, p.site_T_stone, p.metrics.score,
         fmt::format("under_gap {:.3f} m, face_gap {:.3f} m, height {:.2f} m",
                     p.metrics.under_gap_m, p.metrics.face_gap_m, p.metrics.height_m)});
  }
  std::lock_guard lock(mutex_);
  std::set<std::string> seen;
  for (const auto& p : result.ranked) {
    // Remembered per stone (its best candidate of this plan) for the report.
    if (!seen.insert(p.stone_id).second) continue;
    auto& rec = plans_[p.stone_id];
    rec.placement = p;
    rec.stage_counts = result.stage_counts;
    rec.planning_s = planning_s;
  }
  return r;
}

void SimWorldService::exclude_stone(const std::string& stone_id) {
  if (auto i = truth_.index_of(stone_id)) truth_.exclude(*i);
}

tasks::ServiceStatus SimWorldService::relocalize(const std::string& placed_stone,
                                                 const tasks::CancellationToken& cancel) {
  if (cancel.cancelled()) return tasks::ServiceStatus::kCancelled;
  if (!placed_stone.empty()) {
    const auto i = truth_.index_of(placed_stone);
    if (!i) return tasks::ServiceStatus::kNotFound;
    if (!lidar_ && truth_.snapshot().held == *i)
      return tasks::ServiceStatus::kFailed;  // still in the grapple
    truth_.mark_placed(*i);
  }
  // Without LiDARs (GROUND TRUTH): the as-built model is the simulator's stone poses.
  if (!lidar_) return tasks::ServiceStatus::kOk;

  // Rescan from where the retreat left the arm and refine every placed stone in it (ICP,
  // orientation known), the newest first. Prior: the last estimate, else the placement the plan
  // aimed at. Points on the other placed stones (at their believed poses) are left out of each
  // fit. A stone the scan does not show keeps its estimate; one never refined stays at the
  // simulator's pose (GROUND TRUTH, counted as placed_not_seen).
  // The returns recorded while the arm retreated and the cabin swept the wall (the runtime's
  // retreat; PlannerGraspMotionService appends the sweep), else a scan from where the arm is.
  std::optional<LidarScan> scan = lidar_->last_sweep();
  {
    std::lock_guard lock(mutex_);
    sweep_used_ = lidar_->sweeps_started();
  }
  if (scan->site_points.empty()) scan = lidar_->request_scan(scan_s_, cancel);
  if (!scan) return tasks::ServiceStatus::kCancelled;
  // The raw returns and their origins are the rays of the free-space evidence; the fits take
  // 2 cm voxel means.
  const model::PointCloud returns = scan->site_points;
  scan->site_points = voxel_means(scan->site_points, 0.02);
  const auto snap = truth_.snapshot();
  std::vector<std::size_t> order;
  for (std::size_t i : truth_.placed())
    if (!truth_.is_lost(i)) order.push_back(i);
  std::reverse(order.begin(), order.end());
  // The placed stones' models (pinned for the fits) and, for the error figures only, the
  // simulator's poses in the models' frames (GROUND TRUTH).
  std::map<std::size_t, std::shared_ptr<const model::Stone>> models;
  std::map<std::size_t, model::Transform> truth_pose;
  for (std::size_t i : order) {
    models[i] = truth_.model(i);
    truth_pose[i] = truth_.true_model_pose(i, snap);
  }
  std::size_t refined = 0, not_seen = 0, rolled_checked = 0, rolled_found = 0, kept_unseen = 0,
              moved_refused = 0;
  std::vector<std::string> lost, fallen_found;
  double error_m = 0.0, error_deg = 0.0;
  const auto evidence_text = [](const perception::ViewEvidence& e) {
    return fmt::format("{}: {} rays on it, {} through, {} short", perception::to_string(e.verdict),
                       e.rays_on_surface, e.rays_through, e.rays_short);
  };
  for (std::size_t i : order) {
    if (cancel.cancelled()) return tasks::ServiceStatus::kCancelled;
    std::optional<model::Transform> prior = truth_.estimate(i);
    if (!prior) prior = truth_.target(models[i]->id);
    if (!prior) prior = truth_pose[i];  // placed before any plan was recorded: no prior
    std::vector<perception::KnownStonePose> others;
    for (std::size_t k : order)
      if (k != i && !truth_.is_lost(k))  // lost earlier in this rescan: not there
        others.push_back({models[k].get(), truth_.believed_pose(k, snap)});
    auto r = perception::refine_in_map(*models[i], *prior, scan->site_points, others,
                                       perception::OrientationPrior::kKnown, wall_params_);
    const double moved_m = (r.pose.translation() - prior->translation()).norm();
    const double turned_deg = rotation_deg(r.pose, *prior);
    const auto error_text = [&](const model::Transform& pose) {
      return fmt::format("error {:.3f} m / {:.1f} deg",
                         (pose.translation() - truth_pose[i].translation()).norm(),
                         rotation_deg(pose, truth_pose[i]));
    };
    if (!r.ok() || moved_m > kRolledOffM || turned_deg > kRolledOffDeg) {
      // A stone that rolled or turned after its release (0.33 m and about 80 deg in one 40-stone
      // run) is not where its estimate says: the fit from there fails or moves far. But a fit
      // also fails on a stone the stones laid since cover, and an orientation-free search there
      // latched onto the neighbours' leftover points (session 23's 40-stone run: 9 of 9 such
      // searches took a pose 0.15-2.3 m from the truth, and the planner built on the phantoms).
      // So the rays decide: only an estimate they contradict is searched for, and only a pose
      // they confirm replaces it.
      const auto at_prior =
          perception::view_evidence(*models[i], *prior, returns, scan->ray_origins, view_params_);
      const bool gone = at_prior.verdict == perception::ViewVerdict::kContradicted;
      // The estimate as well confirmed as a moved pose would have to be (seen, next to no ray
      // through it): kept, whatever the fit did (a fit on the neighbours' leftovers moves far).
      const bool prior_seen = at_prior.verdict == perception::ViewVerdict::kSeen;
      const bool prior_confirmed = prior_seen && at_prior.through_share() <= kPriorConfirmedShare;
      if ((!r.ok() && !gone) || prior_confirmed) {
        ++kept_unseen;
        ++not_seen;
        spdlog::debug("rescan: {} {} ({}); the rays at its estimate say {}: kept", models[i]->id,
                      r.ok() ? "fit moved far" : "not refined", r.message,
                      evidence_text(at_prior));
        continue;
      }
      // A moved pose is taken only if the rays confirm it: seen, few rays through it, and fewer
      // than through the estimate when they see that too.
      const auto confirmed = [&](const model::Transform& pose, perception::ViewEvidence& e) {
        e = perception::view_evidence(*models[i], pose, returns, scan->ray_origins, view_params_);
        return rays_confirm(e) && (!prior_seen || e.through_share() < at_prior.through_share());
      };
      const auto credible = [&](const perception::RefinementResult& fit, const char* what) {
        perception::ViewEvidence e;
        const bool ok = confirmed(fit.pose, e);
        if (!ok) {
          ++moved_refused;
          spdlog::info("rescan: {}: the {} ({:.3f} m / {:.1f} deg from the estimate, fitness "
                       "{:.3f}) is refused, the rays say {}; {}",
                       models[i]->id, what,
                       (fit.pose.translation() - prior->translation()).norm(),
                       rotation_deg(fit.pose, *prior), fit.fitness, evidence_text(e),
                       error_text(fit.pose));
        }
        return ok;
      };
      std::optional<perception::RefinementResult> chosen;
      if (r.ok() && credible(r, "first fit")) chosen = r;
      const auto wide =
          perception::refine_in_map(*models[i], r.ok() ? r.pose : *prior, scan->site_points, others,
                                    perception::OrientationPrior::kUnknown, flipped_params_);
      ++rolled_checked;
      if (wide.status == perception::RefinementStatus::kConverged &&
          (!chosen || wide.fitness > chosen->fitness) && credible(wide, "multi-start fit")) {
        spdlog::info(
            "rescan: {} moved since its last estimate ({:.3f} m / {:.1f} deg by the first fit; "
            "the rays at the estimate say {}): multi-start ICP fitness {:.3f} against {:.3f}; {}",
            models[i]->id, moved_m, turned_deg, evidence_text(at_prior), wide.fitness, r.fitness,
            error_text(wide.pose));
        chosen = wide;
        ++rolled_found;
      }
      if (!chosen && gone) {
        // Gone from where the as-built model had it and not near there: searched for among the
        // objects of the sweep off the wall that no other stone explains (stones that rolled
        // off a 40-stone wall went 0.5-3.2 m; the wall's own clusters would take the few starts).
        std::vector<std::shared_ptr<const model::Stone>> pinned;
        const auto all_others = stones_near(i, prior->translation(), snap, pinned);
        auto search = search_detections(
            *models[i], *prior, scan->site_points, all_others, kFallenSearchM,
            [&](const model::Vector3& c) { return wall_.outside_distance(c) > kOffTheWallM; },
            [&](const perception::RefinementResult& fit) {
              perception::ViewEvidence e;
              return confirmed(fit.pose, e);
            },
            cancel);
        if (search.found) {
          chosen = std::move(search.found);
          ++rolled_found;
        }
      }
      if (chosen && wall_.outside_distance(chosen->pose.translation()) > kOffTheWallM) {
        // Found off the wall (it rolled off after its release): a loose stone again, which the
        // planner may place once more.
        truth_.unplace(i);
        truth_.set_loose_estimate(i, chosen->pose);
        fallen_found.push_back(models[i]->id);
        spdlog::warn(
            "rescan: {} fell off the wall: found {:.2f} m from its estimate, outside the wall "
            "(fitness {:.3f}); back in the inventory; {}",
            models[i]->id, (chosen->pose.translation() - prior->translation()).norm(),
            chosen->fitness, error_text(chosen->pose));
        continue;
      }
      if (!chosen) {
        ++not_seen;
        if (gone) {
          // Gone from where the as-built model had it and nowhere the rays confirm: the wall no
          // longer counts on it (plans, scenes, the other stones' fits).
          truth_.mark_lost(i);
          lost.push_back(models[i]->id);
          spdlog::warn(
              "rescan: {} is not where the as-built model had it (the rays say {}) and no fit "
              "near there is confirmed: lost from the wall, no longer planned on (the simulator "
              "has it {:.3f} m from that estimate)",
              models[i]->id, evidence_text(at_prior),
              (prior->translation() - truth_pose[i].translation()).norm());
        } else {
          spdlog::debug("rescan: {}: no moved pose confirmed, the rays at the estimate say {}: "
                        "kept", models[i]->id, evidence_text(at_prior));
        }
        continue;
      }
      r = *chosen;
    }
    if (r.ok()) {
      ++refined;
      truth_.set_estimate(i, r.pose);
      error_m = std::max(error_m, (r.pose.translation() - truth_pose[i].translation()).norm());
      error_deg = std::max(error_deg, rotation_deg(r.pose, truth_pose[i]));
      spdlog::debug("rescan: {} refined: {} ({})", models[i]->id, r.message, error_text(r.pose));
    } else {
      ++not_seen;
      spdlog::debug("rescan: {} not refined: {}", models[i]->id, r.message);
    }
  }
  // Where a lost stone went is unknown, but the sweep shows what no known stone explains near
  // where it was: obstacles for the motions (not planned on).
  std::vector<model::TriangleMesh> unexplained;
  std::vector<model::Vector3> lost_at;
  for (std::size_t i : truth_.placed())
    if (truth_.is_lost(i))
      lost_at.push_back(truth_.estimate(i).value_or(truth_.believed_pose(i, snap)).translation());
  if (!lost_at.empty()) {
    model::PointCloud area;
    for (const auto& q : scan->site_points)
      for (const auto& c : lost_at)
        if ((q.as_vector() - c).head<2>().norm() <= kFallenSearchM) {
          area.push_back(q);
          break;
        }
    std::vector<std::shared_ptr<const model::Stone>> pinned;
    std::vector<perception::KnownStonePose> known;
    for (std::size_t k = 0; k < truth_.stones().size(); ++k) {
      if (truth_.is_lost(k)) continue;
      pinned.push_back(truth_.model(k));
      known.push_back({pinned.back().get(), truth_.believed_pose(k, snap)});
    }
    const auto objects =
        perception::detect_unexplained_objects(area, known, kExplainedM, survey_detection_params_);
    for (const auto& d : objects.detections) {
      // As the survey's proxies: the cluster's hull down to its shadow on the ground (the
      // LiDARs see a stone's top and sides).
      if (auto proxy = survey_proxy("unexplained", d.points, terrain_, 2700.0)) {
        model::TriangleMesh mesh = std::move(proxy->first.mesh);
        for (auto& v : mesh.vertices) v = proxy->second * v;
        unexplained.push_back(std::move(mesh));
      }
    }
    spdlog::info(
        "rescan: {} object(s) near the {} lost stone(s) that no known stone explains: "
        "obstacles for the motions",
        unexplained.size(), lost_at.size());
  }
  truth_.set_unexplained_objects(std::move(unexplained));
  spdlog::info(
      "wall rescan ({:.1f} s of returns): {} points (2 cm voxels) of {} returns; {} of {} "
      "placed stones refined (largest error {:.3f} m, {:.1f} deg), {} not in view ({} kept where "
      "the rays do not contradict them, {} moved poses refused by the rays, {} lost), {} found "
      "fallen off the wall",
      scan->duration_s, scan->site_points.size(), scan->returns, refined, order.size(), error_m,
      error_deg, not_seen, kept_unseen, moved_refused, lost.size(), fallen_found.size());
  std::lock_guard lock(mutex_);
  ++figures_.wall_rescans;
  figures_.wall_refined += refined;
  figures_.wall_not_seen += not_seen;
  figures_.wall_multistart += rolled_checked;
  figures_.wall_multistart_taken += rolled_found;
  figures_.wall_kept_unseen += kept_unseen;
  figures_.wall_moved_refused += moved_refused;
  figures_.wall_lost_ids.insert(figures_.wall_lost_ids.end(), lost.begin(), lost.end());
  figures_.wall_fallen_found_ids.insert(figures_.wall_fallen_found_ids.end(),
                                        fallen_found.begin(), fallen_found.end());
  figures_.wall_error_max_m = std::max(figures_.wall_error_max_m, error_m);
  figures_.wall_error_max_deg = std::max(figures_.wall_error_max_deg, error_deg);
  return tasks::ServiceStatus::kOk;
}

tasks::ServiceStatus SimWorldService::relocalize_stone(const std::string& stone_id,
                                                       const tasks::CancellationToken& cancel) {
  if (cancel.cancelled()) return tasks::ServiceStatus::kCancelled;
  const auto i = truth_.index_of(stone_id);
  if (!i) return tasks::ServiceStatus::kNotFound;
  // Without LiDARs (GROUND TRUTH): the planners read the turned stone's pose from the simulator.
  if (!lidar_) return tasks::ServiceStatus::kOk;

  // Paper 3.2: multi-start ICP of the stone's mesh on a scan of where it lay. Prior: where the
  // stone was believed to be when the flip was asked for, turned so that the side asked for is
  // down (the smallest rotation, as asked), resting on the terrain model; the starts are that
  // orientation x the 24 cube rotations x yaws about the vertical (the operator's turn and the
  // roll after it are unknown). The returns: the scan sweep RelocalizeFlipped streamed towards
  // the stone (PlannerGraspMotionService, MotionGoal::kScanSweep), else a scan from here.
  const auto model = truth_.model(*i);
  const model::Stone& stone = *model;
  const auto snap = truth_.snapshot();
  const auto request = truth_.flip_request(*i);
  model::Transform prior = request ? request->site_T_stone : truth_.believed_pose(*i, snap);
  if (request && request->face_down.norm() > 1e-9) {
    const model::Vector3 d = (prior.linear() * request->face_down.normalized()).normalized();
    const model::Vector3 down(0.0, 0.0, -1.0);
    const model::Vector3 c = d.cross(down);
    if (c.norm() > 1e-6)
      prior.linear() =
          Eigen::AngleAxisd(std::atan2(c.norm(), d.dot(down)), c.normalized()) * prior.linear();
    else if (d.dot(down) < 0.0)
      prior.linear() = Eigen::AngleAxisd(M_PI, model::Vector3::UnitX()) * prior.linear();
  }
  rest_on_terrain(stone, terrain_, prior);
  std::optional<LidarScan> scan;
  bool from_sweep = false;
  {
    const std::size_t sweep = lidar_->sweeps_started();
    std::lock_guard lock(mutex_);
    if (sweep != sweep_used_) {
      scan = lidar_->last_sweep();
      sweep_used_ = sweep;
      from_sweep = !scan->site_points.empty();
    }
  }
  if (!from_sweep) scan = lidar_->request_scan(3.0 * scan_s_, cancel);
  if (!scan) return tasks::ServiceStatus::kCancelled;
  // The feed dropped the machine's own returns; the ground (terrain model) goes here, and what
  // lies beyond the refinement's own crop and ground search (the sweep saw the whole sector);
  // the rest are kFlippedVoxelM voxel means.
  const model::PointCloud cloud =
      stone_scene(scan->site_points, stone, prior.translation(), flipped_params_, kFlippedVoxelM);
  // The other stones near it, where the services believe them, are left out of the fit.
  std::vector<std::shared_ptr<const model::Stone>> other_models;
  const auto others = stones_near(*i, prior.translation(), snap, other_models);
  const auto started = std::chrono::steady_clock::now();
  auto r = perception::refine_in_map(stone, prior, cloud, others,
                                     perception::OrientationPrior::kUnknown, flipped_params_);
  // Two distinct poses that fit almost equally well (a 40-stone run lost turned stones at fitness
  // 0.943 vs 0.926) are settled by what the points alone do not say: the rays (a pose they do not
  // confirm is out) and the side the operator was asked to put down (within 45 deg of straight
  // down). Taken only when exactly one of the two passes both.
  bool settled = false;
  if (r.status == perception::RefinementStatus::kAmbiguous && r.runner_up_fitness > 0.0) {
    const auto plausible = [&](const model::Transform& pose, std::string& text) {
      const auto e = perception::view_evidence(stone, pose, scan->site_points, scan->ray_origins,
                                               view_params_);
      double down_deg = 0.0;
      if (request && request->face_down.norm() > 1e-9) {
        const model::Vector3 d = (pose.linear() * request->face_down.normalized()).normalized();
        down_deg = std::acos(std::clamp(-d.z(), -1.0, 1.0)) * 180.0 / M_PI;
      }
      text = fmt::format("rays {} ({} on it, {} through), the side asked for {:.0f} deg from down",
                         perception::to_string(e.verdict), e.rays_on_surface, e.rays_through,
                         down_deg);
      return rays_confirm(e) && down_deg <= 45.0;
    };
    std::string best_text, other_text;
    const bool best_ok = plausible(r.pose, best_text);
    const bool other_ok = plausible(r.runner_up_pose, other_text);
    spdlog::info(
        "relocalize_stone {}: ambiguous fit (fitness {:.3f} vs {:.3f}): best: {}; other: "
        "{}{}",
        stone_id, r.fitness, r.runner_up_fitness, best_text, other_text,
        best_ok != other_ok ? (best_ok ? "; the best is taken" : "; the other is taken")
                            : "; neither is taken");
    if (best_ok != other_ok) {
      if (other_ok) {
        std::swap(r.pose, r.runner_up_pose);
        std::swap(r.fitness, r.runner_up_fitness);
      }
      r.status = perception::RefinementStatus::kConverged;
      settled = true;
    }
  }
  double offset_m = (r.pose.translation() - prior.translation()).head<2>().norm();
  std::string why;
  if (r.status != perception::RefinementStatus::kConverged)
    why = r.message;
  else if (offset_m > flipped_gate_.max_offset_m)
    why = fmt::format("{:.2f} m from where it lay (limit {:.2f} m)", offset_m,
                      flipped_gate_.max_offset_m);
  std::size_t wide_starts = 0;
  const bool wide_search = !why.empty() && !cancel.cancelled();
  if (wide_search) {
    // Not found where it lay: the turn rolled it out of the fit's reach (0.84 m in a 12-stone
    // run, after a second turn). Searched for among the objects of the same returns near there
    // that no other stone explains, nearest first; each is a multi-start fit from the detection's
    // box centre, resting on the terrain model, the side asked for down.
    auto search = search_detections(
        stone, prior, scan->site_points, others, flipped_gate_.wide_search_m,
        [](const model::Vector3&) { return true; },
        [](const perception::RefinementResult&) { return true; }, cancel);
    wide_starts = search.fits;
    spdlog::info(
        "relocalize_stone {}: not where it lay ({}); searched the {} of {} objects within "
        "{:.1f} m that no other stone explains",
        stone_id, why, search.candidates, search.detections, flipped_gate_.wide_search_m);
    if (search.found) {
      spdlog::info("relocalize_stone {}: found among the objects near where it lay ({} fits)",
                   stone_id, wide_starts);
      r = std::move(*search.found);
      offset_m = (r.pose.translation() - prior.translation()).head<2>().norm();
      why.clear();
    } else {
      why += fmt::format("; nor at any of the {} objects near it no other stone explains",
                         search.candidates);
    }
  }
  const double icp_s = seconds_since(started);
  // Error figures against the simulator's truth (read for the report and the log only).
  const model::Transform truth = truth_.true_model_pose(*i, snap);
  const double error_m = (r.pose.translation() - truth.translation()).norm();
  const double error_deg = rotation_deg(r.pose, truth);
  {
    std::lock_guard lock(mutex_);
    ++figures_.flipped_attempts;
    if (from_sweep) ++figures_.flipped_from_sweep;
    if (wide_search) ++figures_.flipped_wide_searched;
    if (wide_search && why.empty()) ++figures_.flipped_wide_found;
    if (settled && why.empty()) ++figures_.flipped_ambiguity_settled;
    figures_.flipped_starts = r.starts;
    figures_.flipped_icp_s_max = std::max(figures_.flipped_icp_s_max, icp_s);
    if (why.empty()) {
      record_accepted_fit(figures_.flipped_found, figures_.flipped_fitness_min,
                          figures_.flipped_error_max_m, figures_.flipped_error_max_deg, r.fitness,
                          error_m, error_deg);
    } else {
      ++figures_.flipped_not_found;
    }
  }
  if (!why.empty()) {
    spdlog::warn(
        "relocalize_stone {}: not found ({}; {} points of {} returns, {}, {} starts, fitness "
        "{:.3f}, {:.1f} s ICP); the stone is not planned on",
        stone_id, why, cloud.size(), scan->returns, from_sweep ? "scan sweep" : "fixed scan",
        r.starts, r.fitness, icp_s);
    return tasks::ServiceStatus::kNotFound;
  }
  truth_.set_loose_estimate(*i, r.pose);
  spdlog::info(
      "relocalize_stone {}: found by multi-start ICP ({} starts, fitness {:.3f}, runner-up "
      "{:.3f}, {} scene points of {} returns, {}, {:.1f} s); {:.3f} m / {:.1f} deg from the "
      "prior; error {:.3f} m / {:.1f} deg",
      stone_id, r.starts, r.fitness, r.runner_up_fitness, r.scene_points, scan->returns,
      from_sweep ? "scan sweep" : "fixed scan", icp_s,
      (r.pose.translation() - prior.translation()).norm(), rotation_deg(r.pose, prior), error_m,
      error_deg);
  if (from_sweep) refine_neighbours_after_turn(*i, r.pose, *scan, cancel);
  return tasks::ServiceStatus::kOk;
}

void SimWorldService::refine_neighbours_after_turn(std::size_t turned,
                                                   const model::Transform& turned_pose,
                                                   const LidarScan& scan,
                                                   const tasks::CancellationToken& cancel) {
  // A stone turned over where it lies can knock the stones next to it, which the services would
  // go on believing where they were (in the session-24 runs no turn moved another stone by
  // 1 cm, so this is a guard, not a measured fix). The sweep that found the turned stone shows
  // its neighbours too: each loose stone within FlippedGate::neighbour_m is refined there
  // (orientation known), and a moved pose the rays confirm replaces its estimate.
  const auto snap = truth_.snapshot();
  std::size_t checked = 0, moved = 0;
  double moved_max_m = 0.0;
  for (std::size_t k = 0; k < truth_.stones().size(); ++k) {
    if (cancel.cancelled()) break;
    if (k == turned || truth_.is_placed(k) || truth_.is_excluded(k) || snap.held == k) continue;
    // Only stones perception has located (else believed_pose is the GROUND TRUTH stand-in).
    const auto located = truth_.loose_estimate(k);
    if (!located) continue;
    const model::Transform believed = *located;
    if ((believed.translation() - turned_pose.translation()).head<2>().norm() >
        flipped_gate_.neighbour_m)
      continue;
    const auto model = truth_.model(k);
    std::vector<std::shared_ptr<const model::Stone>> pinned;
    const auto others = stones_near(k, believed.translation(), snap, pinned);
    const model::PointCloud cloud =
        stone_scene(scan.site_points, *model, believed.translation(), put_back_params_, 0.02);
    const auto fit = perception::refine_in_map(*model, believed, cloud, others,
                                               perception::OrientationPrior::kKnown,
                                               put_back_params_);
    ++checked;
    if (fit.status != perception::RefinementStatus::kConverged) continue;
    const double d = (fit.pose.translation() - believed.translation()).norm();
    if (d < 0.01 && rotation_deg(fit.pose, believed) < 1.0) continue;
    const auto e =
        perception::view_evidence(*model, fit.pose, scan.site_points, scan.ray_origins, view_params_);
    if (!rays_confirm(e)) {
      spdlog::debug("after turning {}: {} fit {:.3f} m off its estimate refused by the rays",
                    truth_.stones()[turned].id, model->id, d);
      continue;
    }
    truth_.set_loose_estimate(k, fit.pose);
    ++moved;
    moved_max_m = std::max(moved_max_m, d);
    const model::Transform truth = truth_.true_model_pose(k, snap);  // error figure only
    spdlog::info(
        "after turning {}: {} found {:.3f} m / {:.1f} deg from its estimate (fitness {:.3f}); "
        "error {:.3f} m / {:.1f} deg",
        truth_.stones()[turned].id, model->id, d, rotation_deg(fit.pose, believed), fit.fitness,
        (fit.pose.translation() - truth.translation()).norm(), rotation_deg(fit.pose, truth));
  }
  std::lock_guard lock(mutex_);
  figures_.flip_neighbours_refined += checked;
  figures_.flip_neighbours_moved += moved;
  figures_.flip_neighbour_move_max_m = std::max(figures_.flip_neighbour_move_max_m, moved_max_m);
}

void SimWorldService::use_lidar(SimLidarFeed& feed, const model::MachineModel& machine,
                                model::Transform site_T_base, double scan_s) {
  std::lock_guard lock(mutex_);
  lidar_ = &feed;
  machine_ = &machine;
  site_T_base_ = std::move(site_T_base);
  scan_s_ = scan_s;
  // The prior is the planned grasp; the stone moves in the jaws by centimetres while they close.
  in_grapple_params_.prior_error_margin_m = 0.15;
  in_grapple_params_.max_cluster_distance_m = 0.10;
  // The one LiDAR at the scan station sees one side of the stone: ICP drifted along what that
  // side leaves free (40-stone run: up to 11 deg from the truth where the planned grasp was 2 deg
  // off); those directions stay at the planned grasp.
  in_grapple_params_.degenerate_min_eigenvalue = 0.01;
  // The turned stone: its centre stays where it lay (it drops a few cm and may roll), its
  // orientation is unknown up to the side asked for: yaws every 30 deg x the cube rotations.
  flipped_params_.prior_error_margin_m = 0.5;
  flipped_params_.max_cluster_distance_m = 0.4;
  flipped_params_.multistart_yaw_steps = 3;
  flipped_params_.multistart_keep = 4;
  // A surveyed stone: the box centre of a one-sided view is off its centre by up to half its
  // depth; the orientation is unknown.
  survey_params_ = flipped_params_;
  // The spin scan never sees the patches under the jaw pads (their returns are dropped with the
  // jaws, 5 cm grown): the holes there, up to ~50 edges at depth 7 on ODE's bedding ground and
  // 70-80 on the rigid ground (one stone gripped across a wider part), are filled; larger ones
  // still make the reconstruction fail.
  reconstruction_params_.max_hole_edges = 96;
  // A surface left with a non-manifold edge or an open hole at one depth is usually closed at
  // another (the octree cells fall differently).
  reconstruction_params_.poisson_retry_depths = {8, 6, 9};
  // The put-back lands within centimetres of where it was aimed (orientation known).
  put_back_params_.prior_error_margin_m = 0.2;
}

void SimWorldService::apply_site_perception(const model::SiteSpec& site) {
  if (site.perception_yaml.empty()) return;
  perception::PerceptionParams base;
  std::lock_guard lock(mutex_);
  base.reconstruction = reconstruction_params_;
  reconstruction_params_ =
      perception::parse_perception_params(site.perception_yaml, site.source, std::move(base),
                                          {"reconstruction"}, "drystone simulate")
          .reconstruction;
  spdlog::info("site {}: perception.reconstruction applied to the spin-scan reconstruction",
               site.source.string());
}

std::vector<std::string> SimWorldService::ground_truth_steps() const {
  std::lock_guard lock(mutex_);
  std::vector<std::string> steps{"survey", "digitize"};
  if (lidar_) steps.clear();
  if (lidar_ && !spin_scan_digitize_)
    steps.push_back("digitize (the mesh of the stone at each detection)");
  // Which simulator stone a detection is stays a label (the report's stone ids); with the spin
  // scan no planning input comes from it.
  if (!lidar_) {
    steps.push_back("relocalize_stone");
    steps.push_back("relocalize");
    steps.push_back("localize_in_grapple");
  }
  std::size_t never = 0;
  for (std::size_t i : truth_.placed())
    if (!truth_.estimate(i)) ++never;
  if (lidar_ && never > 0)
    steps.push_back("relocalize: " + std::to_string(never) +
                    " placed stone(s) the rescans never showed");
  return steps;
}

PerceptionFigures SimWorldService::figures() const {
  std::size_t never = 0;
  for (std::size_t i : truth_.placed())
    if (!truth_.estimate(i)) ++never;
  std::lock_guard lock(mutex_);
  PerceptionFigures f = figures_;
  f.placed_not_seen = never;
  return f;
}

tasks::ServiceStatus SimWorldService::localize_in_grapple(const std::string& stone_id,
                                                          const tasks::CancellationToken& cancel) {
  if (cancel.cancelled()) return tasks::ServiceStatus::kCancelled;
  const auto i = truth_.index_of(stone_id);
  if (!i) return tasks::ServiceStatus::kNotFound;
  if (!lidar_) {
    // GROUND TRUTH: the simulator says which stone the grapple holds.
    const auto snap = truth_.snapshot();
    return snap.held == *i ? tasks::ServiceStatus::kOk : tasks::ServiceStatus::kNotFound;
  }
  // The LiDARs: scan the held stone where the lift left it, bring the returns into the grapple
  // frame (forward kinematics of the reported joints), drop the ground (the site's terrain
  // model), and register them to the stone's mesh starting from the planned grasp.
  const auto prior = truth_.planned_grasp(stone_id);
  if (!prior) return tasks::ServiceStatus::kFailed;
  const auto scan = lidar_->request_scan(scan_s_, cancel);
  if (!scan) return tasks::ServiceStatus::kCancelled;
  const model::Transform site_T_grapple = site_T_base_ * machine_->base_T_grapple(scan->q);
  const model::Transform grapple_T_site = site_T_grapple.inverse(Eigen::Isometry);
  model::PointCloud cloud;
  for (const auto& q : scan->site_points) {
    const model::Vector3 p = q.as_vector();
    if (p.z() < terrain_.height_at(p.x(), p.y()) + 0.05) continue;
    cloud.push_back(grapple_T_site * p);
  }
  const auto model = truth_.model(*i);
  const model::Stone& stone = *model;
  // A fit is accepted only near the planned grasp: the stone turns and slides in the jaws while
  // they close by up to 0.12 m / 9.3 deg (measured), while a one-sided view of a few hundred
  // points also fits a wrong pose well (0.12 m / 45 deg from the prior, 68 deg from the truth,
  // fitness 0.976, was accepted once). Rejected: ICP again from starts turned about the grapple
  // axes; then a longer rescan; then the planned grasp is kept (counted as rejected).
  bool seen = false;  // some ICP start converged: the stone is in view
  double planned_fitness = 0.0;  // the planned grasp's own fitness on the latest cloud
  const auto offset_m = [&](const model::Transform& p) {
    return (p.translation() - prior->translation()).norm();
  };
  const auto why_rejected = [&](const perception::RefinementResult& f) -> std::string {
    if (!f.ok()) return f.message;
    if (f.fitness < in_grapple_gate_.min_fitness)
      return fmt::format("fitness {:.3f} < {:.2f}", f.fitness, in_grapple_gate_.min_fitness);
    if (offset_m(f.pose) > in_grapple_gate_.max_offset_m ||
        rotation_deg(f.pose, *prior) > in_grapple_gate_.max_offset_deg)
      return fmt::format(
          "{:.3f} m / {:.1f} deg from the planned grasp (limit {:.2f} m / {:.0f} deg)",
          offset_m(f.pose), rotation_deg(f.pose, *prior), in_grapple_gate_.max_offset_m,
          in_grapple_gate_.max_offset_deg);
    return {};
  };
  // Best accepted fit over the prior and starts turned by +-angle about each grapple axis (about
  // the stone's centre); two accepted fits that disagree by more than 3 cm / 5 deg within 0.01
  // fitness make the answer ambiguous (rejected).
  const auto fit = [&](const model::PointCloud& pts, bool multi_start, std::string& why) {
    std::vector<model::Transform> starts{*prior};
    if (multi_start)
      for (int axis = 0; axis < 3; ++axis)
        for (double deg : {-12.0, 12.0}) {
          model::Transform st = *prior;
          st.linear() =
              Eigen::AngleAxisd(deg * M_PI / 180.0, model::Vector3::Unit(axis)) * prior->linear();
          starts.push_back(st);
        }
    std::optional<perception::RefinementResult> best;
    std::vector<perception::RefinementResult> accepted;
    std::string first_why;
    for (const auto& st : starts) {
      auto f = perception::refine_in_cloud(stone, st, pts, perception::OrientationPrior::kKnown,
                                           in_grapple_params_);
      if (&st == &starts.front()) planned_fitness = f.prior_fitness;
      if (f.ok()) seen = true;
      const std::string w = why_rejected(f);
      if (!w.empty()) {
        if (first_why.empty()) first_why = w;
        continue;
      }
      accepted.push_back(f);
      if (!best || f.fitness > best->fitness) best = f;
    }
    if (!best) {
      why = first_why;
      return best;
    }
    for (const auto& f : accepted)
      if (f.fitness >= best->fitness - 0.01 &&
          ((f.pose.translation() - best->pose.translation()).norm() > 0.03 ||
           rotation_deg(f.pose, best->pose) > 5.0)) {
        why = fmt::format("ambiguous: fits {:.3f} m / {:.1f} deg apart (fitness {:.3f}, {:.3f})",
                          (f.pose.translation() - best->pose.translation()).norm(),
                          rotation_deg(f.pose, best->pose), f.fitness, best->fitness);
        return std::optional<perception::RefinementResult>{};
      }
    return best;
  };
  std::string why;
  std::size_t returns = scan->returns;
  auto r = fit(cloud, false, why);
  bool retried = false, rescanned = false;
  if (!r && !cloud.empty()) {
    spdlog::warn("in-grapple ICP {}: fit rejected ({}); ICP again from 7 starts", stone_id, why);
    retried = true;
    r = fit(cloud, true, why);
  }
  if (!r) {
    // Rescan: more returns of the same view (the noise and the sweep phase differ).
    spdlog::warn("in-grapple ICP {}: rejected again ({}); rescanning for {:.1f} s", stone_id, why,
                 3.0 * scan_s_);
    rescanned = true;
    const auto again = lidar_->request_scan(3.0 * scan_s_, cancel);
    if (!again) return tasks::ServiceStatus::kCancelled;
    returns += again->returns;
    const model::Transform g_T_site =
        (site_T_base_ * machine_->base_T_grapple(again->q)).inverse(Eigen::Isometry);
    for (const auto& q : again->site_points) {
      const model::Vector3 p = q.as_vector();
      if (p.z() < terrain_.height_at(p.x(), p.y()) + 0.05) continue;
      cloud.push_back(g_T_site * p);
    }
    r = fit(cloud, true, why);
  }
  // A fit that puts no more of the points on the model than the planned grasp does is not
  // evidence that the stone moved in the jaws: keep the planned grasp (see InGrappleGate).
  bool no_better = false;
  if (r && r->fitness < planned_fitness + in_grapple_gate_.min_fitness_gain) {
    spdlog::info(
        "in-grapple ICP {}: the fit ({:.3f} m / {:.1f} deg from the planned grasp, fitness {:.3f}) "
        "is no better than the planned grasp (fitness {:.3f}); keeping the planned grasp",
        stone_id, offset_m(r->pose), rotation_deg(r->pose, *prior), r->fitness, planned_fitness);
    no_better = true;
    r->pose = *prior;
    r->fitness = planned_fitness;
    r->message = fmt::format("the planned grasp (fitness {:.3f})", planned_fitness);
  }
  // Error figures against the simulator's truth (read for the report only).
  const auto snap = truth_.snapshot();
  const model::Transform true_grasp =
      snap.site_T_grapple.inverse(Eigen::Isometry) * truth_.true_model_pose(*i, snap);
  std::lock_guard lock(mutex_);
  ++figures_.in_grapple_attempts;
  if (retried) ++figures_.in_grapple_retried;
  if (rescanned) ++figures_.in_grapple_rescanned;
  figures_.grasp_offset_max_m = std::max(figures_.grasp_offset_max_m,
                                         (prior->translation() - true_grasp.translation()).norm());
  figures_.grasp_offset_max_deg =
      std::max(figures_.grasp_offset_max_deg, rotation_deg(*prior, true_grasp));
  if (no_better) ++figures_.in_grapple_no_better;
  if (r) {
    ++figures_.in_grapple_found;
    figures_.in_grapple_points_min =
        figures_.in_grapple_found == 1 ? r->scene_points
                                       : std::min(figures_.in_grapple_points_min, r->scene_points);
    const double e = (r->pose.translation() - true_grasp.translation()).norm();
    figures_.in_grapple_error_max_m = std::max(figures_.in_grapple_error_max_m, e);
    figures_.in_grapple_error_max_deg =
        std::max(figures_.in_grapple_error_max_deg, rotation_deg(r->pose, true_grasp));
    truth_.set_measured_grasp(stone_id, r->pose);
    spdlog::info(
        "in-grapple ICP {}: {} ({} of {} returns kept, {} unconstrained directions left at the "
        "planned grasp); moved {:.3f} m / {:.1f} deg from the planned grasp; error {:.3f} m / "
        "{:.1f} deg (planned grasp was off by {:.3f} m / {:.1f} deg)",
        stone_id, r->message, cloud.size(), returns, r->degenerate_directions, offset_m(r->pose),
        rotation_deg(r->pose, *prior), e, rotation_deg(r->pose, true_grasp),
        (prior->translation() - true_grasp.translation()).norm(), rotation_deg(*prior, true_grasp));
  } else {
    if (seen)
      ++figures_.in_grapple_rejected;
    else
      ++figures_.in_grapple_not_seen;
    spdlog::warn(
        "in-grapple ICP {}: no fit accepted ({}; {} of {} returns kept); keeping the planned "
        "grasp (off by {:.3f} m / {:.1f} deg from the truth)",
        stone_id, why, cloud.size(), returns,
        (prior->translation() - true_grasp.translation()).norm(), rotation_deg(*prior, true_grasp));
  }
  return tasks::ServiceStatus::kOk;
}

std::optional<PlanRecord> SimWorldService::last_plan(const std::string& stone_id) const {
  std::lock_guard lock(mutex_);
  const auto it = plans_.find(stone_id);
  if (it == plans_.end()) return std::nullopt;
  return it->second;
}

// ---------------------------------------------------------------- PlannerGraspMotionService

PlannerGraspMotionService::PlannerGraspMotionService(SimGroundTruth& truth,
                                                     const model::MachineModel& machine,
                                                     const model::SiteSpec& site,
                                                     const model::Heightfield& terrain,
                                                     GraspMotionSettings settings)
    : truth_(truth),
      machine_(machine),
      kinematics_(machine),
      site_T_base_(site.machine.site_T_base()),
      terrain_(terrain),
      settings_(std::move(settings)) {}

tasks::Trajectory PlannerGraspMotionService::extract(const planner::Trajectory& t,
                                                     const std::set<std::string>& names) const {
  // The named segments, in order, sampled every sample_dt_s (each segment's end included),
  // re-timed to start at 0; jaw segments are left out (the runtime works the grapple itself).
  // Every interval between samples also lasts long enough that no joint exceeds
  // max_velocity_fraction of its limit: the arm refuses a setpoint it cannot reach within one
  // cycle, and after one refusal every later setpoint of the stream (a planned approach moved the
  // boom 0.13 rad in 0.05 s, 7x its limit: the arm stopped, "did not arrive").
  const model::JointLimits& limits = machine_.joint_limits();
  tasks::Trajectory out;
  double t_out = 0.0, worst = 0.0;
  std::string worst_segment;
  std::optional<std::size_t> guarded_end;  // the last point of the (last) set-down
  bool escaped = false;
  for (const auto& seg : t.segments) {
    if (!names.count(seg.name) || seg.duration <= 0.0) continue;
    // The grasp approach is the empty grapple's transit until its descent around the stone
    // (where the jaws may brush it or the ground); an approach that first lifts the jaws out of
    // a stone's margin (escape) starts touching it, and is not guarded.
    if (seg.name == "escape") escaped = true;
    if (seg.name == "descend" && !escaped && !out.contact_free_until_s)
      out.contact_free_until_s = out.points.empty() ? 0.0 : t_out;
    const bool overtravel = seg.name == "set_down_overtravel";
    if (seg.name == "set_down" || seg.name == "descend" || overtravel) {
      // The set-down is a guarded move: the runtime ends it at the first contact. So is the
      // grasp's descent around the stone: a stone planned on its survey hull (one side seen,
      // extruded to the ground) was pushed up to 16 cm at 0.8 MN by jaws streamed on to the pick
      // pose in a 40-stone run.
      if (!out.guarded_from_s) out.guarded_from_s = out.points.empty() ? 0.0 : t_out;
      out.guarded_length_m +=
          (kinematics_.forward(t.sample(seg.t0 + seg.duration).q).translation() -
           kinematics_.forward(t.sample(seg.t0).q).translation())
              .norm();
    }
    const int n = std::max(1, static_cast<int>(std::ceil(seg.duration / settings_.sample_dt_s)));
    // A left-out segment in between (jaws) does not move the arm: the next one starts where
    // the last kept sample is, so its first sample is dropped.
    for (int k = out.points.empty() ? 0 : 1; k <= n; ++k) {
      const double local = seg.duration * k / n;
      const model::JointVector q = t.sample(seg.t0 + local).q;
      if (out.points.empty()) {
        out.points.push_back({0.0, q});
        continue;
      }
      double dt = settings_.time_scale * seg.duration / n;
      const model::JointVector& prev = out.points.back().position;
      double needed = 0.0;
      for (std::size_t j = 0; j < model::kJointCount; ++j) {
        double dq = q[j] - prev[j];
        if (j == 0 || j == 6) dq = std::remainder(dq, 2.0 * M_PI);
        needed = std::max(needed, std::abs(dq) / (settings_.max_velocity_fraction *
                                                  std::max(1e-6, limits[j].max_velocity)));
      }
      if (needed > dt) {
        if (needed / dt > worst) worst = needed / dt, worst_segment = seg.name;
        dt = needed;
        ++retimed_intervals_;
      }
      if (overtravel)  // slow: the first contact stops it within a few millimetres
        dt = std::max(
            dt, (kinematics_.forward(q).translation() - kinematics_.forward(prev).translation())
                        .norm() /
                    settings_.set_down_overtravel_speed_m_s);
      t_out += dt;
      out.points.push_back({t_out, q});
    }
    if (seg.name == "set_down" || seg.name == "descend") guarded_end = out.points.size() - 1;
  }
  const std::size_t guarded_last = out.points.empty() ? 0 : out.points.size() - 1;
  // The grapple's orientation along the path: the runtime reads the wrist force in the site
  // frame with it (the carry tilts and turns the grapple; the stone's weight does not change).
  out.site_R_grapple.reserve(out.points.size());
  for (const auto& p : out.points)
    out.site_R_grapple.emplace_back((site_T_base_ * kinematics_.forward(p.position)).linear());
  if (out.guarded_from_s && guarded_end) {
    // How far each point of the guarded part is from the release pose (the set-down's end; a
    // grasp approach: the pick pose): the runtime reads it at the measured joints where a contact
    // stops the descent.
    const model::Vector3 release =
        kinematics_.forward(out.points[*guarded_end].position).translation();
    out.guarded_remaining_m.assign(out.points.size(), 0.0);
    for (std::size_t k = 0; k <= *guarded_end; ++k)
      if (out.points[k].t_s >= *out.guarded_from_s - 1e-9)
        out.guarded_remaining_m[k] =
            (kinematics_.forward(out.points[k].position).translation() - release).norm();
    // The set-down's overtravel below the release pose (it ends the trajectory): negative.
    if (names.count("set_down_overtravel"))
      for (std::size_t k = *guarded_end + 1; k <= guarded_last; ++k)
        out.guarded_remaining_m[k] =
            -(kinematics_.forward(out.points[k].position).translation() - release).norm();
  }
  if (worst > 0.0)
    spdlog::warn(
        "streamed trajectory: samples slowed to {:.0f} % of the joint velocity limits (the "
        "planned {} segment was up to {:.1f}x too fast after the {:.0f}x time scale)",
        settings_.max_velocity_fraction * 100.0, worst_segment, worst, settings_.time_scale);
  return out;
}

std::unique_ptr<planner::PlanningScene> PlannerGraspMotionService::make_scene(
    std::optional<double> carried_contact_tolerance_m, bool with_stones) const {
  // Every stone where the services believe it is (believed_pose: the perception estimates, the
  // truth where there is none), no map cloud.
  const auto snap = truth_.snapshot();
  planner::SiteState state;
  state.site_T_base = site_T_base_;
  state.terrain = terrain_;
  for (std::size_t i = 0; i < truth_.stones().size() && with_stones; ++i) {
    // A lost stone's estimate is where the rays showed it is not; where it went is unknown.
    if (truth_.is_lost(i)) continue;
    const auto model = truth_.model(i);
    state.stones.push_back({model->id, model->mesh, truth_.believed_pose(i, snap),
                            model->density_kg_m3, truth_.is_placed(i)});
  }
  if (with_stones) {
    const auto objects = truth_.unexplained_objects();
    for (std::size_t k = 0; k < objects.size(); ++k)
      state.stones.push_back({fmt::format("unexplained_{}", k), objects[k],
                              model::Transform::Identity(), 2700.0, false});
  }
  planner::SceneSettings scene_settings;
  if (carried_contact_tolerance_m)
    scene_settings.carried_contact_tolerance_m = *carried_contact_tolerance_m;
  return std::make_unique<planner::PlanningScene>(machine_, std::move(state), scene_settings);
}

std::string PlannerGraspMotionService::model_verdict(const model::JointVector& q,
                                                     double opening_m) const {
  const auto scene = make_scene();
  planner::ArmQuery query;
  query.q = q;
  query.opening = opening_m;
  query.margin = 0.0;
  if (const auto touch = scene->check(query); touch.collision) return "touches: " + touch.what;
  query.margin = 0.05;
  if (const auto near = scene->check(query); near.collision)
    return "clear, within 5 cm: " + near.what;
  return "clear by 5 cm";
}

tasks::GraspPlan PlannerGraspMotionService::plan_grasp(const tasks::GraspRequest& request,
                                                       const tasks::CancellationToken& cancel) {
  tasks::GraspPlan out;
  const auto index = truth_.index_of(request.stone_id);
  if (!index) {
    out.status = tasks::ServiceStatus::kFailed;
    out.detail = "unknown stone " + request.stone_id;
    return out;
  }
  if (cancel.cancelled()) {
    out.status = tasks::ServiceStatus::kCancelled;
    return out;
  }
  // The runtime has retreated from the last release already (Place ends with the retreat). A
  // joint a little beyond its limit (the free-swinging grapple pitch after a fast cabin turn;
  // 40-stone run: every grasp refused "limits: grapple_pitch" after the 20th stone) is planned
  // from its limit: the runtime streams the plan from there, as it does for any start within
  // start_tolerance of the arm.
  model::JointVector start = request.start;
  {
    const model::JointLimits& limits = machine_.joint_limits();
    std::string clamped;
    for (std::size_t j = 0; j < model::kJointCount; ++j) {
      const auto& l = limits[j];
      if (l.continuous || l.within(start[j])) continue;
      const double to = std::clamp(start[j], l.lower, l.upper);
      if (std::abs(to - start[j]) > settings_.start_tolerance) continue;  // refused below
      clamped += fmt::format("{}{} by {:.3f}", clamped.empty() ? "" : ", ", model::kJointNames[j],
                             std::abs(to - start[j]));
      start[j] = to;
    }
    if (!clamped.empty())
      spdlog::info("{}: the arm stands beyond its joint limits ({}); planned from the limits",
                   request.stone_id, clamped);
  }
  // Digitize: picked up to be scanned, then set back down where it lies (the survey's proxy).
  const model::Transform picked = truth_.believed_pose(*index, truth_.snapshot());
  const model::Transform goal = request.put_back ? picked : request.site_T_stone_goal;

  const auto started = std::chrono::steady_clock::now();
  const auto scene = make_scene();
  // A Digitize pick-up is planned on the survey's hull: one side seen, the far side guessed.
  // The jaws open wider around it first (the tips of jaws opened 5 cm per side beyond the hull
  // landed on the stone 0.2-0.39 m above the grasp pose 3-5 times per 40-stone run), and wider
  // again each time the same stone's pick-up is planned anew (the last one met it high: one
  // stone was met 9 times in a row); where no grasp that wide works, narrower, down to the
  // grasp planner's own clearance.
  const bool on_survey_hull = request.put_back && truth_.is_proxy(*index);
  std::vector<double> clearances;
  if (on_survey_hull) {
    int attempt = 0;
    {
      std::lock_guard lock(mutex_);
      attempt = ++hull_pickups_[request.stone_id];
    }
    const double widest = settings_.survey_hull_grasp_clearance_m +
                          (attempt - 1) * settings_.survey_hull_grasp_clearance_step_m;
    for (const double c : {widest, settings_.survey_hull_grasp_clearance_m})
      if (c > settings_.grasp.clearance_m && (clearances.empty() || c < clearances.back()))
        clearances.push_back(c);
  }
  clearances.push_back(settings_.grasp.clearance_m);
  const planner::PickAndPlaceRequest pick_request{request.stone_id, goal, start, settings_.budget,
                                                  request.start_opening_m};
  planner::PickAndPlaceResult result;
  double clearance_used = clearances.front();
  for (std::size_t k = 0; k < clearances.size(); ++k) {
    planner::GraspSettings grasp_settings = settings_.grasp;
    grasp_settings.clearance_m = clearance_used = clearances[k];
    result = planner::plan_pick_and_place(*scene, kinematics_, pick_request, grasp_settings,
                                          settings_.motion);
    // An invalid start does not depend on the jaws' clearance around the stone: the escape
    // below plans from above it, with this clearance.
    const bool last = k + 1 == clearances.size();
    if (last || result.status == planner::MotionStatus::kExact ||
        result.status == planner::MotionStatus::kInvalidStart ||
        result.grasps.status == planner::GraspStatus::kFlipRequired)
      break;
    spdlog::info(
        "{}: no pick-up with {:.2f} m of jaw clearance around its survey hull ({}); "
        "trying {:.2f} m",
        request.stone_id, clearances[k], planner::to_string(result.status), clearances[k + 1]);
  }
  planner::GraspSettings grasp_used = settings_.grasp;
  grasp_used.clearance_m = clearance_used;
  if (result.status == planner::MotionStatus::kInvalidStart) {
    // The empty jaws stand within the collision margin of a stone's hull (hulls bridge a
    // stone's hollows; a retreat with no rescan sweep after it left them 2 cm off the stone just
    // placed, and every grasp after it failed the same way in a 40-stone run).
    if (auto escaped = plan_after_escape(*scene, request.stone_id, goal, start,
                                         request.start_opening_m, grasp_used))
      result = std::move(*escaped);
  }
  if (on_survey_hull && result.status == planner::MotionStatus::kExact)
    spdlog::info("{}: pick-up on its survey hull planned with {:.2f} m of jaw clearance per side",
                 request.stone_id, clearance_used);
  const double seconds = seconds_since(started);
  {
    std::lock_guard lock(mutex_);
    planning_s_[request.stone_id] += seconds;
  }
  if (cancel.cancelled()) {
    out.status = tasks::ServiceStatus::kCancelled;
    return out;
  }
  if (result.grasps.status == planner::GraspStatus::kFlipRequired && result.grasps.flip) {
    out.status = tasks::ServiceStatus::kNeedsFlip;
    out.detail = "put face " + result.grasps.flip->face + " down";
    // What relocalize_stone starts from: where the stone was planned on, the side asked for.
    truth_.set_flip_request(*index, {truth_.believed_pose(*index, truth_.snapshot()),
                                     result.grasps.flip->face_down_stone});
    std::lock_guard lock(mutex_);
    // No longer where Digitize set it down: the scan sweep after the turn is aimed at the flip
    // request (a stone turned a second time was searched for at its put-back, 0.72 m from where
    // the first turn had rolled it, and not found).
    put_back_.erase(request.stone_id);
    last_flip_ = request.stone_id;
    last_flip_face_ = result.grasps.flip->face_down_stone;
    return out;
  }
  if (result.status != planner::MotionStatus::kExact) {
    out.status = tasks::ServiceStatus::kUnreachable;
    out.detail = std::string(planner::to_string(result.status)) + " (grasp " +
                 planner::to_string(result.grasps.status) + "): " + result.message;
    // No grasp works at the placement itself: another placement may (a 40-stone run left out
    // two stones whose chosen placements no grasp could reach).
    out.goal_blocked = !request.put_back &&
                       result.grasps.status == planner::GraspStatus::kUnreachable &&
                       result.grasps.place_blocked;
    return out;
  }
  tasks::Trajectory approach = extract(result.trajectory, {"escape", "transit", "descend"});
  if (approach.points.size() < 2) {
    out.status = tasks::ServiceStatus::kFailed;
    out.detail = "pick-and-place plan without an approach";
    return out;
  }
  if (result.grasp && *result.grasp < result.grasps.grasps.size())
    truth_.set_plan(request.stone_id,
                    result.grasps.grasps[*result.grasp].stone_T_grapple.inverse(Eigen::Isometry),
                    goal);
  {
    std::lock_guard lock(mutex_);
    if (request.put_back)
      put_back_.insert(request.stone_id);
    else
      put_back_.erase(request.stone_id);
  }
  // The jaw opening of the approach: the gap at the start of the close_jaws segment.
  // and the release opening: where the open_jaws segment ends (the motion planner opens wider
  // than at the pick where the place pose and the retreat leave room).
  out.open_m = 1.0;
  for (const auto& seg : result.trajectory.segments) {
    if (seg.name == "close_jaws") out.open_m = seg.opening0;
    if (seg.name == "open_jaws") out.release_open_m = seg.opening1;
  }
  out.release_open_m = std::max(out.release_open_m, out.open_m);
  out.status = tasks::ServiceStatus::kOk;
  out.approach = std::move(approach);
  out.detail = fmt::format("grasp planned in {:.2f} s, motion {:.1f} s", seconds,
                           result.trajectory.duration());
  std::lock_guard lock(mutex_);
  plans_[request.stone_id] = Cached{result.trajectory, std::nullopt, picked, goal, std::nullopt};
  return out;
}

namespace {

const planner::TrajectorySegment* find_segment(const planner::Trajectory& t,
                                               const std::string& name) {
  for (const auto& seg : t.segments)
    if (seg.name == name) return &seg;
  return nullptr;
}

model::JointVector segment_end(const planner::Trajectory& t, const planner::TrajectorySegment& s) {
  return t.sample(s.t0 + s.duration).q;
}

model::JointVector segment_start(const planner::Trajectory& t,
                                 const planner::TrajectorySegment& s) {
  return t.sample(s.t0).q;
}

// Re-times segments (copied from possibly different plans) to run one after the other.
planner::Trajectory chain(std::vector<planner::TrajectorySegment> segments) {
  planner::Trajectory out;
  double t = 0.0;
  for (auto& s : segments) {
    s.t0 = t;
    t += s.duration;
  }
  out.segments = std::move(segments);
  return out;
}

// Where a straight line of ik_line was blocked: the step (-1: not blocked by a collision) and
// what it met.
struct LineBlock {
  int step{-1};
  planner::CollisionReport report;
};

// A straight grapple line from `from` to `to` (site frame): IK every 1 cm seeded by the previous
// point, continuous (ArmKinematics::cost <= 0.5 s per step) and valid in `context` at every point.
// When it stops early, the valid prefix is kept if it is at least `min_fraction` of the line.
// `block`, if given, says where a collision stopped it.
std::vector<model::JointVector> ik_line(const planner::PlanningScene& scene,
                                        const planner::ArmKinematics& kin,
                                        const model::Transform& base_T_site,
                                        planner::ArmQuery context, model::JointVector seed,
                                        const model::Transform& from, const model::Transform& to,
                                        double min_fraction, std::string& why,
                                        LineBlock* block = nullptr) {
  if (block) *block = {};
  const double length = (to.translation() - from.translation()).norm();
  const int steps = std::max(1, static_cast<int>(std::ceil(length / 0.01)));
  const Eigen::Quaterniond r0(from.linear()), r1(to.linear());
  std::vector<model::JointVector> q;
  int k = 0;
  for (; k <= steps; ++k) {
    const double s = double(k) / steps;
    model::Transform pose = model::Transform::Identity();
    pose.linear() = r0.slerp(s, r1).toRotationMatrix();
    pose.translation() = (1.0 - s) * from.translation() + s * to.translation();
    const auto sol = kin.solve(base_T_site * pose, seed);
    if (!sol || (!q.empty() && kin.cost(seed, *sol) > 0.5)) {
      why = "no continuous IK at step " + std::to_string(k) + " of " + std::to_string(steps);
      break;
    }
    context.q = *sol;
    if (const auto r = scene.check(context); r.collision) {
      why = "blocked at step " + std::to_string(k) + " of " + std::to_string(steps) + " (" +
            r.what + ")";
      if (block) *block = {k, r};
      break;
    }
    q.push_back(*sol);
    seed = *sol;
  }
  if (k > steps) return q;
  if (q.size() >= 2 && double(q.size() - 1) >= min_fraction * steps) return q;
  return {};
}

// make_segments over a straight line's waypoints: every 10th of them first (a spline through
// 1 cm steps tends to fail its dense check and fall back to a polyline that stops at each one),
// all of them if that fails.
bool line_segments(const planner::PlanningScene& scene, const std::vector<model::JointVector>& line,
                   const planner::ArmQuery& context, const std::string& name,
                   const planner::MotionSettings& settings,
                   std::vector<planner::TrajectorySegment>& out, std::string& message) {
  std::vector<model::JointVector> sparse;
  for (std::size_t k = 0; k < line.size(); k += 10) sparse.push_back(line[k]);
  if (sparse.back() != line.back()) sparse.push_back(line.back());
  std::vector<planner::TrajectorySegment> segs;
  if (planner::make_segments(scene, sparse, context, name, settings, segs, message)) {
    for (auto& s : segs) out.push_back(std::move(s));
    return true;
  }
  return planner::make_segments(scene, line, context, name, settings, out, message);
}

// The way back from `start` along `path` (a contact stop's way the arm came, nearest first) to
// its first point where `clear` (its q set there) is free in `scene`: {start} when start already
// is, nullopt when no point is. Each point is unwrapped next to the one before (the path may be
// written a turn away from the held setpoint: the first 12-stone run with the back-out turned
// the cabin a full circle and shoved three stones up to 1 m). With `kinematics` and
// min_travel_m > 0, the first such point where the grapple is also at least min_travel_m from
// where it stopped (the whole way, if it ends clear but never gets that far), even when start
// is clear: the contact showed the scene wrong there.
std::optional<std::vector<model::JointVector>> way_back_until_clear(
    const planner::PlanningScene& scene, planner::ArmQuery clear, const model::JointVector& start,
    const std::vector<model::JointVector>& path, const planner::ArmKinematics* kinematics = nullptr,
    double min_travel_m = 0.0) {
  std::vector<model::JointVector> way{start};
  const bool far_enough_wanted = kinematics != nullptr && min_travel_m > 0.0;
  const model::Vector3 stopped_at = far_enough_wanted
                                        ? model::Vector3(kinematics->forward(start).translation())
                                        : model::Vector3::Zero();
  const auto far_enough = [&](const model::JointVector& q) {
    return !far_enough_wanted ||
           (kinematics->forward(q).translation() - stopped_at).norm() >= min_travel_m;
  };
  clear.q = start;
  const bool clear_at_start = !scene.check(clear).collision;
  if (clear_at_start && !far_enough_wanted) return way;
  bool cleared = clear_at_start;
  for (const model::JointVector& point : path) {
    const model::JointVector q = model::unwrapped_near(way.back(), point);
    if (max_joint_difference(q, way.back()) > 1e-6) way.push_back(q);
    clear.q = q;
    cleared = !scene.check(clear).collision;
    if (cleared && far_enough(q)) return way;
  }
  // Never far enough: the whole way back, if it ends clear.
  if (far_enough_wanted && cleared && way.size() > 1) return way;
  return std::nullopt;
}

}  // namespace

std::optional<planner::PickAndPlaceResult> PlannerGraspMotionService::plan_after_escape(
    const planner::PlanningScene& scene, const std::string& stone_id, const model::Transform& goal,
    const model::JointVector& start, std::optional<double> start_opening_m,
    const planner::GraspSettings& grasp) {
  if (settings_.escape_lift_m <= 0.0) return std::nullopt;
  // Which stone refuses the start: the one that, checked as its surface points, lets it pass;
  // with the planning margin, else with none (the jaws a centimetre off it, not in it).
  planner::ArmQuery probe;
  probe.q = start;
  probe.opening = start_opening_m.value_or(0.0);  // as plan_pick_and_place checks it
  std::optional<std::size_t> offending;
  for (const double margin : {scene.settings().margin_m, 0.0}) {
    probe.margin = margin;
    for (std::size_t j = 0; j < scene.state().stones.size() && !offending; ++j) {
      probe.as_points = j;
      if (!scene.check(probe).collision) offending = j;
    }
    if (offending) break;
  }
  if (!offending) {
    probe.as_points.reset();
    probe.margin = scene.settings().margin_m;
    const planner::CollisionReport hull = scene.check(probe);
    // What still refuses it with the named stone as its surface points and no margin (another
    // stone, the terrain, a joint limit), so that a log tells a wrong stone model from the rest.
    std::string behind = "nothing named";
    if (const auto named = scene.stone_index(hull.stone_id)) {
      probe.as_points = *named;
      probe.margin = 0.0;
      behind = scene.check(probe).what;
    }
    spdlog::warn(
        "{}: start refused ({}) and no stone's surface explains it (with that stone as points "
        "and no margin: {}): no lift out",
        stone_id, hull.what, behind);
    return std::nullopt;
  }
  probe.as_points = offending;
  std::string why;
  auto escape = lift_straight_up(scene, start, probe, "escape", 0.5, why);
  if (!escape) {
    spdlog::warn(
        "{}: start refused (the jaws within the margin of {}) and no straight lift out: {}",
        stone_id, scene.state().stones[*offending].id, why);
    return std::nullopt;
  }
  auto result = planner::plan_pick_and_place(
      scene, kinematics_, {stone_id, goal, escape->top, settings_.budget, start_opening_m}, grasp,
      settings_.motion);
  if (result.status == planner::MotionStatus::kInvalidStart) return std::nullopt;
  if (result.status == planner::MotionStatus::kExact) {
    const double lifted = escape->lifted_m;
    for (auto& seg : result.trajectory.segments) escape->segments.push_back(std::move(seg));
    result.trajectory = chain(std::move(escape->segments));
    spdlog::info("{}: grasp planned after a {:.2f} m lift out of the margin of {}", stone_id,
                 lifted, scene.state().stones[*offending].id);
    std::lock_guard lock(mutex_);
    ++start_escapes_;
  }
  return result;
}

std::size_t PlannerGraspMotionService::start_escapes() const {
  std::lock_guard lock(mutex_);
  return start_escapes_;
}

std::vector<planner::TrajectorySegment> PlannerGraspMotionService::rescan_sweep(
    const planner::PlanningScene& scene, const model::JointVector& from,
    const planner::ArmQuery& released, const std::string& stone_id) {
  // The cabin alone, checked densely; OMPL only when that straight turn is blocked.
  const auto sweep_from = [&](const model::JointVector& q0, std::string& message) {
    model::JointVector to = q0;
    const std::size_t slew = model::index(model::JointId::kCabinSlew);
    const double wrapped = std::remainder(q0[slew], 2.0 * M_PI);
    to[slew] = q0[slew] + ((wrapped >= 0.0 ? 1.0 : -1.0) * settings_.rescan_sweep_rad - wrapped);
    std::vector<planner::TrajectorySegment> turn;
    if (planner::make_segments(scene, {q0, to}, released, "rescan_sweep", settings_.motion, turn,
                               message))
      return turn;
    turn.clear();
    const auto sweep = planner::plan_joint_motion(
        scene, {q0, to, released, settings_.budget, "rescan_sweep"}, settings_.motion);
    if (sweep.status == planner::MotionStatus::kExact) return sweep.segments;
    message += std::string("; ") + planner::to_string(sweep.status) + ": " + sweep.message;
    return std::vector<planner::TrajectorySegment>{};
  };
  std::string message;
  auto turn = sweep_from(from, message);
  if (!turn.empty()) return turn;
  if (settings_.escape_lift_m <= 0.0) {
    spdlog::warn("{}: no rescan sweep after the retreat ({})", stone_id, message);
    return turn;
  }
  // Open jaws still straddling the stone just set down (a short retreat, a tilted approach)
  // swing into it when the cabin turns, and the next grasp starts within its margin (40-stone
  // run: every grasp after such a retreat was refused). Straight up first, as far as
  // escape_lift_m, then the sweep from there.
  std::string why;
  auto lift = lift_straight_up(scene, from, released, "retreat_lift", 0.3, why);
  if (!lift) {
    spdlog::warn("{}: no rescan sweep after the retreat ({}), and no lift up ({})", stone_id,
                 message, why);
    return {};
  }
  std::string after;
  turn = sweep_from(lift->top, after);
  spdlog::info("{}: the rescan sweep was blocked ({}); the jaws lifted {:.2f} m first{}", stone_id,
               message, lift->lifted_m,
               turn.empty() ? ", the sweep still blocked (" + after + ")" : "");
  ++retreat_lifts_;  // atomic: plan_motion holds mutex_ while it calls this
  for (auto& s : turn) lift->segments.push_back(std::move(s));
  return std::move(lift->segments);
}

std::optional<PlannerGraspMotionService::StraightLift> PlannerGraspMotionService::lift_straight_up(
    const planner::PlanningScene& scene, const model::JointVector& from,
    const planner::ArmQuery& context, const std::string& name, double min_fraction,
    std::string& why) const {
  const model::Transform at = site_T_base_ * kinematics_.forward(from);
  model::Transform up = at;
  up.translation().z() += settings_.escape_lift_m;
  const auto line = ik_line(scene, kinematics_, site_T_base_.inverse(Eigen::Isometry), context,
                            from, at, up, min_fraction, why);
  StraightLift lift;
  if (line.size() < 2 ||
      !line_segments(scene, line, context, name, settings_.motion, lift.segments, why))
    return std::nullopt;
  lift.top = line.back();
  lift.lifted_m =
      (site_T_base_ * kinematics_.forward(lift.top)).translation().z() - at.translation().z();
  return lift;
}

void PlannerGraspMotionService::add_set_down_overtravel(
    const model::Transform& base_T_site, const planner::ArmQuery& carry,
    const model::JointVector& at_release, const model::Transform& release,
    std::vector<planner::TrajectorySegment>& segments) const {
  if (settings_.set_down_overtravel_m <= 0.0) return;
  // The arm alone (no held stone, no margin) against the terrain: the held stone meeting its
  // support, or the jaws a neighbour, is the contact the guard ends it at.
  const auto ground = make_scene(std::nullopt, /*with_stones=*/false);
  planner::ArmQuery arm = carry;
  arm.carried.reset();
  arm.as_points.reset();
  arm.site_T_as_points.reset();
  arm.margin = 0.0;
  model::Transform deeper = release;
  deeper.translation().z() -= settings_.set_down_overtravel_m;
  std::string why;
  const auto line =
      ik_line(*ground, kinematics_, base_T_site, arm, at_release, release, deeper, 0.2, why);
  std::vector<planner::TrajectorySegment> below;
  if (line.size() < 2 ||
      !line_segments(*ground, line, arm, "set_down_overtravel", settings_.motion, below, why)) {
    spdlog::debug("set-down: no overtravel below the release pose ({})", why);
    return;
  }
  // Valid in the carry's context for everything that reads it (the held stone in the jaws).
  for (auto& seg : below) {
    seg.context = carry;
    segments.push_back(std::move(seg));
  }
}

std::optional<PlannerGraspMotionService::StraightLift> PlannerGraspMotionService::raise_boom(
    const planner::PlanningScene& scene, const model::JointVector& from,
    const planner::ArmQuery& context, const std::string& name, double max_rad,
    std::string& why) const {
  const std::size_t boom = model::index(model::JointId::kBoom);
  const model::JointLimit& limit = machine_.joint_limit(model::JointId::kBoom);
  const auto height = [&](const model::JointVector& q) {
    return (site_T_base_ * kinematics_.forward(q)).translation().z();
  };
  const double z0 = height(from);
  // Larger raises first: the turn after it wants the grapple clear of the stones around.
  for (double rad = max_rad; rad > 0.049; rad -= 0.1)
    for (double sign : {1.0, -1.0}) {
      model::JointVector top = from;
      top[boom] = std::clamp(from[boom] + sign * rad, limit.lower, limit.upper);
      if (height(top) < z0 + 0.05) continue;  // that way lowers the grapple, or the limit is near
      StraightLift lift;
      std::string failed;
      if (!planner::make_segments(scene, {from, top}, context, name, settings_.motion,
                                  lift.segments, failed)) {
        why = fmt::format("boom up {:.2f} rad: {}", std::abs(top[boom] - from[boom]), failed);
        continue;
      }
      lift.top = top;
      lift.lifted_m = height(top) - z0;
      return lift;
    }
  if (why.empty()) why = "the boom cannot raise the grapple from here (limit)";
  return std::nullopt;
}

std::size_t PlannerGraspMotionService::retreat_lifts() const {
  return retreat_lifts_;
}

std::optional<std::vector<planner::TrajectorySegment>> PlannerGraspMotionService::to_scan_station(
    const planner::PlanningScene& scene, const model::JointVector& from,
    const planner::ArmQuery& carry, std::string& why) const {
  // The grapple reach_m ahead of the slew axis at height_m, rotator vertical, its yaw kept: the
  // held stone hangs in the horizontal lidar_left's fan, about 3.5 m in front of it.
  const double slew = from[model::index(model::JointId::kCabinSlew)];
  const model::Vector3 ahead(std::cos(slew), std::sin(slew), 0.0);
  const model::Transform now = kinematics_.forward(from);
  model::Vector3 x = now.linear().col(0);
  x.z() = 0.0;
  x = x.norm() > 1e-6 ? x.normalized() : ahead;
  const model::Vector3 z(0.0, 0.0, -1.0);
  const model::Vector3 y = z.cross(x);
  model::Transform goal = model::Transform::Identity();
  goal.linear().col(0) = y.cross(z);
  goal.linear().col(1) = y;
  goal.linear().col(2) = z;
  // The station, else the alternatives in turn (a big stone at the station may reach into the
  // arm; all keep the stone in lidar_left's +-15 deg fan).
  std::vector<std::pair<double, double>> stations{
      {settings_.scan_reach_m, settings_.scan_height_m}};
  for (const auto& alternative : settings_.scan_alternatives_m) stations.push_back(alternative);
  why.clear();
  for (const auto& [reach, height] : stations) {
    goal.translation() = reach * ahead + model::Vector3(0, 0, height);
    const auto q = kinematics_.solve(goal, from);
    std::string failed;
    if (!q) {
      failed = "out of reach";
    } else {
      const auto r = planner::plan_joint_motion(
          scene, {from, *q, carry, settings_.budget, "to_scan_station"}, settings_.motion);
      if (r.status == planner::MotionStatus::kExact) {
        if (!why.empty())
          spdlog::info("scan station at {:.2f} m reach, {:.2f} m high ({})", reach, height, why);
        return r.segments;
      }
      failed = std::string(planner::to_string(r.status)) + ": " + r.message;
    }
    why += fmt::format("{}station {:.2f} m / {:.2f} m: {}", why.empty() ? "" : "; ", reach, height,
                       failed);
  }
  why = "to the scan station: " + why;
  return std::nullopt;
}

tasks::MotionPlan PlannerGraspMotionService::scan_sweep(const tasks::MotionRequest& request) const {
  tasks::MotionPlan out;
  out.status = tasks::ServiceStatus::kUnreachable;
  const auto index = truth_.index_of(request.stone_id);
  if (!index) {
    out.status = tasks::ServiceStatus::kFailed;
    out.detail = "unknown stone " + request.stone_id;
    return out;
  }
  if (settings_.stone_sweep_rad <= 0.0) {
    out.status = tasks::ServiceStatus::kOk;  // no sweep wanted: an empty trajectory
    out.detail = "no scan sweep (stone_sweep_rad 0)";
    return out;
  }
  // Where the stone lay when the flip was asked for (the operator turns it where it lies); a
  // digitized stone: where it was set back down.
  const auto request_pose = truth_.flip_request(*index);
  bool put_back = false;
  {
    std::lock_guard lock(mutex_);
    put_back = put_back_.count(request.stone_id) > 0;
  }
  const auto set_down = put_back ? truth_.target(request.stone_id) : std::nullopt;
  const model::Vector3 centre =
      set_down ? model::Vector3(set_down->translation())
      : request_pose
          ? model::Vector3(request_pose->site_T_stone.translation())
          : model::Vector3(truth_.believed_pose(*index, truth_.snapshot()).translation());
  const auto& mounts = machine_.sensor_mounts();
  const auto mount = std::find_if(mounts.begin(), mounts.end(),
                                  [](const auto& m) { return m.name == "lidar_right"; });
  if (mount == mounts.end()) {
    out.detail = "no lidar_right mount";
    return out;
  }
  // The slew nearest to the current one at which the centre lies in the fan's plane (the
  // sensor's x-y plane: elevation 0), searched every 0.25 deg over one turn each way.
  const std::size_t slew = model::index(model::JointId::kCabinSlew);
  const double s0 = request.start[slew];
  const model::Transform base_T_site = site_T_base_.inverse(Eigen::Isometry);
  const model::Vector3 c_base = base_T_site * centre;
  const auto elevation = [&](double s) {
    const model::Vector3 p = machine_.base_T_sensor(*mount, s).inverse(Eigen::Isometry) * c_base;
    return std::atan2(p.z(), std::hypot(p.x(), p.y()));
  };
  std::optional<double> target;
  const double step = 0.25 * M_PI / 180.0;
  for (int k = 0; k * step <= M_PI && !target; ++k)
    for (double s : {s0 + k * step, s0 - k * step}) {
      const double e0 = elevation(s), e1 = elevation(s + step);
      if ((e0 <= 0.0 && e1 >= 0.0) || (e0 >= 0.0 && e1 <= 0.0)) {
        target = s + step * std::abs(e0) / std::max(1e-12, std::abs(e0) + std::abs(e1));
        break;
      }
    }
  if (!target) {
    out.detail = "no slew puts the stone in lidar_right's fan";
    return out;
  }
  // Through the target and stone_sweep_rad beyond it, from wherever the cabin is.
  model::JointVector to = request.start;
  to[slew] = *target + (s0 <= *target ? 1.0 : -1.0) * settings_.stone_sweep_rad;
  planner::ArmQuery context;
  context.q = request.start;
  context.opening = request.start_opening_m.value_or(settings_.stone_sweep_opening_m);
  const auto scene = make_scene(settings_.transfer_contact_tolerance_m);
  std::string message;
  std::vector<planner::TrajectorySegment> turn;
  if (!planner::make_segments(*scene, {request.start, to}, context, "scan_sweep", settings_.motion,
                              turn, message)) {
    turn.clear();
    const auto r = planner::plan_joint_motion(
        *scene, {request.start, to, context, settings_.budget, "scan_sweep"}, settings_.motion);
    if (r.status == planner::MotionStatus::kExact) {
      turn = r.segments;
    } else {
      // The open jaws (as they measure, often wider than at the pick) swing into a stone beside
      // them: straight up first, as the rescan sweep does, then the turn from there (the fan is
      // the cabin's; the arm's height does not move it). A 40-stone run lost two turned stones
      // that were scanned from where the machine stood instead.
      std::string why;
      auto up = settings_.escape_lift_m > 0.0
                    ? lift_straight_up(*scene, request.start, context, "scan_sweep", 0.3, why)
                    : std::nullopt;
      // No straight lift (a 40-stone run's two blocked sweeps both had no continuous IK 3 cm
      // up): the boom up in joint space; the grapple tilts a little, which a scan does not mind.
      if (!up && settings_.escape_lift_m > 0.0) {
        std::string boom_why;
        up = raise_boom(*scene, request.start, context, "scan_sweep", 0.3, boom_why);
        why += "; " + boom_why;
      }
      std::vector<planner::TrajectorySegment> high;
      if (up) {
        model::JointVector high_to = up->top;
        high_to[slew] = to[slew];
        planner::ArmQuery raised = context;
        raised.q = up->top;
        if (planner::make_segments(*scene, {up->top, high_to}, raised, "scan_sweep",
                                   settings_.motion, high, why)) {
          turn = std::move(up->segments);
          for (auto& seg : high) turn.push_back(std::move(seg));
          spdlog::info("{}: scan sweep after a {:.2f} m lift ({})", request.stone_id, up->lifted_m,
                       message);
        }
      }
      if (turn.empty()) {
        out.detail = fmt::format("no cabin turn to {:.2f} rad ({}; {}: {}; lifted first: {})",
                                 to[slew], message, planner::to_string(r.status), r.message,
                                 why.empty() ? "no lift" : why);
        return out;
      }
    }
  }
  const planner::Trajectory plan = chain(std::move(turn));
  std::set<std::string> names;
  for (const auto& seg : plan.segments) names.insert(seg.name);
  out.trajectory = extract(plan, names);
  if (out.trajectory.points.size() < 2) {
    out.detail = "empty scan sweep";
    return out;
  }
  out.trajectory.contact_free_until_s = out.trajectory.duration_s();  // the empty grapple's turn
  spdlog::info("{}: scan sweep, cabin {:.2f} -> {:.2f} rad (the fan passes the stone at {:.2f})",
               request.stone_id, s0, to[slew], *target);
  out.status = tasks::ServiceStatus::kOk;
  return out;
}

tasks::MotionPlan PlannerGraspMotionService::survey_sweep(
    const tasks::MotionRequest& request) const {
  tasks::MotionPlan out;
  out.status = tasks::ServiceStatus::kUnreachable;
  if (settings_.survey_sweep_rad <= 0.0) {
    out.status = tasks::ServiceStatus::kOk;  // no sweep wanted: an empty trajectory
    out.detail = "no survey sweep (survey_sweep_rad 0)";
    return out;
  }
  // The controller knows of no stone yet, so the arm first rises to where it clears any stone
  // lying around the machine (the grapple survey_reach_m ahead of the slew axis and
  // survey_height_m above the base, rotator vertical; the parked grapple hangs about 0.9 m high,
  // and a turn from there sweeps through the stones), then the cabin alone turns, one way round
  // (the slew is continuous). Both are checked against the terrain only.
  const std::size_t slew = model::index(model::JointId::kCabinSlew);
  const double s0 = request.start[slew];
  const model::Vector3 ahead(std::cos(s0), std::sin(s0), 0.0);
  model::Transform goal = model::Transform::Identity();
  const model::Vector3 z(0.0, 0.0, -1.0);
  const model::Vector3 y = z.cross(ahead);
  goal.linear().col(0) = y.cross(z);
  goal.linear().col(1) = y;
  goal.linear().col(2) = z;
  goal.translation() =
      settings_.survey_reach_m * ahead + model::Vector3(0, 0, settings_.survey_height_m);
  const auto raised = kinematics_.solve(goal, request.start);
  if (!raised) {
    out.detail = "the survey pose is out of reach";
    return out;
  }
  model::JointVector to = *raised;
  to[slew] += settings_.survey_sweep_rad;
  planner::ArmQuery context;
  context.q = request.start;
  context.opening = request.start_opening_m.value_or(settings_.stone_sweep_opening_m);
  const auto scene = make_scene(settings_.transfer_contact_tolerance_m, /*with_stones=*/false);
  std::string message;
  std::vector<planner::TrajectorySegment> rise, turn;
  // The open jaws on a stone (a safe stop on a pick-up descent that met it high): back up the
  // way the descent came until they clear the stones, then rise from there. Checked against the
  // terrain only, as the rest of the survey; a 40-stone run's survey rose straight from there,
  // dragged the stone 0.11 m and was stopped 44 times.
  model::JointVector from = request.start;
  if (!request.back_out.empty()) {
    planner::ArmQuery clear = context;
    clear.margin = std::max(context.margin, 0.05);
    const auto way = way_back_until_clear(*make_scene(std::nullopt), clear, from, request.back_out,
                                          &kinematics_, settings_.contact_back_out_min_m);
    std::vector<planner::TrajectorySegment> back;
    std::string why;
    if (way && way->size() > 1 &&
        planner::make_segments(*scene, *way, context, "back_out", settings_.motion, back, why)) {
      spdlog::info(
          "survey sweep: the open jaws touch a stone here; backing out {} points along "
          "the way the arm came first",
          way->size() - 1);
      rise = std::move(back);
      from = way->back();
      context.q = from;
    } else if (!way || way->size() > 1) {
      spdlog::warn("survey sweep: the jaws touch a stone here and the way back {}",
                   way ? "cannot be timed (" + why + ")" : "does not clear it");
    }
  }
  std::vector<planner::TrajectorySegment> up;
  if (planner::make_segments(*scene, {from, *raised}, context, "survey_rise", settings_.motion, up,
                             message)) {
    for (auto& seg : up) rise.push_back(std::move(seg));
  } else {
    const auto r = planner::plan_joint_motion(
        *scene, {from, *raised, context, settings_.budget, "survey_rise"}, settings_.motion);
    if (r.status != planner::MotionStatus::kExact) {
      out.detail = fmt::format("no motion to the survey pose ({}; {}: {})", message,
                               planner::to_string(r.status), r.message);
      return out;
    }
    for (const auto& seg : r.segments) rise.push_back(seg);
  }
  context.q = *raised;
  if (!planner::make_segments(*scene, {*raised, to}, context, "survey_sweep", settings_.motion,
                              turn, message)) {
    out.detail = fmt::format("no cabin turn to {:.2f} rad ({})", to[slew], message);
    return out;
  }
  rise.insert(rise.end(), turn.begin(), turn.end());
  const planner::Trajectory plan = chain(std::move(rise));
  out.trajectory = extract(plan, {"back_out", "survey_rise", "survey_sweep"});
  if (out.trajectory.points.size() < 2) {
    out.detail = "empty survey sweep";
    return out;
  }
  out.trajectory.contact_free_until_s = out.trajectory.duration_s();  // nothing in the jaws
  spdlog::info("survey sweep: the arm rises, then the cabin turns {:.2f} -> {:.2f} rad; {:.1f} s",
               s0, to[slew], out.trajectory.duration_s());
  out.status = tasks::ServiceStatus::kOk;
  return out;
}

tasks::MotionPlan PlannerGraspMotionService::spin_scan(const tasks::MotionRequest& request) const {
  // Paper 3.2: "the end effector is spun with a continuous velocity in front of the LiDAR
  // sensors while holding the stone". From the scan station the lift ended at: a full turn of the
  // rotator at each roll of spin_rolls_rad (alternating directions, quarter turns as waypoints
  // so that no interpolation takes the short way round), the rolls changed in between, then
  // back to the station's roll. Every piece is checked densely with the stone in the jaws where
  // the planner put it (make_segments); the streamed timing is this function's own: the rotator
  // at spin_rate_rad_s, the roll at tilt_rate_rad_s.
  tasks::MotionPlan out;
  const auto index = truth_.index_of(request.stone_id);
  if (!index) {
    out.status = tasks::ServiceStatus::kFailed;
    out.detail = "unknown stone " + request.stone_id;
    return out;
  }
  planner::ArmQuery carry;
  {
    std::lock_guard lock(mutex_);
    const auto it = plans_.find(request.stone_id);
    const auto* lift = it == plans_.end() ? nullptr : find_segment(it->second.trajectory, "lift");
    if (!lift) {
      out.status = tasks::ServiceStatus::kUnreachable;
      out.detail = "no pick-up plan for " + request.stone_id;
      return out;
    }
    carry = lift->context;
  }
  if (const auto measured = truth_.measured_grasp(request.stone_id))
    carry.grapple_T_carried = *measured;
  const auto scene = make_scene(settings_.transfer_contact_tolerance_m);
  const std::size_t yaw = model::index(model::JointId::kGrappleYaw);
  const std::size_t roll = model::index(model::JointId::kGrappleRoll);
  const double roll0 = request.start[roll];
  // Pieces: a roll change or a full turn, each with a trapezoidal speed profile (ramp_s up and
  // down: the rotator's hydraulics lag a step in speed, and the runtime's tracking check with it).
  struct Piece {
    model::JointVector from, to;
    double seconds;
    double ramp_s;
  };
  std::vector<Piece> pieces;
  model::JointVector q = request.start;
  const auto add = [&](const model::JointVector& to, double distance, double rate, double ramp) {
    ramp = std::min(ramp, distance / rate);  // at least twice the ramp in all
    pieces.push_back({q, to, distance / rate + ramp, ramp});
    q = to;
  };
  double direction = 1.0;
  for (const double r : settings_.spin_rolls_rad) {
    if (std::abs(q[roll] - r) > 1e-6) {
      model::JointVector to = q;
      to[roll] = r;
      add(to, std::abs(q[roll] - r), settings_.tilt_rate_rad_s, 0.5);
    }
    model::JointVector to = q;
    to[yaw] += direction * 2.0 * M_PI;
    add(to, 2.0 * M_PI, settings_.spin_rate_rad_s, 1.0);
    direction = -direction;
  }
  if (std::abs(q[roll] - roll0) > 1e-6) {
    model::JointVector to = q;
    to[roll] = roll0;
    add(to, std::abs(q[roll] - roll0), settings_.tilt_rate_rad_s, 0.5);
  }
  const model::JointLimits& limits = machine_.joint_limits();
  for (const auto& p : pieces)
    for (std::size_t j = 0; j < model::kJointCount; ++j)
      if (!limits[j].within(p.to[j])) {
        out.status = tasks::ServiceStatus::kUnreachable;
        out.detail = fmt::format("spin scan: joint {} at {:.3f} is outside its limits", j, p.to[j]);
        return out;
      }
  // Checked in quarter turns (no interpolation may take the short way round).
  for (std::size_t k = 0; k < pieces.size(); ++k) {
    const Piece& p = pieces[k];
    const int parts = std::abs(p.to[yaw] - p.from[yaw]) > 1e-6 ? 4 : 1;
    std::vector<model::JointVector> waypoints;
    for (int i = 0; i <= parts; ++i) {
      model::JointVector w;
      for (std::size_t j = 0; j < model::kJointCount; ++j)
        w[j] = p.from[j] + (p.to[j] - p.from[j]) * i / parts;
      waypoints.push_back(w);
    }
    for (std::size_t i = 1; i < waypoints.size(); ++i) {
      std::vector<planner::TrajectorySegment> checked;
      std::string message;
      if (!planner::make_segments(*scene, {waypoints[i - 1], waypoints[i]}, carry, "spin_scan",
                                  settings_.motion, checked, message)) {
        out.status = tasks::ServiceStatus::kUnreachable;
        out.detail =
            fmt::format("spin scan: piece {} of {} is blocked ({})", k + 1, pieces.size(), message);
        return out;
      }
    }
  }
  // Sampled every sample_dt_s.
  double t = 0.0;
  out.trajectory.points.push_back({0.0, request.start});
  for (const Piece& p : pieces) {
    const int n = std::max(1, static_cast<int>(std::ceil(p.seconds / settings_.sample_dt_s)));
    const double cruise = p.seconds - p.ramp_s;  // distance = top speed x cruise
    for (int i = 1; i <= n; ++i) {
      const double u = p.seconds * i / n;
      double travelled;  // in units of top speed x seconds
      if (u < p.ramp_s)
        travelled = 0.5 * u * u / p.ramp_s;
      else if (u <= p.seconds - p.ramp_s)
        travelled = 0.5 * p.ramp_s + (u - p.ramp_s);
      else
        travelled = cruise - 0.5 * (p.seconds - u) * (p.seconds - u) / p.ramp_s;
      const double f = std::clamp(travelled / cruise, 0.0, 1.0);
      model::JointVector w;
      for (std::size_t j = 0; j < model::kJointCount; ++j)
        w[j] = p.from[j] + f * (p.to[j] - p.from[j]);
      out.trajectory.points.push_back({t + u, w});
    }
    t += p.seconds;
  }
  out.status = tasks::ServiceStatus::kOk;
  out.detail = fmt::format("spin scan: {} turns, {:.1f} s", settings_.spin_rolls_rad.size(), t);
  spdlog::info("{}: {}", request.stone_id, out.detail);
  return out;
}

std::vector<planner::TrajectorySegment> PlannerGraspMotionService::back_out(
    const planner::PlanningScene& transfer, const planner::Trajectory& cached,
    tasks::MotionRequest& request) {
  // A contact stopped the arm here with the stone held (the carry met a stone that the model
  // has elsewhere): the held stone may still touch it, and a motion planned from here with the
  // contact allowance drags it along (12-stone run: a wall stone pushed 7.6 cm by the held stone
  // on the way to the scan station after the reset). Back along the way the arm came first, to
  // the first point where the held stone clears everything by 5 cm, checked against the terrain
  // only on the way (the path was free until the contact); the rest is planned from there.
  std::vector<planner::TrajectorySegment> segments;
  const auto* lift = find_segment(cached, "lift");
  if (request.back_out.empty() || !lift || !lift->context.carried) return segments;
  planner::ArmQuery held = lift->context;
  if (const auto measured = truth_.measured_grasp(request.stone_id))
    held.grapple_T_carried = *measured;
  planner::ArmQuery clear = held;
  clear.margin = std::max(held.margin, 0.05);
  const auto way = way_back_until_clear(transfer, clear, request.start, request.back_out);
  if (way && way->size() == 1) return segments;  // clear where it stands
  std::string message;
  // The terrain-only scene has no stones to carry: the arm alone is checked on the way.
  const auto terrain_only = make_scene(std::nullopt, false);
  planner::ArmQuery arm = held;
  arm.carried.reset();
  arm.as_points.reset();
  if (way && planner::make_segments(*terrain_only, *way, arm, "back_out", settings_.motion,
                                    segments, message)) {
    spdlog::info(
        "{}: the held stone touches something here; backing out {} points along the way "
        "the arm came first",
        request.stone_id, way->size() - 1);
    request.start = way->back();
    ++back_outs_;
    return segments;
  }
  spdlog::warn("{}: the held stone touches something here and the way back {}", request.stone_id,
               way ? "cannot be timed (" + message + ")" : "does not clear it");
  return {};
}

tasks::MotionPlan PlannerGraspMotionService::plan_motion(const tasks::MotionRequest& asked,
                                                         const tasks::CancellationToken& cancel) {
  tasks::MotionPlan out;
  if (cancel.cancelled()) {
    out.status = tasks::ServiceStatus::kCancelled;
    return out;
  }
  if (asked.goal == tasks::MotionGoal::kScanSweep) return scan_sweep(asked);
  if (asked.goal == tasks::MotionGoal::kSurveySweep) return survey_sweep(asked);
  if (asked.goal == tasks::MotionGoal::kSpinScan) return spin_scan(asked);
  tasks::MotionRequest request = asked;  // its start moves to the end of a back-out
  std::lock_guard lock(mutex_);
  const auto it = plans_.find(request.stone_id);
  if (it == plans_.end()) {
    out.status = tasks::ServiceStatus::kUnreachable;
    out.detail = "no pick-and-place plan for " + request.stone_id;
    return out;
  }
  Cached& cached = it->second;
  const planner::Trajectory& t = cached.trajectory;
  // A set-aside goes back to where the stone was picked up, as a put-back (release raised clear
  // of what it would cut, no rescan sweep after). A place whose goal is not the target the grasp
  // was planned for was re-planned (the held stone's place failed): the set-down goes there
  // (until 2026-12 it went to the old target, which had just failed, and met the same obstacle).
  // The runtime always gives a place its placement; an identity goal is no placement.
  const auto differs = [](const model::Transform& a, const model::Transform& b) {
    return (a.translation() - b.translation()).norm() > 1e-6 || rotation_deg(a, b) > 1e-4;
  };
  // A put-back's target is left alone: it is only re-expressed in the frame of the stone's
  // reconstruction once that is made (the same spot, whatever the frames say).
  const bool wall_place = request.goal == tasks::MotionGoal::kPlace &&
                          !put_back_.count(request.stone_id) &&
                          !request.site_T_stone_goal.isApprox(model::Transform::Identity());
  if (request.goal == tasks::MotionGoal::kSetAside) {
    put_back_.insert(request.stone_id);
    truth_.set_target(request.stone_id, cached.site_T_stone_picked);
  } else if (wall_place) {
    const auto last = truth_.target(request.stone_id);
    if (!last || differs(*last, request.site_T_stone_goal)) {
      spdlog::info(
          "{}: set-down to a new target, {:.2f} m from its last one and {:.2f} m from the "
          "one it was picked for",
          request.stone_id,
          last ? (last->translation() - request.site_T_stone_goal.translation()).norm() : 0.0,
          (cached.site_T_stone_goal.translation() - request.site_T_stone_goal.translation())
              .norm());
      truth_.set_target(request.stone_id, request.site_T_stone_goal);
    }
  }
  // Not the goal the cached pick-and-place was planned for: none of its approach is of use.
  const bool new_goal =
      request.goal == tasks::MotionGoal::kSetAside ||
      (wall_place && differs(request.site_T_stone_goal, cached.site_T_stone_goal));
  const auto fail = [&](tasks::ServiceStatus status, std::string why) {
    out = {};
    out.status = status;
    out.detail = std::move(why);
    return out;
  };
  const auto scene = make_scene();
  // Transfers (to the scan station, the carry to the hover pose, a rejoin) in a scene where the
  // held stone may not touch anything: the planner's 3 cm contact allowance is for setting a
  // stone down on (and lifting it off) its support; a kinematically held stone carried 3 cm into
  // a wall stone shoves it along (a wall stone pushed 8.7 cm during a carry into the hover pose).
  const auto transfer = make_scene(settings_.transfer_contact_tolerance_m);
  // Where the transfer's clearance cannot be kept (its goal near a wall stone), one that at
  // least touches nothing comes before the contact allowance.
  // Built the first time it is needed (most motions keep their clearance).
  std::unique_ptr<planner::PlanningScene> touch_free_scene;
  const auto touch_free = [&]() -> const planner::PlanningScene* {
    if (settings_.transfer_contact_tolerance_m >= 0.0) return nullptr;
    if (!touch_free_scene) touch_free_scene = make_scene(0.0);
    return touch_free_scene.get();
  };
  // A joint motion in the transfer scene, else in the touch-free one, else (logged) in the
  // planner's scene.
  const auto transfer_motion = [&](const model::JointVector& from, const model::JointVector& to,
                                   const planner::ArmQuery& context, const std::string& name) {
    auto r = planner::plan_joint_motion(*transfer, {from, to, context, settings_.budget, name},
                                        settings_.motion);
    if (r.status != planner::MotionStatus::kExact && context.carried && touch_free()) {
      r = planner::plan_joint_motion(*touch_free(), {from, to, context, settings_.budget, name},
                                     settings_.motion);
      if (r.status == planner::MotionStatus::kExact)
        spdlog::info("{}: {} planned without contact but without the {:.0f} cm clearance",
                     request.stone_id, name, -settings_.transfer_contact_tolerance_m * 100.0);
    }
    if (r.status == planner::MotionStatus::kExact || !context.carried) return r;
    spdlog::warn("{}: no {} without contact ({}: {}); planned with the {:.0f} cm contact allowance",
                 request.stone_id, name, planner::to_string(r.status), r.message,
                 scene->settings().carried_contact_tolerance_m * 100.0);
    ++contact_transfers_;
    return planner::plan_joint_motion(*scene, {from, to, context, settings_.budget, name},
                                      settings_.motion);
  };
  std::vector<planner::TrajectorySegment> backed_out = back_out(*transfer, t, request);
  const model::Transform base_T_site = site_T_base_.inverse(Eigen::Isometry);
  std::vector<planner::TrajectorySegment> segs;
  const auto take = [&](const char* name) {
    if (const auto* s = find_segment(t, name)) segs.push_back(*s);
  };

  if (request.goal == tasks::MotionGoal::kLift && request.grasp_closed_at &&
      find_segment(t, "lift") &&
      max_joint_difference(*request.grasp_closed_at, request.start) <= settings_.start_tolerance) {
    // A contact stopped the grasp's descent and the jaws closed short of the pick pose: the
    // stone (where it lay when the pick was planned) sits deeper in them than planned. The plan's
    // held-stone contexts and the grasp the set-down and the in-grapple ICP start from move with
    // the grapple, and the lift rises from here (the planned one starts at the pick pose, below).
    const model::Transform site_T_grapple =
        site_T_base_ * kinematics_.forward(*request.grasp_closed_at);
    const model::Transform grapple_T_stone =
        site_T_grapple.inverse(Eigen::Isometry) * cached.site_T_stone_picked;
    const auto target = truth_.target(request.stone_id);
    planner::ArmQuery carry = find_segment(t, "lift")->context;
    // The grasp as the pick-and-place planned it (kept from the first time: a retry after a safe
    // stop finds the plan's contexts moved already).
    if (!cached.grasp_as_planned) cached.grasp_as_planned = carry.grapple_T_carried;
    planner::ArmQuery as_planned = carry;
    as_planned.grapple_T_carried = *cached.grasp_as_planned;
    carry.grapple_T_carried = grapple_T_stone;
    // Off the ground in the planner's scene (its contact allowance lets the stone leave its
    // support), as the planned lift is. A model that reaches into the ground under the moved
    // grasp (a survey hull extruded to it) is lifted with the planned grasp instead: the lift
    // is straight up from here either way.
    std::string why;
    auto up = lift_straight_up(*scene, request.start, carry, "lift", 0.3, why);
    if (up && target) {
      spdlog::info(
          "{}: the jaws closed {:.3f} m / {:.1f} deg from the planned grasp; the grasp "
          "moves with them",
          request.stone_id,
          (grapple_T_stone.translation() - cached.grasp_as_planned->translation()).norm(),
          rotation_deg(grapple_T_stone, *cached.grasp_as_planned));
      truth_.set_plan(request.stone_id, grapple_T_stone, *target);
      for (auto& seg : cached.trajectory.segments)
        if (seg.context.carried) seg.context.grapple_T_carried = grapple_T_stone;
    } else {
      std::string planned_why;
      up = lift_straight_up(*scene, request.start, as_planned, "lift", 0.3, planned_why);
      if (!up)
        return fail(tasks::ServiceStatus::kUnreachable,
                    "no lift from where the jaws closed: " + why +
                        "; with the planned grasp: " + planned_why);
      spdlog::warn(
          "{}: no lift with the grasp moved to where the jaws closed ({}); lifted with the "
          "planned one",
          request.stone_id, why);
      carry = as_planned;
    }
    if (const auto measured = truth_.measured_grasp(request.stone_id))
      carry.grapple_T_carried = *measured;
    segs = std::move(up->segments);
    if (settings_.scan_station) {
      auto to_scan = to_scan_station(*transfer, up->top, carry, why);
      if (!to_scan && touch_free()) to_scan = to_scan_station(*touch_free(), up->top, carry, why);
      if (!to_scan) {
        spdlog::warn("{}: {}; with the contact allowance", request.stone_id, why);
        ++contact_transfers_;
        to_scan = to_scan_station(*scene, up->top, carry, why);
      }
      if (to_scan)
        for (auto& seg : *to_scan) segs.push_back(std::move(seg));
      else
        spdlog::warn("{}: {}; the in-grapple scan is taken where the lift ends", request.stone_id,
                     why);
    }
  } else if (request.goal == tasks::MotionGoal::kLift) {
    const auto* lift = find_segment(t, "lift");
    if (lift && settings_.scan_station &&
        max_joint_difference(segment_start(t, *lift), request.start) > settings_.start_tolerance) {
      // Not where the grasp left the arm (a reset after a safe stop with the stone held): straight
      // to the scan station from here, the stone where it was last measured in the jaws (not back
      // to the pick pose along the cached lift, which the stone left long ago).
      planner::ArmQuery carry = lift->context;
      if (const auto measured = truth_.measured_grasp(request.stone_id))
        carry.grapple_T_carried = *measured;
      std::string why;
      auto to_scan = to_scan_station(*transfer, request.start, carry, why);
      if (!to_scan && touch_free())
        to_scan = to_scan_station(*touch_free(), request.start, carry, why);
      if (!to_scan) {
        spdlog::warn("{}: {}; with the contact allowance", request.stone_id, why);
        ++contact_transfers_;
        to_scan = to_scan_station(*scene, request.start, carry, why);
      }
      if (!to_scan) return fail(tasks::ServiceStatus::kUnreachable, why);
      segs = std::move(*to_scan);
    } else {
      take("lift");
    }
    if (settings_.scan_station && !segs.empty() && segs.front().name == "lift") {
      std::string why;
      auto to_scan =
          to_scan_station(*transfer, segment_end(t, segs.front()), segs.front().context, why);
      if (!to_scan && touch_free())
        to_scan =
            to_scan_station(*touch_free(), segment_end(t, segs.front()), segs.front().context, why);
      if (!to_scan) {
        spdlog::warn("{}: {}; with the contact allowance", request.stone_id, why);
        ++contact_transfers_;
        to_scan = to_scan_station(*scene, segment_end(t, segs.front()), segs.front().context, why);
      }
      if (to_scan) {
        for (auto& s : *to_scan) segs.push_back(std::move(s));
      } else {
        spdlog::warn("{}: {}; the in-grapple scan is taken where the lift ends", request.stone_id,
                     why);
      }
    }
  } else if (request.goal == tasks::MotionGoal::kPlace ||
             request.goal == tasks::MotionGoal::kSetAside) {
    const auto* set_down = find_segment(t, "set_down");
    const auto* approach = find_segment(t, "approach");
    const auto* retreat = find_segment(t, "retreat");
    if (!set_down || !approach || !retreat)
      return fail(tasks::ServiceStatus::kFailed, "the plan has no set-down");
    cached.retreat.reset();
    // The stone sits in the jaws where in-grapple ICP found it, not where the grasp planner put
    // it: the set-down is corrected so that the stone (not the grapple) reaches the placement.
    const auto measured = truth_.measured_grasp(request.stone_id);
    const auto planned = truth_.planned_grasp(request.stone_id);
    const auto target = truth_.target(request.stone_id);
    bool corrected = false;
    const bool differs =
        measured && planned && target &&
        ((measured->translation() - planned->translation()).norm() >= settings_.regrasp_m ||
         rotation_deg(*measured, *planned) >= settings_.regrasp_deg);
    // The set-down is always re-planned here, for the stone where it is measured in the jaws (else
    // where the grasp planner put it): a carry without contact to set_down_from_m above the
    // release pose, then straight down. The planner's own approach comes in along the direction
    // of largest clearance, up to 40 deg off the vertical, with its 3 cm contact allowance (a
    // wall stone pushed 4.6 cm by it).
    const std::optional<model::Transform> held = measured ? measured : planned;
    std::string no_set_down = "no grasp or target known";
    if (held && target) {
      planner::ArmQuery carry = set_down->context;
      carry.grapple_T_carried = *held;
      // Let go release_height_m above the placement (a stone forced kinematically into the
      // planner's settled pose shoves what the planner let it settle against).
      if (spdlog::should_log(spdlog::level::debug)) {
        // How deep the stone at its target sits in each stone already there (convex hulls).
        const auto me = scene->stone_index(request.stone_id);
        for (std::size_t k = 0; me && k < scene->state().stones.size(); ++k) {
          if (k == *me || !scene->state().stones[k].in_wall) continue;
          const double d =
              planner::convex_penetration(scene->stone_hull(*me), *target, scene->stone_hull(k),
                                          scene->state().stones[k].site_T_stone);
          if (d > 0.0)
            spdlog::debug("{} at its target: hull {:.3f} m into {}'s", request.stone_id, d,
                          scene->state().stones[k].id);
        }
      }
      model::Transform place = *target * held->inverse(Eigen::Isometry);
      place.translation().z() += settings_.release_height_m;
      // A put-back's release pose where the held stone's hull already cuts the ground or a stone,
      // or where the opened jaws would, is raised in 1 cm steps until both are clear, up to
      // set_down_raise_max_m; the guarded descent ends at the first contact. A put-back is aimed
      // at the pick's grapple pose with the stone where the reconstruction has it in the jaws: a
      // stone that shifted in the jaws after the pick is aimed into the ground (a 904 kg
      // stone's hull 0.13 m deep in a 40-stone run, whose put-back then fell back to the
      // planner's unguarded approach, met the ground, and stopped the controller there), and a
      // hull bridges the hollows the terrain's bumps stood in.
      // Only a put-back: a wall placement's target was validated by the planner with this stone
      // and its neighbours, and a 12-stone run whose wall set-downs were raised met obstacles
      // 0.13-0.21 m above them.
      const bool putting_back = put_back_.count(request.stone_id) > 0;
      // The released stone lies at the goal (the cached retreat's context has it at the goal the
      // grasp was planned for).
      planner::ArmQuery released = retreat->context;
      if (new_goal) released.site_T_as_points = *target;
      // Blocked at its first step by the ground or another stone: raising can clear it. Not
      // by the stone itself (the opened jaws in its points rise with it: a 40-stone run raised
      // one 0.30 m in vain before it took the planner's set-down).
      LineBlock block;
      const auto blocked_at_once = [&block, &request] {
        const auto& r = block.report;
        return block.step == 0 &&
               !(r.obstacle == planner::Obstacle::kStone && r.stone_id == request.stone_id);
      };
      std::string why, message;
      std::vector<model::JointVector> down, back;
      double raised_m = 0.0;
      for (;;) {
        model::Transform hover = place;
        hover.translation().z() += settings_.set_down_from_m;
        model::Transform away = place;
        away.translation() -= settings_.motion.retreat_m * place.linear().col(2);
        back.clear();
        // The IK is seeded at the cached set-down's end when it goes to the same goal, else from
        // where the arm is.
        down = ik_line(*scene, kinematics_, base_T_site, carry,
                       new_goal ? request.start : segment_end(t, *set_down), place, hover, 1.0, why,
                       &block);
        if (down.empty()) {
          message = "set_down: " + why;
        } else {
          back = ik_line(*scene, kinematics_, base_T_site, released, down.front(), place, away, 0.4,
                         why, &block);
          if (back.empty()) message = "retreat: " + why;
        }
        if (!back.empty() || !blocked_at_once() || !putting_back ||
            raised_m + 0.01 > settings_.set_down_raise_max_m + 1e-9)
          break;
        raised_m += 0.01;
        place.translation().z() += 0.01;
      }
      if (!back.empty() && raised_m > 0.0) {
        spdlog::info(
            "{}: release pose raised {:.2f} m (the held stone or the opened jaws cut "
            "something there)",
            request.stone_id, raised_m);
        ++raised_releases_;
        raised_release_max_m_ = std::max(raised_release_max_m_, raised_m);
      }
      std::vector<planner::TrajectorySegment> place_segs;
      if (!back.empty()) {
        std::reverse(down.begin(), down.end());
        const auto to_hover = transfer_motion(request.start, down.front(), carry, "carry");
        if (to_hover.status == planner::MotionStatus::kExact) {
          place_segs = to_hover.segments;
          if (!line_segments(*scene, down, carry, "set_down", settings_.motion, place_segs,
                             message))
            place_segs.clear();
          else
            add_set_down_overtravel(base_T_site, carry, down.back(), place, place_segs);
        } else {
          message = std::string("carry: ") + planner::to_string(to_hover.status) + ": " +
                    to_hover.message;
        }
      }
      std::vector<planner::TrajectorySegment> retreat_segs;
      if (!place_segs.empty() && !line_segments(*scene, back, released, "retreat", settings_.motion,
                                                retreat_segs, message))
        message = "retreat: " + message;
      if (!place_segs.empty() && !retreat_segs.empty()) {
        segs = std::move(place_segs);
        cached.retreat = chain(std::move(retreat_segs));
        corrected = true;
        if (differs) ++corrected_places_;
        if (measured && planned)
          spdlog::info(
              "{}: set-down for the measured grasp ({:.3f} m, {:.1f} deg from the planned one)",
              request.stone_id, (measured->translation() - planned->translation()).norm(),
              rotation_deg(*measured, *planned));
        else
          spdlog::info("{}: set-down for the planned grasp (not measured)", request.stone_id);
      } else {
        // How deep the held stone's hull reaches into the ground at the release pose asked for
        // (what the raise had to clear).
        double depth = 0.0;
        if (const auto me = scene->stone_index(request.stone_id))
          for (const auto& v : scene->stone_hull(*me).vertices) {
            const model::Vector3 p = *target * v;
            depth = std::max(depth, terrain_.height_at(p.x(), p.y()) - p.z());
          }
        no_set_down = message;
        spdlog::warn(
            "{}: no vertical set-down for the grasp as measured ({}; raised up to {:.2f} m; the "
            "held stone's hull {:.3f} m into the ground at its target){}",
            request.stone_id, message, raised_m, depth,
            new_goal ? ""
                     : "; the planner's approach and set-down (re-checked for the measured grasp)");
      }
    }
    if (!corrected && new_goal) {  // the cached approach goes to the old goal
      fail(tasks::ServiceStatus::kUnreachable,
           fmt::format("no set-down to {}: {}",
                       request.goal == tasks::MotionGoal::kSetAside ? "where it was picked up"
                                                                    : "its new placement",
                       no_set_down));
      // Unless the carry to it was what failed (that depends on where the arm starts), the new
      // placement itself is out of reach for the stone as held.
      out.goal_blocked =
          request.goal == tasks::MotionGoal::kPlace && !no_set_down.starts_with("carry:");
      return out;
    }
    if (!corrected) {
      const auto* carry = find_segment(t, "carry");
      if (carry && max_joint_difference(segment_start(t, *carry), request.start) <=
                       settings_.start_tolerance) {
        take("carry");
      } else {
        // Not where the lift left the arm (the scan station, a safe stop): straight to the
        // approach's start in the carry context.
        const auto r =
            transfer_motion(request.start, segment_start(t, *approach), approach->context, "carry");
        if (r.status != planner::MotionStatus::kExact)
          return fail(
              tasks::ServiceStatus::kUnreachable,
              std::string("to the approach: ") + planner::to_string(r.status) + ": " + r.message);
        for (const auto& s : r.segments) segs.push_back(s);
      }
      take("approach");
      take("set_down");
      if (differs) {
        // The planned route was made for the planned grasp: densely re-checked with the stone
        // where in-grapple ICP measured it; blocked: no place motion (the runtime stops; the
        // stone is not shoved into the wall).
        for (auto& seg : segs) {
          if (!seg.context.carried) continue;
          seg.context.grapple_T_carried = *measured;
          std::string what;
          // The carry must touch nothing (its clearance is a planning goal, not a limit).
          const planner::PlanningScene& check =
              seg.name == "carry" ? (touch_free() ? *touch_free() : *transfer) : *scene;
          if (const auto bad = planner::first_invalid_time(
                  check, seg, settings_.motion.verify_step_m, seg.context.margin, &what)) {
            ++rejected_places_;
            fail(tasks::ServiceStatus::kUnreachable,
                 fmt::format("no collision-free set-down for the measured grasp: the "
                             "planned {} is blocked at {:.2f} s ({})",
                             seg.name, *bad, what));
            // The carry depends on where the arm starts; the approach and set-down are the
            // placement's own.
            out.goal_blocked = seg.name != "carry";
            return out;
          }
        }
        spdlog::info("{}: the planned set-down is clear for the measured grasp too",
                     request.stone_id);
      }
    }
  } else {
    if (cached.retreat)
      segs = cached.retreat->segments;
    else
      take("retreat");
    // A set-down that met its support early (the runtime's guarded descent) stopped above the
    // planned release pose: the straight retreat starts from where the arm is, rather than going
    // back down to the release pose with the jaws open first (in the 40-stone run that rejoin
    // drove the open jaws into the stone just let go, after the planner's own set-down).
    if (!segs.empty() && max_joint_difference(chain(segs).sample(0.0).q, request.start) > 1e-3) {
      const model::Transform from = site_T_base_ * kinematics_.forward(request.start);
      model::Transform away = from;
      away.translation() -= settings_.motion.retreat_m * from.linear().col(2);
      std::string why, message;
      planner::ArmQuery released = segs.front().context;
      // The stone lies where the jaws let it go, not at its target: higher after an early
      // contact, lower after the overtravel.
      const auto measured = truth_.measured_grasp(request.stone_id);
      const auto held = measured ? measured : truth_.planned_grasp(request.stone_id);
      if (held && released.as_points) released.site_T_as_points = from * *held;
      const auto line =
          ik_line(*scene, kinematics_, base_T_site, released, request.start, from, away, 0.4, why);
      std::vector<planner::TrajectorySegment> from_here;
      if (!line.empty() &&
          line_segments(*scene, line, released, "retreat", settings_.motion, from_here, message)) {
        segs = std::move(from_here);
        spdlog::debug("{}: retreat straight up from where the set-down stopped", request.stone_id);
      } else {
        spdlog::warn("{}: no retreat from where the set-down stopped ({}); the cached one",
                     request.stone_id, line.empty() ? why : message);
      }
    }
    // No rescan sweep after a digitize put-back: no wall stone was placed.
    if (settings_.rescan_sweep_rad > 0.0 && !segs.empty() && !put_back_.count(request.stone_id)) {
      // Then the cabin alone turns out to +-rescan_sweep_rad (the side it is on): the vertical
      // fan of lidar_right sweeps the wall in front of the machine for the rescan.
      const planner::Trajectory back = chain(segs);
      for (auto& s : rescan_sweep(*scene, back.sample(back.duration()).q, segs.back().context,
                                  request.stone_id))
        segs.push_back(std::move(s));
    }
  }
  if (segs.empty())
    return fail(tasks::ServiceStatus::kFailed, "the plan has no segment for this motion");

  // The runtime starts a trajectory at the setpoint it is holding; when the plan starts elsewhere
  // (a safe stop halted the arm part-way), a joint motion in the same collision context leads to
  // the plan's start first.
  planner::Trajectory plan = chain(segs);
  if (max_joint_difference(plan.sample(0.0).q, request.start) > settings_.start_tolerance) {
    const auto rejoin =
        transfer_motion(request.start, plan.sample(0.0).q, segs.front().context, "rejoin");
    if (rejoin.status != planner::MotionStatus::kExact)
      return fail(tasks::ServiceStatus::kUnreachable, std::string("rejoining the cached plan: ") +
                                                          planner::to_string(rejoin.status) + ": " +
                                                          rejoin.message);
    std::vector<planner::TrajectorySegment> joined = rejoin.segments;
    for (auto& s : segs) joined.push_back(std::move(s));
    plan = chain(std::move(joined));
  }
  if (!backed_out.empty()) {
    for (auto& s : plan.segments) backed_out.push_back(std::move(s));
    plan = chain(std::move(backed_out));
  }
  std::set<std::string> names;
  for (const auto& s : plan.segments) {
    names.insert(s.name);
    spdlog::debug("{}: segment {} {:.1f} s planned", request.stone_id, s.name, s.duration);
  }
  out.trajectory = extract(plan, names);
  if (out.trajectory.points.size() < 2)
    return fail(tasks::ServiceStatus::kFailed, "the plan has no segment for this motion");
  const auto& e = out.trajectory.points.back().position;
  spdlog::debug("motion for {} ends at {:.3f} {:.3f} {:.3f} {:.3f} {:.3f} {:.3f} {:.3f}",
                request.stone_id, e[0], e[1], e[2], e[3], e[4], e[5], e[6]);
  out.status = tasks::ServiceStatus::kOk;
  return out;
}

double PlannerGraspMotionService::planning_s(const std::string& stone_id) const {
  std::lock_guard lock(mutex_);
  const auto it = planning_s_.find(stone_id);
  return it == planning_s_.end() ? 0.0 : it->second;
}

std::optional<std::string> PlannerGraspMotionService::last_flip_stone() const {
  std::lock_guard lock(mutex_);
  return last_flip_;
}

model::Vector3 PlannerGraspMotionService::last_flip_face() const {
  std::lock_guard lock(mutex_);
  return last_flip_face_;
}

std::size_t PlannerGraspMotionService::corrected_places() const {
  std::lock_guard lock(mutex_);
  return corrected_places_;
}

std::size_t PlannerGraspMotionService::rejected_places() const {
  std::lock_guard lock(mutex_);
  return rejected_places_;
}

std::size_t PlannerGraspMotionService::contact_transfers() const {
  std::lock_guard lock(mutex_);
  return contact_transfers_;
}

std::size_t PlannerGraspMotionService::raised_releases() const {
  std::lock_guard lock(mutex_);
  return raised_releases_;
}

double PlannerGraspMotionService::raised_release_max_m() const {
  std::lock_guard lock(mutex_);
  return raised_release_max_m_;
}

std::size_t PlannerGraspMotionService::back_outs() const {
  std::lock_guard lock(mutex_);
  return back_outs_;
}

}  // namespace drystone::firmware_like

namespace drystone::firmware_like {

std::size_t PlannerGraspMotionService::retimed_intervals() const {
  return retimed_intervals_;
}

}  // namespace drystone::firmware_like
