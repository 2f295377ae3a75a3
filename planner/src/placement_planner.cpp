#include "drystone/planner/placement_planner.hpp"

#include "drystone/model/assert.hpp"
#include "drystone/planner/wall_metrics.hpp"
#include "parallel.hpp"
#include "pcl_tools.hpp"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <numeric>
#include <optional>

namespace drystone::planner {

using model::Transform;
using model::Vector3;

const char* to_string(PlanStatus status) {
  switch (status) {
    case PlanStatus::kPlaced:
      return "placed";
    case PlanStatus::kInventoryEmpty:
      return "inventory_empty";
    case PlanStatus::kNoCandidate:
      return "no_candidate";
    case PlanStatus::kAllRejected:
      return "all_rejected";
    case PlanStatus::kAllUnstable:
      return "all_unstable";
  }
  return "unknown";
}

PlannerSettings wall_building_settings() {
  PlannerSettings settings;
  settings.face_inset_m = -0.02;
  settings.whole_wall_check_s = 3.0;
  settings.snug_joint_max_m = 0.15;
  settings.min_joint_slot_m = 0.45;
  settings.weight_face_cover = 0.5;
  // Session 14: 29 / 23 / 29 placed on seeds 1-3 (26 / 21 / 21 without), all stable, 0.75 m.
  settings.relax_joint_rules_when_stuck = true;
  // Session 16: 28 / 25 / 31 placed (28 / 24 / 31 without), the walls otherwise the same.
  settings.relax_slot_rule_when_stuck = true;
  // Session 17: a bug fix; seeds 1-3 placed exactly the same walls with it.
  settings.push_by_near_face = true;
  // Sessions 34-35: with plan's search paper-wall seeds 1-3 placed 34 / 27 / 27 (all 0.75 m);
  // never worse in 5 paired builds (greedy 30 / 27 / 27 against 28 / 27 / 23 without it). The
  // controller's 6-stone simulate placed 6 of 6 (5 without), its 40-stone one the same 17.
  settings.gap_closing_inventory_fraction = 0.9;
  return settings;
}

std::string stage_summary(const PlanResult& result) {
  std::string text;
  for (const auto& [name, count] : result.stage_counts)
    text += fmt::format("{}{}={}", text.empty() ? "" : " ", name, count);
  std::string rejected;
  for (const auto& [name, count] : result.rejections)
    rejected += fmt::format("{}{}={}", rejected.empty() ? "" : " ", name, count);
  return rejected.empty() ? text : text + "; rejected: " + rejected;
}

PlacementPlanner::PlacementPlanner(const WallGeometry& wall, const model::Heightfield& terrain,
                                   PlannerSettings settings)
    : wall_(wall), terrain_(terrain), settings_(std::move(settings)) {}

namespace {

constexpr std::size_t kCourseEdge = static_cast<std::size_t>(-1);  // a course pose, no edge

struct PoseCandidate {
  std::size_t stone{0};  // index into attributes
  std::size_t edge{0};
  std::size_t rim{0};
  Transform pose{Transform::Identity()};
  double icp_fitness{0.0};
  bool alive{true};
};

// Edge frame -> rim frame: the edge runs along the rim tangent (sign picks the orientation), the
// chosen face's normal goes onto the target face's outward normal.
// With `level_bed`, the pose is then turned so that the other face of the edge (the bed that sits
// on the rim) is horizontal and the face is yawed back onto the target face: a mason levels the
// bed and accepts a face a little off the batter rather than a stone that slides off its bed.
std::optional<Transform> edge_to_rim_pose(const StoneEdge& edge, bool use_face_a, double sign,
                                          const RimPoint& rim, double inset, bool level_bed) {
  const Vector3 e = sign * edge.direction;
  const Vector3 n_face = use_face_a ? edge.normal_a : edge.normal_b;
  const Vector3 n_stone_raw = n_face - n_face.dot(e) * e;
  const Vector3 t = rim.tangent;
  const Vector3 n_target_raw = rim.face_normal - rim.face_normal.dot(t) * t;
  // A face normal (nearly) along its own edge gives no frame: skip that pairing.
  if (n_stone_raw.norm() < 0.2 || n_target_raw.norm() < 0.2) return std::nullopt;
  const Vector3 n_stone = n_stone_raw.normalized();
  const Vector3 n_target = n_target_raw.normalized();
  model::Matrix3 source, target;
  source << e, n_stone, e.cross(n_stone);
  target << t, n_target, t.cross(n_target);
  Transform pose = Transform::Identity();
  pose.linear() = target * source.transpose();
  if (level_bed) {
    const Vector3 bed = pose.linear() * (use_face_a ? edge.normal_b : edge.normal_a);
    if (bed.z() > -0.3) return std::nullopt;  // the bed would have to turn over: not this edge
    const model::Matrix3 level =
        Eigen::Quaterniond::FromTwoVectors(bed, -Vector3::UnitZ()).toRotationMatrix();
    const Vector3 face = level * pose.linear() * n_face;
    const Eigen::Vector2d face_h = face.head<2>(), target_h = rim.face_normal.head<2>();
    if (face_h.norm() < 0.5 || target_h.norm() < 0.5)
      return std::nullopt;  // the face would look up or down
    const double yaw = std::atan2(target_h.y(), target_h.x()) - std::atan2(face_h.y(), face_h.x());
    pose.linear() =
        Eigen::AngleAxisd(yaw, Vector3::UnitZ()).toRotationMatrix() * level * pose.linear();
  }
  pose.translation() = rim.position - pose.linear() * edge.midpoint - inset * rim.face_normal;
  return pose;
}

// Course poses (not in the paper, which derives every orientation from an edge match): a mason
// lays a stone with one principal axis along the wall and a flat bed down, as a stretcher
// (length along the face) or a header (length into the wall), so that courses come out level
// and the face is a flat side of the stone. For each of four principal-axis assignments and
// the four proper rotations that keep it, the pose is levelled on the stone's most downward VSA
// face and yawed so that its most outward VSA face lies on the target face; the seat search in
// adjust() then slides and sets it down exactly like an edge pose.
std::vector<Transform> course_poses(const StoneAttributes& a, const RimPoint& rim,
                                    const WallGeometry& wall, double inset, double max_overlength) {
  Vector3 along = rim.tangent;
  along.z() = 0.0;
  Vector3 inward = -rim.face_normal;
  inward.z() = 0.0;
  if (along.norm() < 1e-9 || inward.norm() < 1e-9) return {};
  along.normalize();
  inward = (inward - inward.dot(along) * along).normalized();
  const Vector3 up = Vector3::UnitZ();
  model::Matrix3 target;
  target << along, up, inward;
  double total_area = 0.0;
  for (const auto& r : a.faces.regions) total_area += r.area;
  // (axis along the wall, axis up): stretcher on edge, stretcher flat, header flat, header on
  // edge. Canonical x is the longest principal axis, z the shortest.
  constexpr int kAssignments[4][2] = {{0, 1}, {0, 2}, {1, 2}, {2, 1}};
  std::vector<Transform> poses;
  for (const auto& [along_axis, up_axis] : kAssignments) {
    const int across_axis = 3 - along_axis - up_axis;
    for (double sign_along : {1.0, -1.0}) {
      for (double sign_up : {1.0, -1.0}) {
        model::Matrix3 source;
        source.col(0) = sign_along * Vector3::Unit(along_axis);
        source.col(1) = sign_up * Vector3::Unit(up_axis);
        source.col(2) = Vector3::Unit(across_axis);
        // Same handedness as the target frame, so the product is a rotation.
        if (source.determinant() * target.determinant() < 0.0) source.col(2) *= -1.0;
        model::Matrix3 rotation = target * source.transpose();
        // Level the bed: the sizeable VSA face that points most downward goes exactly down.
        const VsaRegion* bed = nullptr;
        for (const auto& r : a.faces.regions)
          if (r.area >= 0.04 * total_area &&
              (!bed || (rotation * r.normal).z() < (rotation * bed->normal).z()))
            bed = &r;
        if (bed && (rotation * bed->normal).z() < -std::cos(35.0 * M_PI / 180.0))
          rotation =
              Eigen::Quaterniond::FromTwoVectors(rotation * bed->normal, -up).toRotationMatrix() *
              rotation;
        // Yaw the most outward near-vertical VSA face onto the target face.
        const VsaRegion* face = nullptr;
        double best = std::cos(40.0 * M_PI / 180.0);
        for (const auto& r : a.faces.regions) {
          const Vector3 n = rotation * r.normal;
          if (r.area < 0.04 * total_area || std::abs(n.z()) > 0.5) continue;
          const double outward = -n.head<2>().normalized().dot(inward.head<2>());
          if (outward > best) best = outward, face = &r;
        }
        if (face) {
          const Vector3 n = rotation * face->normal;
          const double yaw = std::atan2(-inward.y(), -inward.x()) - std::atan2(n.y(), n.x());
          rotation = Eigen::AngleAxisd(yaw, up).toRotationMatrix() * rotation;
        }
        // Centred on the rim point along the wall, its most outward point on the face, its
        // lowest point at the rim height; adjust() seats it from there.
        double lo_along = 1e300, hi_along = -1e300, lo_in = 1e300, lo_z = 1e300, hi_in = -1e300;
        for (const auto& v : a.hull.vertices) {
          const Vector3 q = rotation * v;
          lo_along = std::min(lo_along, q.dot(along)), hi_along = std::max(hi_along, q.dot(along));
          lo_in = std::min(lo_in, q.dot(inward)), hi_in = std::max(hi_in, q.dot(inward));
          lo_z = std::min(lo_z, q.z());
        }
        // A stone thicker than the wall at this height (beyond what the faces' protrusion
        // tolerance takes) cannot be a course stone here.
        if (hi_in - lo_in > 2.0 * wall.half_width(rim.position.z()) + max_overlength) continue;
        Transform pose = Transform::Identity();
        pose.linear() = rotation;
        pose.translation() = rim.position - 0.5 * (lo_along + hi_along) * along +
                             (inset - lo_in) * inward + (-lo_z) * up;
        poses.push_back(pose);
      }
    }
  }
  return poses;
}

// Signed distance of point q inside the convex polygon (counter-clockwise), negative outside.
double inside_margin(const std::vector<Eigen::Vector2d>& polygon, const Eigen::Vector2d& q) {
  if (polygon.size() < 3) return -1e300;
  double margin = 1e300;
  for (std::size_t i = 0; i < polygon.size(); ++i) {
    const Eigen::Vector2d a = polygon[i], b = polygon[(i + 1) % polygon.size()];
    const Eigen::Vector2d edge = b - a;
    const double length = edge.norm();
    if (length < 1e-12) continue;
    // Left of a->b is inside for a counter-clockwise polygon.
    margin = std::min(margin, (edge.x() * (q.y() - a.y()) - edge.y() * (q.x() - a.x())) / length);
  }
  return margin;
}

// Andrew's monotone chain: convex hull, counter-clockwise.
std::vector<Eigen::Vector2d> convex_hull_2d(std::vector<Eigen::Vector2d> points) {
  std::sort(points.begin(), points.end(), [](const auto& a, const auto& b) {
    return a.x() < b.x() || (a.x() == b.x() && a.y() < b.y());
  });
  if (points.size() < 3) return points;
  auto cross = [](const Eigen::Vector2d& o, const Eigen::Vector2d& a, const Eigen::Vector2d& b) {
    return (a.x() - o.x()) * (b.y() - o.y()) - (a.y() - o.y()) * (b.x() - o.x());
  };
  std::vector<Eigen::Vector2d> hull(2 * points.size());
  std::size_t k = 0;
  for (const auto& p : points) {
    while (k >= 2 && cross(hull[k - 2], hull[k - 1], p) <= 0) --k;
    hull[k++] = p;
  }
  for (std::size_t i = points.size() - 1, t = k + 1; i-- > 0;) {
    while (k >= t && cross(hull[k - 2], hull[k - 1], points[i]) <= 0) --k;
    hull[k++] = points[i];
  }
  hull.resize(k - 1);
  return hull;
}

double squared_distance(const Fpfh& a, const Fpfh& b) {
  double sum = 0.0;
  for (std::size_t i = 0; i < a.size(); ++i) {
    const double d = double(a[i]) - double(b[i]);
    sum += d * d;
  }
  return sum;
}

bool is_zero(const Fpfh& f) {
  return std::all_of(f.begin(), f.end(), [](float v) { return v == 0.f; });
}

enum Verdict : char {
  kPass = 0,
  kRatio,
  kProtrusion,
  kPenetration,
  kTopNormal,
  kSupport,
  kTooFarOut,
  kNoSeat,
  kEndProtrusion,
  kBlocksOppositeFace,
  kJointGap,
  kAboveTop
};
constexpr const char* kVerdictNames[] = {
    "pass",        "ratio",   "protrusion",     "penetration",          "top_normal", "support",
    "too_far_out", "no_seat", "end_protrusion", "blocks_opposite_face", "joint_gap",  "above_top"};

// The geometric checks on one pose, shared by the planner's heuristics stage, its scoring and
// PlacementPlanner::check_pose. Read-only over the wall, the upper surface and the settings.
struct PoseChecks {
  const WallGeometry& wall;
  const SurfaceMap& surface;
  const PlannerSettings& s;

  // Deepest point of the stone's samples below the upper surface (> 0: penetration), m.
  double penetration_of(const StoneAttributes& a, const Transform& pose) const {
    double worst = -1e300;
    for (std::size_t i = 0; i < a.samples.size(); i += 3) {
      const Vector3 p = pose * a.samples[i];
      if (!surface.contains(p.x(), p.y())) continue;
      worst = std::max(worst, surface.height_at(p.x(), p.y()) - p.z());
    }
    return worst;
  }
  Verdict protrusion_verdict(const StoneAttributes& a, const Transform& pose) const {
    for (const auto& v : a.hull.vertices) {
      const WallCoordinates w = wall.to_wall(pose * v);
      if (std::abs(w.s) - wall.half_width(w.z) > s.max_protrusion_m) return kProtrusion;
      if (std::max(-w.u, w.u - wall.length()) > s.max_end_protrusion_m) return kEndProtrusion;
    }
    return kPass;
  }
  // A double-faced wall (not in the paper): a face stone may reach across to the other face (a
  // through stone) or leave room there for another face stone, but not leave a slot narrower
  // than min_opposite_slot_m that no stone can fill. A slot that is already filled (with
  // fill_filled_slots: the upper surface in its middle stands at least at the stone's
  // mid-height at two of three places along the stone) is no slot: the stone closes against
  // the stone on the other face.
  // How far a centred through stone may stand back from each face.
  double centred_gap() const {
    return std::max(s.through_stone_tolerance_m, s.centred_through_max_gap_m);
  }
  bool blocks_opposite_face(const StoneAttributes& a, const Transform& pose) const {
    double gap[2] = {1e300, 1e300};  // to side 0 (s > 0) and side 1 faces
    double u_lo = 1e300, u_hi = -1e300, z_lo = 1e300, z_hi = -1e300;
    double s_lo = 1e300, s_hi = -1e300;
    for (const auto& v : a.hull.vertices) {
      const WallCoordinates w = wall.to_wall(pose * v);
      const double half = wall.half_width(w.z);
      gap[0] = std::min(gap[0], half - w.s);
      gap[1] = std::min(gap[1], half + w.s);
      u_lo = std::min(u_lo, w.u), u_hi = std::max(u_hi, w.u);
      z_lo = std::min(z_lo, w.z), z_hi = std::max(z_hi, w.z);
      s_lo = std::min(s_lo, w.s), s_hi = std::max(s_hi, w.s);
    }
    const int far = gap[0] > gap[1] ? 0 : 1;
    const double other = gap[far];
    // A centred through stone binds both faces, standing back at most the centred gap from
    // each.
    if (s.centre_through_stones && std::max(gap[0], gap[1]) <= centred_gap() + 1e-6) return false;
    if (!(other > s.through_stone_tolerance_m && other < s.min_opposite_slot_m)) return false;
    if (!s.fill_filled_slots) return true;
    const double mid_z = 0.5 * (z_lo + z_hi);
    const double half = wall.half_width(mid_z);
    const double s_middle = far == 0 ? 0.5 * (s_hi + half) : 0.5 * (s_lo - half);
    int filled = 0;
    for (double f : {0.25, 0.5, 0.75}) {
      const double u = std::clamp(u_lo + f * (u_hi - u_lo), 0.0, wall.length());
      const Vector3 p = wall.centre(u) + s_middle * wall.left_normal(u);
      if (surface.contains(p.x(), p.y()) && surface.height_at(p.x(), p.y()) >= mid_z) ++filled;
    }
    return filled < 2;
  }
  // The course's joints (not in the paper): along each face the stone touches, the opening it
  // leaves to the next stone standing beside it (or to the wall end) must be closed (at most
  // joint_tolerance_m) or wide enough for another stone (at least min_joint_slot_m); a gap in
  // between stays open in the face for good. Neighbours are read on the real (not closed) upper
  // surface within rim_depth_m behind the face: anything rising joint_neighbour_rise_m above
  // the stone's underside stands beside it.
  bool leaves_open_joint(const StoneAttributes& a, const Transform& pose) const {
    const bool slot_rule = s.min_joint_slot_m > s.joint_tolerance_m;
    const bool snug_rule = s.snug_joint_max_m > 0.0;
    if (!slot_rule && !snug_rule) return false;  // both rules are off
    // The joint is measured at the face: the stone's ends there are those of its vertices
    // within covered_face_m of the face (a chamfered end leaves the joint open at the face
    // even where the stones touch further in).
    double z_lo = 1e300;
    double face_u_lo[2] = {1e300, 1e300}, face_u_hi[2] = {-1e300, -1e300};
    std::vector<WallCoordinates> coordinates;
    coordinates.reserve(a.hull.vertices.size());
    for (const auto& v : a.hull.vertices) {
      coordinates.push_back(wall.to_wall(pose * v));
      z_lo = std::min(z_lo, coordinates.back().z);
    }
    for (const WallCoordinates& w : coordinates) {
      const double half = wall.half_width(w.z);
      for (int side = 0; side < 2; ++side) {
        if ((side == 0 ? half - w.s : half + w.s) > s.covered_face_m) continue;
        face_u_lo[side] = std::min(face_u_lo[side], w.u);
        face_u_hi[side] = std::max(face_u_hi[side], w.u);
      }
    }
    auto open = [&](double gap) {
      return slot_rule && gap > s.joint_tolerance_m && gap < s.min_joint_slot_m;
    };
    // How far the search for a neighbour goes: far enough for both rules.
    const double reach =
        std::max(slot_rule ? s.min_joint_slot_m : 0.0, snug_rule ? s.snug_joint_max_m + 1e-9 : 0.0);
    const double step = 0.025;
    for (int side = 0; side < 2; ++side) {
      if (face_u_lo[side] > face_u_hi[side]) continue;  // not a face stone on this side
      const double u_lo = face_u_lo[side], u_hi = face_u_hi[side];
      bool snug = false;
      for (double direction : {-1.0, 1.0}) {
        const double from = direction > 0 ? u_hi : u_lo;
        double gap = direction > 0 ? wall.length() - u_hi : u_lo;  // to the wall end
        for (double d = step / 2; d < std::min(gap, reach); d += step) {
          const double u = from + direction * d;
          const Vector3 foot = wall.face_point(side, u, z_lo);
          const Vector3 inward = -wall.face_normal(side, u, z_lo);
          double top = -1e300;
          for (double depth = 0.0; depth <= s.search.rim_depth_m + 1e-9; depth += 0.025) {
            const Vector3 q = foot + depth * inward;
            if (surface.contains(q.x(), q.y()))
              top = std::max(top, surface.height_at(q.x(), q.y()));
          }
          if (top > z_lo + s.joint_neighbour_rise_m) {
            gap = d - step / 2;
            break;
          }
        }
        if (open(gap)) return true;
        snug = snug || gap <= s.snug_joint_max_m;
      }
      // The snug rule: closed against a neighbour or the wall end on one side at least, so
      // that a course grows from its ends and leaves one opening per face to close, not
      // several of chance widths.
      if (snug_rule && !snug) return true;
    }
    return false;
  }
  // Whether the centre of mass projects inside the contact polygon (static stability).
  bool supported(const StoneAttributes& a, const Transform& pose) const {
    std::vector<Eigen::Vector2d> contacts;
    for (std::size_t i = 0; i < a.samples.size(); i += 2) {
      const Vector3 p = pose * a.samples[i];
      if (!surface.contains(p.x(), p.y())) continue;
      if (p.z() - surface.height_at(p.x(), p.y()) <= s.contact_band_m)
        contacts.push_back(p.head<2>());
    }
    return inside_margin(convex_hull_2d(std::move(contacts)), pose.translation().head<2>()) >=
           s.support_margin_m;
  }
  // Largest lateral protrusion of the hull beyond the target faces, m.
  double protrusion_of(const StoneAttributes& a, const Transform& pose) const {
    double worst = -1e300;
    for (const auto& v : a.hull.vertices) {
      const WallCoordinates w = wall.to_wall(pose * v);
      worst = std::max(worst, std::abs(w.s) - wall.half_width(w.z));
    }
    return worst;
  }
  // Largest protrusion beyond one face (side 0 is s > 0), m.
  double protrusion_beyond(int side, const StoneAttributes& a, const Transform& pose) const {
    double worst = -1e300;
    for (const auto& v : a.hull.vertices) {
      const WallCoordinates w = wall.to_wall(pose * v);
      worst = std::max(worst, (side == 0 ? w.s : -w.s) - wall.half_width(w.z));
    }
    return worst;
  }
  // The heuristics in order (eq. 1, protrusion, penetration, support, eq. 2) on a pose as given.
  Verdict verdict(const StoneAttributes& a, const Transform& pose, const RimPoint& rim) const {
    const Vector3 centroid = pose.translation();
    // The target ends at the wall's top: a stone more than half above it is outside the wall
    // (paper-wall: towers at the wall ends reached 3.5-4 m on a 3 m wall).
    if (centroid.z() > wall.top_z()) return kAboveTop;
    const double d = (centroid - rim.position).head<2>().norm();
    const double h = std::abs(centroid.z() - rim.position.z());
    if (h > 1e-6 && d / h <= s.min_horizontal_vertical_ratio) return kRatio;  // eq. 1
    if (const Verdict v = protrusion_verdict(a, pose); v != kPass) return v;
    if (blocks_opposite_face(a, pose)) return kBlocksOppositeFace;
    if (leaves_open_joint(a, pose)) return kJointGap;
    if (penetration_of(a, pose) > s.max_penetration_before_icp_m) return kPenetration;
    if (!supported(a, pose)) return kSupport;
    // Mean exposed top normal by rays from above over the stone's footprint (eq. 2); a level top
    // (n_w . n = 0 up to rounding) passes n_w . n >= 0.
    const Transform stone_T_site = pose.inverse();
    model::Aabb box;
    for (const auto& v : a.hull.vertices) box.extend(pose * v);
    Vector3 sum = Vector3::Zero();
    int hits = 0;
    const double cell = 0.06;
    for (double x = box.min.x() + cell / 2; x < box.max.x(); x += cell) {
      for (double y = box.min.y() + cell / 2; y < box.max.y(); y += cell) {
        model::Ray ray{stone_T_site * Vector3(x, y, box.max.z() + 0.5),
                       stone_T_site.linear() * Vector3(0, 0, -1)};
        const auto hit = a.caster->cast(ray);
        if (!hit.hit()) continue;
        sum += pose.linear() * hit.normal;
        ++hits;
      }
    }
    if (hits == 0) return kTopNormal;
    const Vector3 n = sum.normalized();
    Vector3 inward = -rim.face_normal;
    inward.z() = 0.0;
    inward.normalize();
    return inward.dot(n) >= s.min_top_normal_inward - 1e-9 && n.z() > s.min_top_normal_up
               ? kPass
               : kTopNormal;  // eq. 2
  }
  // Score terms by ray casting (paper 3.3 "Scoring"): mean gap under the stone to the surface
  // that supports it, mean gap between its exposed face and the target face `side`, and the
  // height of its underside above the band base (the lowest rim point by default).
  void score(const StoneAttributes& a, const Transform& pose, int side, double band_base_z,
             CandidateMetrics& metrics) const {
    const Transform stone_T_site = pose.inverse();
    model::Aabb box;
    for (const auto& v : a.hull.vertices) box.extend(pose * v);
    const double cell = s.scoring_cell_m;
    double gap_sum = 0.0;
    int gap_count = 0;
    for (double x = box.min.x() + cell / 2; x < box.max.x(); x += cell) {
      for (double y = box.min.y() + cell / 2; y < box.max.y(); y += cell) {
        model::Ray ray{stone_T_site * Vector3(x, y, box.min.z() - 0.5),
                       stone_T_site.linear() * Vector3::UnitZ()};
        const auto hit = a.caster->cast(ray);
        if (!hit.hit()) continue;
        const double bottom = box.min.z() - 0.5 + hit.distance;
        gap_sum += std::max(0.0, bottom - surface.height_at(x, y));
        ++gap_count;
      }
    }
    metrics.under_gap_m = gap_count > 0 ? gap_sum / gap_count : 1.0;
    double u_min = 1e300, u_max = -1e300;
    for (const auto& v : a.hull.vertices) {
      const auto w = wall.to_wall(pose * v);
      u_min = std::min(u_min, w.u), u_max = std::max(u_max, w.u);
    }
    u_min = std::max(u_min, 0.0), u_max = std::min(u_max, wall.length());
    double face_sum = 0.0;
    int face_count = 0;
    // Face cover: on both faces, the target-face cells above the current upper surface (so not
    // covered yet) that the stone's surface comes within covered_face_m of.
    int covered_cells = 0;
    // The stone's own face first: its face gap is the score's; the other face only counts for the
    // cover.
    for (const int face : {side, 1 - side}) {
      for (double u = u_min + cell / 2; u < u_max; u += cell) {
        const Vector3 foot = wall.face_point(face, u, wall.base_z());
        const double rim_z = surface.height_at(foot.x(), foot.y());
        for (double z = std::max(rim_z, box.min.z()) + cell / 2; z < box.max.z(); z += cell) {
          const Vector3 n = wall.face_normal(face, u, z);
          const Vector3 origin = wall.face_point(face, u, z) + 0.3 * n;
          model::Ray ray{stone_T_site * origin, stone_T_site.linear() * (-n), 0.0, 0.8};
          const auto hit = a.caster->cast(ray);
          if (hit.hit() && std::abs(hit.distance - 0.3) <= s.covered_face_m) ++covered_cells;
          if (face != side) continue;
          face_sum += hit.hit() ? std::clamp(std::abs(hit.distance - 0.3), 0.0, 0.5) : 0.5;
          ++face_count;
        }
      }
      if (s.weight_face_cover <= 0.0) break;  // the other face only matters for the cover
    }
    metrics.face_gap_m = face_count > 0 ? face_sum / face_count : 0.5;
    metrics.face_cover_m2 = s.weight_face_cover > 0.0 ? covered_cells * cell * cell : 0.0;
    // The wall rises course by course: a stone placed high while low places are still open
    // pays for the height of its underside above the band base.
    metrics.height_m = std::max(0.0, box.min.z() - band_base_z);
    // Coursing: where a neighbour stands beside the stone on this face (its rim rises at least
    // 10 cm above the stone's underside just past the stone's ends), the stone's top should come
    // level with the neighbour's, so the next course finds a level bed.
    double step_sum = 0.0;
    int steps = 0;
    for (double u : {u_min - 0.05, u_max + 0.05}) {
      if (u < 0.0 || u > wall.length()) continue;
      const Vector3 foot = wall.face_point(side, u, box.min.z());
      const Vector3 inward = -wall.face_normal(side, u, box.min.z());
      double neighbour_top = -1e300;
      for (double d = 0.0; d <= s.search.rim_depth_m + 1e-9; d += 0.025) {
        const Vector3 q = foot + d * inward;
        neighbour_top = std::max(neighbour_top, surface.height_at(q.x(), q.y()));
      }
      if (neighbour_top < box.min.z() + 0.1) continue;
      step_sum += std::abs(box.max.z() - neighbour_top);
      ++steps;
    }
    metrics.course_step_m = steps > 0 ? step_sum / steps : 0.0;
    // Pairs of face stones: where the other face is still open, a face stone as deep as half
    // the wall is thick leaves the other face a slot as deep, which the inventory's stones
    // fill; a deeper one leaves a slot only a thin stone fills, a shallower one uses a thin
    // stone where a thick one would do. Where the other face's stones already stand behind it,
    // the stone should fill the slot they leave: as deep as the room to them.
    metrics.pair_depth_mismatch_m = 0.0;
    if (s.weight_pair_depth > 0.0) {
      double depth = -1e300, z_lo = 1e300, z_hi = -1e300, least_room = 1e300;
      double stone_u_lo = 1e300, stone_u_hi = -1e300;
      for (const auto& v : a.hull.vertices) {
        const auto w = wall.to_wall(pose * v);
        const double toward_near = side == 0 ? w.s : -w.s;
        depth = std::max(depth, wall.half_width(w.z) - toward_near);
        least_room = std::min(least_room, wall.half_width(w.z) + toward_near);
        z_lo = std::min(z_lo, w.z), z_hi = std::max(z_hi, w.z);
        stone_u_lo = std::min(stone_u_lo, w.u), stone_u_hi = std::max(stone_u_hi, w.u);
      }
      const double mid_z = 0.5 * (z_lo + z_hi);
      const double half = wall.half_width(mid_z);
      if (least_room > s.through_stone_tolerance_m) {  // not a through stone
        // The room behind the stone: from its face inward to the first thing (a stone of the
        // other face) that the upper surface shows reaching the stone's mid-height, at three
        // places along it; the middle one of the three.
        const double inward_sign = side == 0 ? -1.0 : 1.0;
        std::array<double, 3> rooms{};
        for (int i = 0; i < 3; ++i) {
          const double u = std::clamp(stone_u_lo + (0.25 + 0.25 * i) * (stone_u_hi - stone_u_lo),
                                      0.0, wall.length());
          rooms[i] = 2.0 * half;
          for (double d = 0.05; d < 2.0 * half; d += 0.025) {
            const Vector3 p =
                wall.centre(u) + (-inward_sign * half + inward_sign * d) * wall.left_normal(u);
            if (surface.contains(p.x(), p.y()) && surface.height_at(p.x(), p.y()) >= mid_z) {
              rooms[i] = d;
              break;
            }
          }
        }
        std::sort(rooms.begin(), rooms.end());
        const double room = rooms[1];
        const double target = room < 2.0 * half - s.through_stone_tolerance_m ? room : half;
        metrics.pair_depth_mismatch_m = std::abs(depth - target);
      }
    }
    metrics.score = s.weight_under_gap * metrics.under_gap_m +
                    s.weight_face_gap * metrics.face_gap_m + s.weight_height * metrics.height_m +
                    s.weight_course_step * metrics.course_step_m -
                    s.weight_face_cover * metrics.face_cover_m2 +
                    s.weight_pair_depth * metrics.pair_depth_mismatch_m;
  }
};

}  // namespace

double PlacementPlanner::rim_closing_radius(const std::vector<StoneAttributes>& attributes,
                                            std::span<const std::size_t> available) const {
  const auto& s = settings_;
  double radius = s.search.gap_closing_radius_m;
  if (s.gap_closing_inventory_fraction <= 0.0 || available.empty()) return radius;
  // A stone goes down into a valley only if its smallest extent is narrower than the valley:
  // one narrower than every stone left stays empty, and would hold the candidate band at its
  // bottom while the courses beside it rise (paper-wall seed 1, greedy: a joint 54 cm up held
  // the band base from the 13th stone to the 24th; once the slimmest stone was placed, the
  // closing bridged it and the band base rose to 60, then 65 cm).
  double slimmest = 1e300;
  for (const std::size_t i : available)
    slimmest = std::min(slimmest, attributes[i].stone->extents().minCoeff());
  return std::max(radius, 0.5 * s.gap_closing_inventory_fraction * slimmest);
}

PlanResult PlacementPlanner::plan(const std::vector<StoneAttributes>& attributes,
                                  std::span<const std::size_t> available,
                                  std::span<const physics::PlacedStone> placed,
                                  std::span<const Vector3> avoid_positions,
                                  std::span<const StoneAvoid> avoid_for_stone) const {
  const auto& s = settings_;
  PlanResult result;
  if (available.empty()) {
    result.status = PlanStatus::kInventoryEmpty;
    result.reason = "no stone left in the inventory";
    return result;
  }

  // --- search space, rim path, candidates ------------------------------------------------------
  const SurfaceMap surface(wall_, terrain_, placed, s.search.surface_cell_m, 0.6);
  // Candidates are the low rim points; when nothing fits there (a course is full), the band is
  // widened step by step so the next course can start on top of the stones.
  // The rim and its candidates come from the closed surface (joints too narrow for a stone are
  // bridged); the poses are seated on the real one.
  const SurfaceMap rim_surface = surface.closed(rim_closing_radius(attributes, available));
  PlanResult last;
  std::optional<PhysicsBaseline> baseline;  // shared by the bands, computed on first use
  double last_band = -1.0;
  for (double band_scale : {1.0, 2.0, 4.0, 1000.0}) {
    SearchSpaceSettings search = s.search;
    // The widening stops at max_candidate_band_m: above that the planner would stack stones
    // on a high spot while the low places stay open, and such a stack can fall.
    search.low_band_m = std::min(search.low_band_m * band_scale,
                                 std::max(s.search.low_band_m, s.max_candidate_band_m));
    if (search.low_band_m <= last_band + 1e-9) break;
    last_band = search.low_band_m;
    const SearchSpace space = build_search_space(wall_, rim_surface, search, s.fpfh_radius_m);
    PlanResult attempt = plan_in_band(space, surface, attributes, available, placed,
                                      avoid_positions, avoid_for_stone, baseline);
    // Where the band starts: the lowest rim point, its height above the wall's base and its
    // distance along the wall (cm), so that a log shows which low place holds the band down.
    std::size_t lowest_height_cm = 0, lowest_at_cm = 0;
    for (const auto& r : space.rim)
      if (r.position.z() <= space.lowest_rim_z) {
        lowest_height_cm =
            std::size_t(std::lround(std::max(0.0, r.position.z() - wall_.base_z()) * 100));
        lowest_at_cm = std::size_t(std::lround(std::max(0.0, r.u) * 100));
        break;
      }
    attempt.stage_counts.insert(
        attempt.stage_counts.begin(),
        {{"low_band_cm", std::size_t(std::lround(search.low_band_m * 100))},
         {"lowest_rim_cm", lowest_height_cm},
         {"lowest_rim_at_cm", lowest_at_cm},
         {"band_base_cm",
          std::size_t(std::lround(std::max(0.0, space.band_base_z - wall_.base_z()) * 100))}});
    if (attempt.status == PlanStatus::kPlaced) return attempt;
    last = std::move(attempt);
  }
  // A stuck step planned again with a rule relaxed; the stage count `stage` says so.
  auto relaxed_plan = [&](const PlannerSettings& relaxed, const char* stage,
                          const char* without) -> std::optional<PlanResult> {
    PlanResult again = PlacementPlanner(wall_, terrain_, relaxed)
                           .plan(attributes, available, placed, avoid_positions, avoid_for_stone);
    if (again.status == PlanStatus::kPlaced) {
      again.stage_counts.insert(again.stage_counts.begin(), {stage, 1});
      return again;
    }
    last.reason += fmt::format("; without {}: {}", without, again.reason);
    return std::nullopt;
  };
  const bool joint_rules = s.min_joint_slot_m > s.joint_tolerance_m || s.snug_joint_max_m > 0.0;
  if (s.relax_joint_rules_when_stuck && joint_rules) {
    // A mason short of the ideal stone takes one that leaves a joint open rather than stop.
    PlannerSettings relaxed = s;
    relaxed.min_joint_slot_m = 0.0;
    relaxed.snug_joint_max_m = 0.0;
    relaxed.relax_joint_rules_when_stuck = false;
    relaxed.stuck_search_factor = 1;  // the wider search below relaxes in its turn
    if (auto again = relaxed_plan(relaxed, "relaxed_joint_rules", "the joint rules")) return *again;
  }
  if (s.relax_slot_rule_when_stuck && s.min_opposite_slot_m > s.through_stone_tolerance_m) {
    // The last resort before the wall stops: a stone that covers its own face and leaves a
    // slot behind it on the other.
    PlannerSettings relaxed = s;
    relaxed.min_opposite_slot_m = 0.0;
    relaxed.relax_slot_rule_when_stuck = false;
    relaxed.stuck_search_factor = 1;
    // Without both rules was already tried inside the joint-rule relaxation above (it relaxes
    // the slot rule in turn); the same plan again would fail the same way.
    if (s.relax_joint_rules_when_stuck && joint_rules) relaxed.relax_joint_rules_when_stuck = false;
    if (auto again = relaxed_plan(relaxed, "relaxed_slot_rule", "the slot rule")) return *again;
  }
  if (s.stuck_search_factor > 1) {
    // Late in a wall only a few dozen of some 10,000 poses pass the heuristics, and the step
    // ends when the physics refuses those few: before the wall stops, look wider (more
    // descriptor matches per rim point, course poses closer together, more seats per pose), with
    // the rules and their relaxations as before.
    PlannerSettings wider = s;
    const int f = s.stuck_search_factor;
    // Saturating: a site file's factor and counts are any positive ints.
    auto times = [f](int v) {
      return v > std::numeric_limits<int>::max() / f ? std::numeric_limits<int>::max() : v * f;
    };
    wider.knn = times(s.knn);
    wider.seat_tries = times(s.seat_tries);
    wider.course_candidate_spacing_m = s.course_candidate_spacing_m / f;
    wider.max_icp_candidates = times(s.max_icp_candidates);
    wider.stuck_search_factor = 1;
    if (auto again = relaxed_plan(wider, "wider_search", "more matches and seats")) return *again;
  }
  return last;
}

const PlacementPlanner::PhysicsBaseline& PlacementPlanner::physics_baseline(
    std::optional<PhysicsBaseline>& cache, std::span<const physics::PlacedStone> placed) const {
  if (cache) return *cache;
  const auto& s = settings_;
  PhysicsBaseline& out = cache.emplace();
  out.placed.assign(placed.begin(), placed.end());
  if (placed.empty()) return out;
  double last_run_s = 0.0;
  StabilityResult last;
  if (s.reconcile_as_built_s > 0.0) {
    // As long as the whole-wall check's baseline, so that one run serves both when the wall
    // stands still (as in `drystone plan`).
    last_run_s = std::max(s.reconcile_as_built_s, s.whole_wall_check_s);
    physics::WorldSettings world = s.settle.world;
    if (s.reconcile_max_correcting_speed_m_s > 0.0)
      world.max_correcting_speed_m_s = s.reconcile_max_correcting_speed_m_s;
    if (s.reconcile_linear_damping > 0.0) world.linear_damping = s.reconcile_linear_damping;
    if (s.reconcile_angular_damping > 0.0) world.angular_damping = s.reconcile_angular_damping;
    last = check_stability(terrain_, placed, last_run_s, s.whole_wall_max_translation_m, world);
    out.placed = last.settled;
    out.max_reconcile_m = last.max_settle_displacement_m;
    out.most_reconciled_id = last.most_moved_id;
    // A stone the model cannot hold up where it was measured (it slides or falls off in the
    // reconciliation: a reconstructed mesh rests differently from the real stone) is held fixed
    // at its measured pose rather than validated against where the model lets it fall.
    for (std::size_t k = 0; k < placed.size(); ++k) {
      if (last.stones[k].translation_m <= s.reconcile_hold_beyond_m) continue;
      out.placed[k] = placed[k];
      out.placed[k].hold_fixed = true;
      ++out.held_fixed;
    }
    // The others settled while the held ones moved away (12-stone simulate: a first-course
    // stone whose model tipped 0.45 m off its measured pose left its neighbour settled against
    // nothing, and back at the measured pose it pushed that neighbour in every validation world:
    // "disturbed" x8, the build ended). So they settle again from their measured poses against
    // the held ones, static, until no more stone has to be held.
    for (int pass = 0; s.reconcile_resettle_after_hold && pass < 4 && out.held_fixed > 0; ++pass) {
      std::vector<physics::PlacedStone> again(placed.begin(), placed.end());
      for (std::size_t k = 0; k < placed.size(); ++k)
        again[k].hold_fixed = out.placed[k].hold_fixed;
      last =
          check_stability(terrain_, again, last_run_s, s.whole_wall_max_translation_m, world, true);
      std::size_t newly_held = 0;
      for (std::size_t k = 0; k < placed.size(); ++k) {
        if (again[k].hold_fixed) continue;
        out.placed[k] = last.settled[k];
        if (last.stones[k].translation_m <= s.reconcile_hold_beyond_m) continue;
        out.placed[k] = placed[k];
        out.placed[k].hold_fixed = true;
        ++out.held_fixed;
        ++newly_held;
      }
      if (newly_held == 0) break;
    }
    if (s.reconcile_hold_still_moving_m > 0.0) {
      // A stone still on its way somewhere after the reconciliation (tipping slowly, sliding
      // off a ridge of its reconstructed underside) would move as far in every validation
      // world near it, candidate or not. The held stones stay static, as they do there.
      const StabilityResult after =
          check_stability(terrain_, out.placed, s.settle.max_time_s,
                          s.reconcile_hold_still_moving_m, s.settle.world, true);
      for (std::size_t k = 0; k < placed.size(); ++k) {
        if (out.placed[k].hold_fixed ||
            after.stones[k].translation_m <= s.reconcile_hold_still_moving_m)
          continue;
        spdlog::debug("as-built reconciliation: {} still moves {:.3f} m; held at its measured pose",
                      placed[k].stone->id, after.stones[k].translation_m);
        out.placed[k] = placed[k];
        out.placed[k].hold_fixed = true;
        ++out.held_fixed;
        ++out.held_still_moving;
      }
    }
    if (out.max_reconcile_m > s.settle.max_placed_translation_m)
      spdlog::debug("as-built reconciliation moved {} by {:.3f} m", out.most_reconciled_id,
                    out.max_reconcile_m);
  }
  if (s.whole_wall_check_s > 0.0) {
    // Which stones move without any candidate, from the poses the check starts at. The
    // reconciliation run already says so when nothing moved in it and it was as long.
    // Stones held fixed there start the check elsewhere than where it left them.
    if (last_run_s < s.whole_wall_check_s || out.held_fixed > 0 ||
        last.max_settle_displacement_m > s.whole_wall_max_translation_m)
      last = check_stability(terrain_, out.placed, s.whole_wall_check_s,
                             s.whole_wall_max_translation_m, s.settle.world);
    out.moving_anyway.resize(placed.size());
    for (std::size_t k = 0; k < placed.size(); ++k)
      out.moving_anyway[k] = last.stones[k].translation_m > s.whole_wall_max_translation_m;
  }
  return out;
}

PlanResult PlacementPlanner::plan_in_band(const SearchSpace& space, const SurfaceMap& surface,
                                          const std::vector<StoneAttributes>& attributes,
                                          std::span<const std::size_t> available,
                                          std::span<const physics::PlacedStone> measured_placed,
                                          std::span<const Vector3> avoid_positions,
                                          std::span<const StoneAvoid> avoid_for_stone,
                                          std::optional<PhysicsBaseline>& baseline_cache) const {
  const auto& s = settings_;
  PlanResult result;
  auto stage = [&](const char* name, std::size_t count) {
    result.stage_counts.emplace_back(name, count);
  };
  stage("rim_points", space.rim.size());
  stage("candidates", space.candidates.size());
  if (spdlog::should_log(spdlog::level::debug)) {
    for (auto i : space.candidates)
      spdlog::debug("candidate rim side {} u {:.2f} z {:.2f} support {}", space.rim[i].side,
                    space.rim[i].u, space.rim[i].position.z(), space.rim[i].support);
  }
  if (space.candidates.empty()) {
    result.status = PlanStatus::kNoCandidate;
    result.reason = "the rim path has no low point near a keypoint";
    return result;
  }

  // --- fit estimation: kNN of rim descriptors against every available stone edge ---------------
  struct EdgeRef {
    std::size_t stone, edge;
  };
  std::vector<EdgeRef> edges;
  for (auto stone : available)
    for (std::size_t e = 0; e < attributes[stone].edges.size(); ++e)
      if (!is_zero(attributes[stone].edge_descriptors[e])) edges.push_back({stone, e});
  std::vector<PoseCandidate> poses;
  std::size_t matches = 0;
  for (std::size_t c = 0; c < space.candidates.size(); ++c) {
    const Fpfh& query = space.candidate_descriptors[c];
    if (is_zero(query) || edges.empty()) continue;
    std::vector<std::pair<double, std::size_t>> distances(edges.size());
    for (std::size_t k = 0; k < edges.size(); ++k)
      distances[k] = {
          squared_distance(query, attributes[edges[k].stone].edge_descriptors[edges[k].edge]), k};
    const auto k = std::min<std::size_t>(static_cast<std::size_t>(s.knn), distances.size());
    std::partial_sort(distances.begin(), distances.begin() + static_cast<std::ptrdiff_t>(k),
                      distances.end());
    const RimPoint& rim = space.rim[space.candidates[c]];
    for (std::size_t m = 0; m < k; ++m) {
      ++matches;
      const auto& ref = edges[distances[m].second];
      const StoneEdge& edge = attributes[ref.stone].edges[ref.edge];
      // Both orientations of the edge along the rim, and either of its faces on the target face.
      for (double sign : {1.0, -1.0}) {
        for (bool face_a : {true, false}) {
          for (bool level : {false, true}) {
            if (level && !s.level_beds) continue;
            const auto maybe_pose =
                edge_to_rim_pose(edge, face_a, sign, rim, s.face_inset_m, level);
            if (!maybe_pose) continue;
            const Transform& pose = *maybe_pose;
            const Vector3 other = pose.linear() * (face_a ? edge.normal_b : edge.normal_a);
            if (-other.z() < s.min_other_face_down) continue;  // the other face must sit on the rim
            poses.push_back({ref.stone, ref.edge, space.candidates[c], pose});
          }
        }
      }
    }
  }
  stage("matches", matches);
  // Course poses at candidates thinned to course_candidate_spacing_m per face (the seat search
  // slides each one further along the rim), for every available stone.
  std::size_t course = 0;
  // Balanced long through stones stand proud of both faces by up to max_protrusion_m.
  const double max_overlength =
      s.balance_long_through_stones ? std::max(0.05, 2.0 * s.max_protrusion_m) : 0.05;
  if (s.course_poses) {
    double last_u[2] = {-1e300, -1e300};
    for (auto c : space.candidates) {
      const RimPoint& rim = space.rim[c];
      if (rim.u - last_u[rim.side] < s.course_candidate_spacing_m - 1e-9) continue;
      last_u[rim.side] = rim.u;
      for (auto stone : available)
        for (const auto& pose :
             course_poses(attributes[stone], rim, wall_, s.face_inset_m, max_overlength)) {
          poses.push_back({stone, kCourseEdge, c, pose});
          ++course;
        }
    }
  }
  stage("course_poses", course);
  stage("poses", poses.size());
  if (poses.empty()) {
    result.status = PlanStatus::kNoCandidate;
    result.reason = "no stone edge matched a rim candidate";
    return result;
  }

  // --- stability and fit heuristics (paper eq. 1 and 2) -----------------------------------------
  const PoseChecks checks{wall_, surface, s};
  auto penetration_of = [&](const StoneAttributes& a, const Transform& pose) {
    return checks.penetration_of(a, pose);
  };
  auto protrusion_ok = [&](const StoneAttributes& a, const Transform& pose) {
    return checks.protrusion_verdict(a, pose);
  };
  auto supported = [&](const StoneAttributes& a, const Transform& pose) {
    return checks.supported(a, pose);
  };
  auto protrusion_of = [&](const StoneAttributes& a, const Transform& pose) {
    return checks.protrusion_of(a, pose);
  };
  auto clearance_of = [&](const StoneAttributes& a, const Transform& pose) {
    return -checks.penetration_of(a, pose);
  };
  enum class Adjust { kDone, kTooFarOut, kNoSeat };
  // One seat along the rim: the slide d (m, along the horizontal tangent) and the clearance
  // there (negative: the lift needed to clear what lies below).
  struct Seat {
    double slide, clearance;
  };
  // Pushes the pose in until its most outward point is on the target face, then lists the slide
  // positions where the stone, lowered or lifted onto what lies below it, rises at most
  // max_rise_m: it sits in a gap rather than climbing onto its neighbour. Best first (least
  // lift, a small preference for short slides breaks ties), at most `count`, at least
  // seat_separation_m apart. The pose is left pushed in, not slid.
  auto seats = [&](PoseCandidate& candidate, int count, std::vector<Seat>& out) -> Adjust {
    const StoneAttributes& a = attributes[candidate.stone];
    const RimPoint& rim = space.rim[candidate.rim];
    Transform& pose = candidate.pose;
    Vector3 inward = -rim.face_normal;
    inward.z() = 0.0;
    inward.normalize();
    // The push onto the face measures the rim's own face: measured on both, a stone sticking
    // out of the far face would be pushed further out of it.
    const double protrusion = (s.push_by_near_face ? checks.protrusion_beyond(rim.side, a, pose)
                                                   : protrusion_of(a, pose)) +
                              s.face_inset_m;
    if (protrusion > s.max_inward_shift_m) return Adjust::kTooFarOut;
    if (protrusion > 0.0) pose.translation() += protrusion * inward;
    if (s.centre_through_stones) {
      // The room left before the other face (side 0 is s > 0): a through stone is centred.
      double room = 1e300;
      for (const auto& v : a.hull.vertices) {
        const WallCoordinates w = wall_.to_wall(pose * v);
        room = std::min(room, wall_.half_width(w.z) + (rim.side == 0 ? w.s : -w.s));
      }
      if (room > s.through_stone_tolerance_m && room <= 2.0 * checks.centred_gap())
        pose.translation() += 0.5 * room * inward;
    }
    if (s.balance_long_through_stones) {
      // A stone a little longer than the wall is thick, pushed onto its face, sticks out of the
      // other face by more than the protrusion tolerance; a mason centres such a through stone
      // so that it stands proud of both faces by the same amount.
      const double near_out = checks.protrusion_beyond(rim.side, a, pose);
      const double far_out = checks.protrusion_beyond(1 - rim.side, a, pose);
      if (far_out > s.max_protrusion_m && 0.5 * (near_out + far_out) <= s.max_protrusion_m)
        pose.translation() -= 0.5 * (far_out - near_out) * inward;
    }
    Vector3 along = rim.tangent;
    along.z() = 0.0;
    along.normalize();
    const Transform start = pose;
    // The slide also keeps the stone within the wall's end planes: a candidate at a wall end
    // starts half outside and is slid in (further than max_slide_m if it must).
    double u_min = 1e300, u_max = -1e300;
    for (const auto& v : a.hull.vertices) {
      const double u = wall_.to_wall(pose * v).u;
      u_min = std::min(u_min, u), u_max = std::max(u_max, u);
    }
    const double end = s.max_end_protrusion_m;
    double low = std::max(-s.max_slide_m, -end - u_min),
           high = std::min(s.max_slide_m, wall_.length() + end - u_max);
    if (low > high) low = -end - u_min, high = wall_.length() + end - u_max;
    if (low > high + 1e-9) return Adjust::kNoSeat;  // longer than the wall
    std::vector<std::pair<double, Seat>> all;       // (cost, seat)
    double least_rise = 1e300;
    for (double d = low; d <= high + 1e-9; d += s.slide_step_m) {
      pose = start;
      pose.translation() += d * along;
      const double clearance = clearance_of(a, pose);
      least_rise = std::min(least_rise, -clearance);
      if (-clearance <= s.max_rise_m)
        all.push_back({std::max(0.0, -clearance) + 0.05 * std::abs(d), Seat{d, clearance}});
    }
    pose = start;
    if (all.empty()) {
      spdlog::debug(
          "no seat: {} at rim side {} u {:.2f} z {:.2f}: slide [{:.2f}, {:.2f}], least rise {:.2f} "
          "m",
          a.stone->id, rim.side, rim.u, rim.position.z(), low, high, least_rise);
      return Adjust::kNoSeat;
    }
    out.clear();
    if (s.snug_seats) {
      // A mason sets a stone tight against its neighbour: the positions at the lowest seat
      // height form a run along the rim (all of it on open ground), and its ends are where the
      // stone starts to ride up onto a neighbour. Those ends come first, nearer one first.
      std::size_t best = 0;
      for (std::size_t k = 1; k < all.size(); ++k)
        if (all[k].first < all[best].first) best = k;
      const double seat_z = -all[best].second.clearance;
      auto in_run = [&](std::size_t k) {
        return std::abs(-all[k].second.clearance - seat_z) <= s.snug_tolerance_m &&
               std::abs(all[k].second.slide - all[best].second.slide) <
                   (std::abs(double(k) - double(best)) + 0.5) * s.slide_step_m;
      };
      std::size_t first = best, last = best;
      while (first > 0 && in_run(first - 1)) --first;
      while (last + 1 < all.size() && in_run(last + 1)) ++last;
      Seat ends[2] = {all[first].second, all[last].second};
      if (std::abs(ends[1].slide) < std::abs(ends[0].slide)) std::swap(ends[0], ends[1]);
      for (const Seat& end : ends) {
        if (static_cast<int>(out.size()) >= count) break;
        if (out.empty() || std::abs(out.back().slide - end.slide) >= s.seat_separation_m - 1e-9)
          out.push_back(end);
      }
    }
    std::stable_sort(all.begin(), all.end(),
                     [](const auto& x, const auto& y) { return x.first < y.first; });
    for (const auto& [cost, seat] : all) {
      if (static_cast<int>(out.size()) >= count) break;
      if (std::any_of(out.begin(), out.end(), [&](const Seat& o) {
            return std::abs(o.slide - seat.slide) < s.seat_separation_m - 1e-9;
          }))
        continue;
      out.push_back(seat);
    }
    return Adjust::kDone;
  };
  auto apply_seat = [&](PoseCandidate& candidate, const Seat& seat) {
    Vector3 along = space.rim[candidate.rim].tangent;
    along.z() = 0.0;
    along.normalize();
    candidate.pose.translation() += seat.slide * along + Vector3(0, 0, -seat.clearance);
  };
  // The best seat only (used again after ICP).
  auto adjust = [&](PoseCandidate& candidate) -> Adjust {
    std::vector<Seat> best;
    const Adjust status = seats(candidate, 1, best);
    if (status == Adjust::kDone) apply_seat(candidate, best.front());
    return status;
  };
  // The heuristics on the best seats in turn: the first that passes is the candidate's pose.
  // With seat_tries 1 this is the paper's single seated pose; more tries let a stone that would
  // sit unsupported in the lowest gap take the next seat along the rim.
  auto heuristics_verdict = [&](PoseCandidate& candidate) -> Verdict {
    const StoneAttributes& a = attributes[candidate.stone];
    const RimPoint& rim = space.rim[candidate.rim];
    std::vector<Seat> options;
    switch (seats(candidate, std::max(1, s.seat_tries), options)) {
      case Adjust::kTooFarOut:
        return kTooFarOut;
      case Adjust::kNoSeat:
        return kNoSeat;
      case Adjust::kDone:
        break;
    }
    const Transform pushed = candidate.pose;
    Verdict first = kPass;
    for (std::size_t k = 0; k < options.size(); ++k) {
      candidate.pose = pushed;
      apply_seat(candidate, options[k]);
      const Verdict v = checks.verdict(a, candidate.pose, rim);
      if (v == kPass) return kPass;
      if (k == 0) first = v;
    }
    candidate.pose = pushed;
    apply_seat(candidate, options.front());
    return first;
  };
  std::vector<char> verdicts(poses.size(), kPass);
  detail::parallel_for(poses.size(), s.threads,
                       [&](std::size_t i) { verdicts[i] = heuristics_verdict(poses[i]); });
  std::vector<PoseCandidate> survivors;
  // A place that failed on the machine (the held stone met an obstacle there) is not proposed
  // again: the same plan would only repeat the contact.
  const auto avoided = [&](const PoseCandidate& candidate) {
    const Vector3 at = candidate.pose.translation();
    return std::any_of(avoid_positions.begin(), avoid_positions.end(),
                       [&](const Vector3& p) { return (at - p).norm() < s.avoid_radius_m; }) ||
           std::any_of(avoid_for_stone.begin(), avoid_for_stone.end(), [&](const StoneAvoid& a) {
             return a.stone == candidate.stone && (at - a.position).norm() < s.avoid_radius_m;
           });
  };
  std::size_t avoided_count = 0;
  for (std::size_t i = 0; i < poses.size(); ++i) {
    if (verdicts[i] != kPass)
      ++result.rejections[kVerdictNames[int(verdicts[i])]];
    else if (avoided(poses[i]))
      ++avoided_count;
    else
      survivors.push_back(poses[i]);
  }
  if (avoided_count > 0) result.rejections["avoided"] += avoided_count;
  if (spdlog::should_log(spdlog::level::debug)) {
    // Why a stone is never placed: its poses' verdicts, stone by stone.
    std::map<std::size_t, std::map<std::string, std::size_t>> per_stone;
    for (std::size_t i = 0; i < poses.size(); ++i)
      ++per_stone[poses[i].stone][kVerdictNames[int(verdicts[i])]];
    for (const auto& [stone, counts] : per_stone) {
      std::string text;
      for (const auto& [name, count] : counts) text += fmt::format(" {}={}", name, count);
      spdlog::debug("heuristics: {}:{}", attributes[stone].stone->id, text);
    }
  }
  stage("heuristics", survivors.size());
  if (survivors.empty()) {
    result.status = PlanStatus::kAllRejected;
    result.reason = "every pose failed the stability or fit heuristics";
    return result;
  }
  // Cheap before expensive (not in the paper, which refines every survivor): rank the survivors
  // by the score of their seated pose and refine only the best max_icp_candidates, first at
  // most max_icp_per_stone of each stone so that the physics stage still sees several stones.
  // When every candidate of a round fails the physics, the next ones follow (next_chunk below,
  // at most physics_rounds rounds): a step that would otherwise end the wall looks further down
  // the ranking, while a step that succeeds in its first round is unchanged.
  std::vector<double> prescore;
  const bool prerank = static_cast<int>(survivors.size()) > s.max_icp_candidates;
  if (prerank) {
    prescore.resize(survivors.size());
    detail::parallel_for(survivors.size(), s.threads, [&](std::size_t i) {
      CandidateMetrics m;
      checks.score(attributes[survivors[i].stone], survivors[i].pose,
                   space.rim[survivors[i].rim].side, space.band_base_z, m);
      prescore[i] = m.score;
    });
  }
  std::vector<std::size_t> order(survivors.size());
  std::iota(order.begin(), order.end(), std::size_t{0});
  if (prerank)
    std::stable_sort(order.begin(), order.end(),
                     [&](std::size_t x, std::size_t y) { return prescore[x] < prescore[y]; });
  std::vector<char> taken(survivors.size(), 0);
  // The next max_icp_candidates survivors not refined yet: first the best few of every stone;
  // if that leaves room (few stones available), the next best of any stone fill it, so a small
  // inventory is not starved.
  auto next_chunk = [&]() {
    std::vector<std::size_t> kept;
    std::map<std::size_t, int> per_stone;
    for (auto i : order) {
      if (static_cast<int>(kept.size()) >= s.max_icp_candidates) break;
      if (taken[i] || per_stone[survivors[i].stone] >= s.max_icp_per_stone) continue;
      ++per_stone[survivors[i].stone];
      kept.push_back(i);
      taken[i] = 1;
    }
    for (auto i : order) {
      if (static_cast<int>(kept.size()) >= s.max_icp_candidates) break;
      if (!taken[i]) kept.push_back(i), taken[i] = 1;
    }
    if (prerank)
      std::sort(kept.begin(), kept.end(),
                [&](std::size_t x, std::size_t y) { return prescore[x] < prescore[y]; });
    else
      std::sort(kept.begin(), kept.end());
    std::vector<PoseCandidate> chunk;
    for (auto i : kept) chunk.push_back(survivors[i]);
    return chunk;
  };

  // --- ICP refinement against the surroundings and the goal surface ------------------------------
  auto refine = [&](std::vector<PoseCandidate>& chunk) {
    detail::parallel_for(chunk.size(), s.threads, [&](std::size_t i) {
      auto& candidate = chunk[i];
      const StoneAttributes& a = attributes[candidate.stone];
      const Vector3 centre = candidate.pose.translation();
      const double reach = a.hull.radius_about(Vector3::Zero()) + 0.1;
      std::vector<Vector3> target_points, target_normals, source_points, source_normals;
      for (std::size_t k = 0; k < space.boundary_points.size(); ++k) {
        if ((space.boundary_points[k] - centre).squaredNorm() > reach * reach) continue;
        target_points.push_back(space.boundary_points[k]);
        target_normals.push_back(space.boundary_normals[k]);
      }
      for (std::size_t k = 0; k < a.samples.size(); k += 2) {
        source_points.push_back(candidate.pose * a.samples[k]);
        source_normals.push_back(candidate.pose.linear() * a.sample_normals[k]);
      }
      const auto icp =
          detail::point_to_plane_icp(source_points, source_normals, target_points, target_normals,
                                     s.icp_max_correspondence_m, s.icp_iterations);
      if (!icp.converged || icp.inlier_fraction < s.min_icp_inlier_fraction) {
        candidate.alive = false;
        candidate.icp_fitness = -1.0;  // marks "ICP failed" for the rejection count
        return;
      }
      // ICP may pull the stone into its neighbours: re-adjust (push in, slide, lower) the
      // refined pose; if it still overlaps, keep the adjusted pre-ICP pose, which passed the
      // heuristics.
      PoseCandidate refined = candidate;
      refined.pose = icp.target_T_source * candidate.pose;
      auto acceptable = [&](const Transform& pose) {
        return penetration_of(a, pose) <= s.max_penetration_m && protrusion_ok(a, pose) == kPass &&
               !checks.blocks_opposite_face(a, pose) && supported(a, pose);
      };
      if (adjust(refined) == Adjust::kDone && acceptable(refined.pose)) {
        candidate.pose = refined.pose;
      } else if (!acceptable(candidate.pose)) {
        candidate.alive = false;
        return;
      }
      candidate.icp_fitness = icp.fitness_m2;
    });
    std::vector<PoseCandidate> refined;
    for (auto& c : chunk) {
      if (c.alive)
        refined.push_back(c);
      else
        ++result.rejections[c.icp_fitness < 0.0 ? "icp_failed" : "icp_fit"];
    }
    // Sorted by ICP score.
    std::stable_sort(refined.begin(), refined.end(),
                     [](const auto& a, const auto& b) { return a.icp_fitness < b.icp_fitness; });
    return refined;
  };

  std::map<std::string, int> disturbed_by;  // placed stone id -> candidates that moved it
  // --- physics validation with ODE, in parallel
  // ---------------------------------------------------
  const PhysicsBaseline& baseline = physics_baseline(baseline_cache, measured_placed);
  const std::span<const physics::PlacedStone> placed = baseline.placed;
  const physics::SettleScene scene(terrain_, placed, 3);
  auto simulate = [&](std::vector<PoseCandidate>& shortlist, std::vector<char>& reseated) {
    std::vector<physics::SettleResult> settled(shortlist.size());
    reseated.assign(shortlist.size(), 0);
    detail::parallel_for(shortlist.size(), s.threads, [&](std::size_t i) {
      auto& candidate = shortlist[i];
      const auto& a = attributes[candidate.stone];
      settled[i] = scene.validate(*a.stone, a.hull, candidate.pose, s.settle);
      // Seating by physics (not in the paper): a stone that came to rest beyond the movement
      // limits without disturbing the wall found a seat of its own, a little away from the
      // planned one. That rest pose is a new candidate: if it passes the fit checks
      // (protrusion, penetration) it is validated again from scratch, with the same limits; the
      // machine then places it at that pose.
      const auto& first = settled[i];
      if (!s.reseat_in_physics || first.status != physics::SettleStatus::kMovedTooFar ||
          !first.came_to_rest || first.candidate_translation_m > s.max_reseat_translation_m ||
          first.candidate_rotation_rad > s.max_reseat_rotation_rad ||
          first.max_placed_translation_m > s.settle.max_placed_translation_m)
        return;
      const Transform seat = first.settled_site_T_candidate;
      if (checks.protrusion_verdict(a, seat) != kPass || checks.blocks_opposite_face(a, seat) ||
          penetration_of(a, seat) > s.max_penetration_m)
        return;
      auto second = scene.validate(*a.stone, a.hull, seat, s.settle);
      if (second.status != physics::SettleStatus::kStable) return;
      candidate.pose = seat;
      settled[i] = std::move(second);
      reseated[i] = 1;
    });
    return settled;
  };

  // --- scoring ---------------------------------------------------------------------------------
  auto score = [&](const PoseCandidate& c, const Transform& pose, CandidateMetrics& metrics) {
    checks.score(attributes[c.stone], pose, space.rim[c.rim].side, space.band_base_z, metrics);
  };

  // --- acceptance checks on the stable candidates (not in the paper) ---------------------------
  // Robustness: a placement that is stable only where the planner put it fails on the machine,
  // which sets stones down a centimetre off; the candidate must also come to rest from four
  // shifted, slightly lifted starts. Whole wall: the settle validation sees the candidate's
  // neighbours only, with the ring beyond them held fixed, so a placement can still leave a
  // stone further away on the point of falling; the candidate, at its settled pose, is
  // simulated with every placed stone dynamic, as the report's final stability check does, and
  // must not move a stone (one that stands still without it) more than
  // whole_wall_max_translation_m. Both run lazily, best score first, and inside the rounds: a
  // round whose stable candidates all fail them lets the next round try (before, the step
  // ended there: paper-wall seed 1 stopped at 16 stones with one stable candidate rejected).
  std::size_t robust_checked = 0, whole_wall_checked = 0;
  // The share of the last robust() call's starts that came to rest.
  double last_stable_share = 1.0;
  auto robust = [&](const Placement& candidate) {
    last_stable_share = 1.0;
    if (s.robust_offset_m <= 0.0) return true;
    const double d = s.robust_offset_m;
    const auto& a = attributes[candidate.stone_index];
    std::vector<Transform> starts;
    // Around the pose the machine lets the stone go at (the planned one, which the settle
    // validation dropped the stone from), not the settled one: the 6-stone simulate's stone_000
    // settled 3.4 deg from its planned pose in the model, and from every start around the planned
    // pose it tipped 27-30 deg, as the real stone released there did.
    const Transform& release = candidate.site_T_stone;
    for (const Vector3& shift :
         {Vector3{d, 0, 0}, Vector3{-d, 0, 0}, Vector3{0, d, 0}, Vector3{0, -d, 0}}) {
      starts.push_back(release);
      starts.back().translation() += shift;
    }
    if (s.robust_tilt_rad > 0.0) {
      // Tilted about the centre of mass, so that the stone turns in place.
      const Vector3 centre = release * a.stone->mass_properties.center_of_mass;
      for (const Vector3& axis : {Vector3(Vector3::UnitX()), Vector3(Vector3::UnitY())})
        for (const double sign : {1.0, -1.0}) {
          const Eigen::Matrix3d turn =
              Eigen::AngleAxisd(sign * s.robust_tilt_rad, axis).toRotationMatrix();
          Transform start = release;
          start.linear() = turn * start.linear();
          start.translation() = centre + turn * (start.translation() - centre);
          starts.push_back(start);
        }
    }
    physics::SettleParameters shifted = s.settle;
    shifted.drop_height_m = s.settle.drop_height_m + s.robust_drop_m;
    std::vector<physics::SettleResult> outcomes(starts.size());
    detail::parallel_for(starts.size(), s.threads, [&](std::size_t i) {
      outcomes[i] = scene.validate(*a.stone, a.hull, starts[i], shifted);
    });
    if (spdlog::should_log(spdlog::level::debug)) {
      std::string verdicts;
      for (const auto& o : outcomes)
        verdicts += fmt::format(" {} ({:.3f} m / {:.1f} deg)", physics::to_string(o.status),
                                o.candidate_translation_m, o.candidate_rotation_rad * 180.0 / M_PI);
      spdlog::debug("robustness of {} at ({:.2f}, {:.2f}, {:.2f}):{}", a.stone->id,
                    release.translation().x(), release.translation().y(), release.translation().z(),
                    verdicts);
    }
    ++robust_checked;
    const auto is_stable = [](const physics::SettleResult& o) {
      return o.status == physics::SettleStatus::kStable;
    };
    last_stable_share = double(std::count_if(outcomes.begin(), outcomes.end(), is_stable)) /
                        double(outcomes.size());
    const bool ok = std::all_of(outcomes.begin(), outcomes.end(), is_stable);
    const bool shifts_ok = std::all_of(outcomes.begin(), outcomes.begin() + 4, is_stable);
    if (!ok) ++result.rejections[shifts_ok ? "robustness_failed_tilted" : "robustness_failed"];
    return ok;
  };
  const bool whole_wall_on = s.whole_wall_check_s > 0.0 && !placed.empty();
  std::vector<physics::PlacedStone> whole_wall;  // the placed stones and the candidate
  if (whole_wall_on) {
    whole_wall.assign(placed.begin(), placed.end());
    whole_wall.emplace_back();
  }
  auto keeps_wall_standing = [&](const Placement& candidate) {
    if (!whole_wall_on) return true;
    whole_wall.back() = {attributes[candidate.stone_index].stone, candidate.settled_site_T_stone};
    // Every stone dynamic, those the reconciliation held fixed too: a held stone is one the
    // model cannot hold up where the rescan saw it, but the real one is only as firm as its real
    // supports. Held static here (tried in session 34), the 40-stone simulate went on past its
    // 17th stone to 30 on towers over held stones, and 13 of them fell in the real wall. Held
    // static only for candidates clear of every held stone (session 36), it changed nothing: at
    // the step the 40-stone run ends on, each candidate touched one of the 9 held of 17.
    const bool late_check = s.whole_wall_max_late_translation_m > 0.0;
    const auto check =
        check_stability(terrain_, whole_wall, s.whole_wall_check_s, s.whole_wall_max_translation_m,
                        s.settle.world, false, late_check ? s.whole_wall_late_window_s : 0.0);
    ++whole_wall_checked;
    bool moves_wall = check.stones.back().translation_m > s.whole_wall_max_translation_m;
    for (std::size_t k = 0; k < placed.size() && !moves_wall; ++k)
      moves_wall = !baseline.moving_anyway[k] &&
                   check.stones[k].translation_m > s.whole_wall_max_translation_m;
    if (moves_wall) {
      ++result.rejections["whole_wall_moved"];
      return false;
    }
    // Only the candidate's own late motion: a wall stone creeping anyway is not its doing.
    if (late_check &&
        check.stones.back().late_translation_m > s.whole_wall_max_late_translation_m) {
      ++result.rejections["whole_wall_still_moving"];
      return false;
    }
    return true;
  };
  auto by_score = [](const Placement& a, const Placement& b) {
    return a.metrics.score < b.metrics.score;
  };
  std::vector<Placement> alternatives;  // stable, passed or not checked, best score first
  std::vector<Placement> fragile;       // stable only where planned
  std::vector<double> fragile_share;    // ... and the share of their robustness starts at rest
  std::optional<Placement> accepted;
  bool accepted_robust = false;
  // No round's stable candidate is robust: the most robust fragile one (the largest share of
  // its starts at rest, at least robust_min_stable_share; then the best score) that keeps the
  // wall standing is placed all the same (the wall would end here otherwise), unless
  // robust_required. Those that move the wall are dropped. Only after every round: a fragile
  // first round's best was placed before the next round's robust candidates were looked at.
  std::size_t fragile_refused = 0;
  auto fall_back_to_fragile = [&]() {
    if (s.robust_required) return;
    std::vector<std::size_t> order(fragile.size());
    for (std::size_t i = 0; i < order.size(); ++i) order[i] = i;
    std::stable_sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) {
      if (fragile_share[a] != fragile_share[b]) return fragile_share[a] > fragile_share[b];
      return fragile[a].metrics.score < fragile[b].metrics.score;
    });
    std::vector<Placement> kept;
    for (std::size_t i : order) {
      Placement& candidate = fragile[i];
      if (fragile_share[i] + 1e-9 < s.robust_min_stable_share) {
        ++fragile_refused;
        ++result.rejections["robustness_share_too_low"];
        continue;
      }
      if (!accepted && keeps_wall_standing(candidate))
        accepted = std::move(candidate);
      else if (accepted)
        kept.push_back(std::move(candidate));
    }
    fragile = std::move(kept);
    fragile_share.clear();
  };
  std::size_t stable_count = 0;

  // --- rounds: refine a chunk, simulate its best max_physics_candidates, until one is accepted -
  std::size_t preranked_count = 0, icp_count = 0, physics_count = 0, reseated_count = 0;
  int rounds = 0;
  std::vector<PoseCandidate> pending;  // refined, best ICP score first, not simulated yet
  std::vector<PoseCandidate> simulated;
  bool chunks_left = true;
  while (rounds < std::max(1, s.physics_rounds)) {
    ++rounds;
    // Every round refines a new chunk; what a round left of the earlier chunks competes with it
    // by ICP score.
    if (chunks_left) {
      auto chunk = next_chunk();
      chunks_left = !chunk.empty();
      preranked_count += chunk.size();
      auto refined = refine(chunk);
      icp_count += refined.size();
      pending.insert(pending.end(), refined.begin(), refined.end());
      std::stable_sort(pending.begin(), pending.end(),
                       [](const auto& a, const auto& b) { return a.icp_fitness < b.icp_fitness; });
    }
    // The shortlist drops near-duplicates (same stone, nearly the same pose) to keep variety.
    std::vector<PoseCandidate> shortlist, rest;
    for (const auto& c : pending) {
      auto same = [&](const PoseCandidate& o) {
        return o.stone == c.stone && (o.pose.translation() - c.pose.translation()).norm() < 0.05 &&
               model::rotation_angle_between(o.pose, c.pose) < 5.0 * M_PI / 180.0;
      };
      if (std::any_of(shortlist.begin(), shortlist.end(), same) ||
          std::any_of(simulated.begin(), simulated.end(), same))
        continue;
      (static_cast<int>(shortlist.size()) < s.max_physics_candidates ? shortlist : rest)
          .push_back(c);
    }
    pending = std::move(rest);
    if (shortlist.empty()) {
      if (!chunks_left) break;
      continue;
    }
    physics_count += shortlist.size();
    std::vector<char> reseated;
    const auto settled = simulate(shortlist, reseated);
    std::vector<Placement> stable_now;
    for (std::size_t i = 0; i < shortlist.size(); ++i) {
      reseated_count += reseated[i];
      simulated.push_back(shortlist[i]);
      if (settled[i].status != physics::SettleStatus::kStable) {
        ++result.rejections[std::string("physics_") + physics::to_string(settled[i].status)];
        if (settled[i].status == physics::SettleStatus::kDisturbedPlaced)
          ++disturbed_by[settled[i].most_disturbed_id];
        continue;
      }
      const auto& c = shortlist[i];
      Placement placement;
      placement.stone_index = c.stone;
      placement.stone_id = attributes[c.stone].stone->id;
      placement.site_T_stone = c.pose;
      placement.settled_site_T_stone = settled[i].settled_site_T_candidate;
      placement.rim_index = c.rim;
      placement.metrics.icp_fitness_m2 = c.icp_fitness;
      placement.metrics.settle = settled[i].status;
      score(c, placement.settled_site_T_stone, placement.metrics);
      stable_now.push_back(placement);
    }
    stable_count += stable_now.size();
    std::stable_sort(stable_now.begin(), stable_now.end(), by_score);
    for (std::size_t k = 0; k < stable_now.size(); ++k) {
      Placement& candidate = stable_now[k];
      if (!robust(candidate)) {
        fragile.push_back(std::move(candidate));
        fragile_share.push_back(last_stable_share);
        continue;
      }
      if (!keeps_wall_standing(candidate)) continue;
      accepted = std::move(candidate);
      accepted_robust = true;
      // The rest of this round's stable candidates are the alternatives (not checked).
      for (std::size_t j = k + 1; j < stable_now.size(); ++j)
        alternatives.push_back(std::move(stable_now[j]));
      break;
    }
    if (accepted || (!chunks_left && pending.empty())) break;
  }
  const bool had_fragile = !fragile.empty();
  if (!accepted && had_fragile) fall_back_to_fragile();
  stage("preranked", preranked_count);
  stage("icp", icp_count);
  stage("physics_input", physics_count);
  if (s.reconcile_as_built_s > 0.0) {
    stage("reconcile_mm", static_cast<std::size_t>(std::lround(baseline.max_reconcile_m * 1e3)));
    stage("reconcile_held", baseline.held_fixed);
    if (s.reconcile_hold_still_moving_m > 0.0)
      stage("reconcile_held_moving", baseline.held_still_moving);
  }
  stage("physics_rounds", static_cast<std::size_t>(rounds));
  stage("reseated", reseated_count);
  stage("stable", stable_count);
  if (s.robust_offset_m > 0.0) stage("robust_checked", robust_checked);
  if (icp_count == 0) {
    result.status = PlanStatus::kAllRejected;
    result.reason =
        "no pose survived ICP refinement within the penetration and protrusion tolerances";
    return result;
  }
  if (stable_count == 0) {
    // Why, so that a run that stops here can be diagnosed from its log: the verdicts, and the
    // placed stones the candidates disturbed (one stone that moves by itself in the validation
    // world makes every candidate near it fail).
    std::string why;
    for (const auto& [name, count] : result.rejections)
      if (name.rfind("physics_", 0) == 0)
        why += (why.empty() ? "" : ", ") + std::to_string(count) + " " + name.substr(8);
    std::string by;
    for (const auto& [id, count] : disturbed_by)
      by += (by.empty() ? "" : ", ") + id + " x" + std::to_string(count);
    result.status = PlanStatus::kAllUnstable;
    result.reason = "every candidate failed the physics validation (" + why + ")" +
                    (by.empty() ? "" : "; placed stones disturbed: " + by);
    return result;
  }
  if (s.robust_offset_m > 0.0) stage("robust", accepted_robust ? 1 : 0);
  if (whole_wall_on) stage("whole_wall_checked", whole_wall_checked);
  if (!accepted) {
    result.status = PlanStatus::kAllUnstable;
    // Each stable candidate failed one of the acceptance checks: say which, and how many of
    // each (a 40-stone simulate stopped on "every stable candidate rolled off" where the
    // candidates that did come to rest from every start had all moved the wall).
    auto rejected = [&](const char* name) {
      const auto found = result.rejections.find(name);
      return found == result.rejections.end() ? std::size_t{0} : found->second;
    };
    const std::size_t moved = rejected("whole_wall_moved");
    const std::size_t still_moving = rejected("whole_wall_still_moving");
    const std::size_t rolled =
        stable_count - std::min(stable_count, moved + still_moving + fragile_refused);
    std::string counts;
    auto add = [&](std::size_t n, const std::string& what) {
      if (n > 0) counts += fmt::format("{}{} {}", counts.empty() ? "" : ", ", n, what);
    };
    add(moved, "moved the wall in the whole-wall check");
    add(still_moving, "still moved at the end of the whole-wall check");
    add(fragile_refused,
        fmt::format("came to rest from fewer than {} % of their shifted and tilted starts",
                    std::lround(100 * s.robust_min_stable_share)));
    add(rolled, "rolled off from a start a little off its pose");
    result.reason =
        !had_fragile ? (still_moving == 0 ? "every stable candidate moved the wall in the "
                                            "whole-wall check"
                                          : fmt::format("every stable candidate moved the wall in "
                                                        "the whole-wall check ({} of them still "
                                                        "moved at its end)",
                                                        still_moving))
                     : "no stable candidate passed both the robustness and the "
                       "whole-wall checks";
    if (had_fragile && !counts.empty()) result.reason += " (" + counts + ")";
    return result;
  }
  // The accepted one first, then the other stable ones as alternatives (the supervised mode
  // offers them), best score first.
  alternatives.insert(alternatives.end(), std::make_move_iterator(fragile.begin()),
                      std::make_move_iterator(fragile.end()));
  std::stable_sort(alternatives.begin(), alternatives.end(), by_score);
  result.ranked.push_back(std::move(*accepted));
  result.ranked.insert(result.ranked.end(), std::make_move_iterator(alternatives.begin()),
                       std::make_move_iterator(alternatives.end()));
  result.status = PlanStatus::kPlaced;
  return result;
}

PoseCheck PlacementPlanner::check_pose(const std::vector<StoneAttributes>& attributes,
                                       std::size_t stone, const Transform& site_T_stone,
                                       std::span<const physics::PlacedStone> placed) const {
  DRYSTONE_DEMAND(stone < attributes.size(), "check_pose: stone index out of range");
  const auto& s = settings_;
  const SurfaceMap surface(wall_, terrain_, placed, s.search.surface_cell_m, 0.6);
  std::vector<std::size_t> every_stone(attributes.size());
  for (std::size_t i = 0; i < every_stone.size(); ++i) every_stone[i] = i;
  const SurfaceMap rim_surface = surface.closed(rim_closing_radius(attributes, every_stone));
  const SearchSpace space = build_search_space(wall_, rim_surface, s.search, s.fpfh_radius_m);
  // The rim point the pose belongs to: on the face nearer to the stone's centre, at its u.
  const WallCoordinates w = wall_.to_wall(site_T_stone.translation());
  const int side = w.s >= 0.0 ? 0 : 1;
  std::size_t nearest = 0;
  double best = 1e300;
  for (std::size_t i = 0; i < space.rim.size(); ++i) {
    if (space.rim[i].side != side) continue;
    if (const double du = std::abs(space.rim[i].u - w.u); du < best) best = du, nearest = i;
  }
  const PoseChecks checks{wall_, surface, s};
  PoseCheck check;
  check.verdict =
      kVerdictNames[int(checks.verdict(attributes[stone], site_T_stone, space.rim[nearest]))];
  check.rim = space.rim[nearest];
  check.penetration_m = checks.penetration_of(attributes[stone], site_T_stone);
  check.protrusion_m = checks.protrusion_of(attributes[stone], site_T_stone);
  checks.score(attributes[stone], site_T_stone, side, space.band_base_z, check.metrics);
  return check;
}

}  // namespace drystone::planner
