#include "drystone/planner/motion_planner.hpp"

#include <fmt/format.h>
#include <ompl/base/MotionValidator.h>
#include <ompl/base/PlannerTerminationCondition.h>
#include <ompl/base/ProblemDefinition.h>
#include <ompl/base/ScopedState.h>
#include <ompl/base/SpaceInformation.h>
#include <ompl/base/StateValidityChecker.h>
#include <ompl/base/spaces/RealVectorStateSpace.h>
#include <ompl/base/terminationconditions/IterationTerminationCondition.h>
#include <ompl/geometric/PathGeometric.h>
#include <ompl/geometric/planners/rrt/RRTConnect.h>
#include <ompl/util/Console.h>
#include <ompl/util/RandomNumbers.h>

#include <algorithm>
#include <cmath>
#include <mutex>
#include <random>

namespace drystone::planner {
namespace {

namespace ob = ompl::base;
namespace og = ompl::geometric;
using model::JointVector;
using model::kJointCount;
using model::Transform;
using model::Vector3;

constexpr std::size_t N = kJointCount;

double time_distance(const JointVector& a, const JointVector& b, const model::JointLimits& limits) {
  double sum = 0.0;
  for (std::size_t i = 0; i < N; ++i) {
    const double d = (a[i] - b[i]) / limits[i].max_velocity;
    sum += d * d;
  }
  return std::sqrt(sum);
}

JointVector lerp(const JointVector& a, const JointVector& b, double t) {
  JointVector out{};
  for (std::size_t i = 0; i < N; ++i) out[i] = a[i] + t * (b[i] - a[i]);
  return out;
}

bool finite(const JointVector& q) {
  return std::all_of(q.begin(), q.end(), [](double v) { return std::isfinite(v); });
}

ArmQuery at(const ArmQuery& context, const JointVector& q) {
  ArmQuery out = context;
  out.q = q;
  return out;
}

/// Straight joint-space motion, checked every `step` of machine travel (end point included).
bool motion_valid(const PlanningScene& scene, const ArmQuery& context, const JointVector& a,
                  const JointVector& b, double step) {
  const double travel = scene.travel_bound(a, b, context.carried.has_value());
  const auto n = static_cast<std::size_t>(std::ceil(travel / step));
  for (std::size_t k = 1; k <= std::max<std::size_t>(n, 1); ++k)
    if (!scene.valid(at(context, lerp(a, b, double(k) / double(std::max<std::size_t>(n, 1))))))
      return false;
  return true;
}

// ---- OMPL glue: states are time-scaled joints x_i = q_i / v_max,i -------------------------------

struct Scaling {
  JointVector v{};
  JointVector to_q(const ob::State* s) const {
    const auto* r = s->as<ob::RealVectorStateSpace::StateType>();
    JointVector q{};
    for (std::size_t i = 0; i < N; ++i) q[i] = r->values[i] * v[i];
    return q;
  }
  void from_q(const JointVector& q, ob::State* s) const {
    auto* r = s->as<ob::RealVectorStateSpace::StateType>();
    for (std::size_t i = 0; i < N; ++i) r->values[i] = q[i] / v[i];
  }
};

class Checker : public ob::StateValidityChecker {
 public:
  Checker(const ob::SpaceInformationPtr& si, const PlanningScene& scene, ArmQuery context,
          Scaling scaling)
      : ob::StateValidityChecker(si),
        scene_(scene),
        context_(std::move(context)),
        scaling_(scaling) {}
  bool isValid(const ob::State* state) const override {
    return scene_.valid(at(context_, scaling_.to_q(state)));
  }

 private:
  const PlanningScene& scene_;
  ArmQuery context_;
  Scaling scaling_;
};

class DenseMotionValidator : public ob::MotionValidator {
 public:
  DenseMotionValidator(const ob::SpaceInformationPtr& si, const PlanningScene& scene,
                       ArmQuery context, Scaling scaling, double step)
      : ob::MotionValidator(si),
        scene_(scene),
        context_(std::move(context)),
        scaling_(scaling),
        step_(step) {}

  bool checkMotion(const ob::State* s1, const ob::State* s2) const override {
    const JointVector a = scaling_.to_q(s1), b = scaling_.to_q(s2);
    if (motion_valid(scene_, context_, a, b, step_)) {
      ++valid_;
      return true;
    }
    ++invalid_;
    return false;
  }

  bool checkMotion(const ob::State* s1, const ob::State* s2,
                   std::pair<ob::State*, double>& last_valid) const override {
    const JointVector a = scaling_.to_q(s1), b = scaling_.to_q(s2);
    const double travel = scene_.travel_bound(a, b, context_.carried.has_value());
    const auto n = std::max<std::size_t>(1, static_cast<std::size_t>(std::ceil(travel / step_)));
    for (std::size_t k = 1; k <= n; ++k) {
      const double t = double(k) / double(n);
      if (!scene_.valid(at(context_, lerp(a, b, t)))) {
        const double good = double(k - 1) / double(n);
        if (last_valid.first != nullptr) scaling_.from_q(lerp(a, b, good), last_valid.first);
        last_valid.second = good;
        ++invalid_;
        return false;
      }
    }
    ++valid_;
    return true;
  }

 private:
  const PlanningScene& scene_;
  ArmQuery context_;
  Scaling scaling_;
  double step_;
};

std::mutex& ompl_mutex() {
  static std::mutex m;
  return m;
}

// ---- time scaling -----------------------------------------------------------------------------

void trapezoid(double length, double v, double a, double t, double& s, double& sd, double& sdd) {
  if (length <= 0.0 || v <= 0.0 || a <= 0.0) {
    s = 0.0;
    sd = 0.0;
    sdd = 0.0;
    return;
  }
  double ta = v / a;
  double cruise = length - v * ta;
  if (cruise < 0.0) {  // triangle
    v = std::sqrt(a * length);
    ta = v / a;
    cruise = 0.0;
  }
  const double tc = cruise / v;
  const double total = 2.0 * ta + tc;
  t = std::clamp(t, 0.0, total);
  if (t < ta) {
    s = 0.5 * a * t * t;
    sd = a * t;
    sdd = a;
  } else if (t < ta + tc) {
    s = 0.5 * a * ta * ta + v * (t - ta);
    sd = v;
    sdd = 0.0;
  } else {
    const double r = total - t;
    s = length - 0.5 * a * r * r;
    sd = a * r;
    sdd = -a;
  }
  s = std::clamp(s, 0.0, length);
}

double trapezoid_duration(double length, double v, double a) {
  if (length <= 0.0 || v <= 0.0 || a <= 0.0) return 0.0;
  if (v * v / a >= length) return 2.0 * std::sqrt(length / a);
  return length / v + v / a;
}

/// Sets v_s, a_s and the duration of a segment from its spline's derivative bounds.
void scale_time(TrajectorySegment& seg, const model::JointLimits& limits,
                const MotionSettings& settings) {
  const auto& sp = seg.spline;
  JointVector d1{}, d2{};
  for (std::size_t k = 0; k + 1 < sp.s.size(); ++k) {
    const double h = sp.s[k + 1] - sp.s[k];
    for (std::size_t i = 0; i < N; ++i) {
      const double b = sp.b[k][i], c = sp.c[k][i], d = sp.d[k][i];
      auto dq = [&](double t) { return std::abs(b + 2.0 * c * t + 3.0 * d * t * t); };
      double m = std::max(dq(0.0), dq(h));
      if (std::abs(d) > 1e-15) {
        const double ts = -c / (3.0 * d);
        if (ts > 0.0 && ts < h) m = std::max(m, dq(ts));
      }
      d1[i] = std::max(d1[i], m);
      d2[i] = std::max({d2[i], std::abs(2.0 * c), std::abs(2.0 * c + 6.0 * d * h)});
    }
  }
  double v = std::numeric_limits<double>::infinity(), a = std::numeric_limits<double>::infinity();
  for (std::size_t i = 0; i < N; ++i) {
    const double vmax = settings.velocity_scale * limits[i].max_velocity;
    const double amax = settings.acceleration_scale * limits[i].max_acceleration;
    const bool curved = d2[i] > 1e-12;
    if (d1[i] > 1e-12) {
      v = std::min(v, vmax / d1[i]);
      a = std::min(a, (curved ? 0.5 : 1.0) * amax / d1[i]);
    }
    if (curved) v = std::min(v, std::sqrt(0.5 * amax / d2[i]));
  }
  if (!std::isfinite(v) || !std::isfinite(a)) {
    v = 0.0;
    a = 0.0;
  }
  seg.v_s = v;
  seg.a_s = a;
  seg.duration = trapezoid_duration(sp.length(), v, a);
}

std::vector<JointVector> shortcut(const PlanningScene& scene, const ArmQuery& context,
                                  std::vector<JointVector> path, const MotionSettings& settings) {
  std::mt19937 rng(settings.seed);
  for (unsigned attempt = 0; attempt < settings.shortcut_attempts && path.size() > 2; ++attempt) {
    std::uniform_int_distribution<std::size_t> pick(0, path.size() - 1);
    std::size_t i = pick(rng), j = pick(rng);
    if (i > j) std::swap(i, j);
    if (j < i + 2) continue;
    if (motion_valid(scene, context, path[i], path[j], settings.check_step_m))
      path.erase(path.begin() + std::ptrdiff_t(i) + 1, path.begin() + std::ptrdiff_t(j));
  }
  // Greedy pass: from each kept waypoint jump to the farthest one reachable in a straight line.
  std::vector<JointVector> out{path.front()};
  std::size_t i = 0;
  while (i + 1 < path.size()) {
    std::size_t j = path.size() - 1;
    while (j > i + 1 && !motion_valid(scene, context, path[i], path[j], settings.check_step_m)) --j;
    out.push_back(path[j]);
    i = j;
  }
  return out;
}

}  // namespace

const char* to_string(MotionStatus status) {
  switch (status) {
    case MotionStatus::kExact:
      return "exact";
    case MotionStatus::kApproximate:
      return "approximate";
    case MotionStatus::kTimeout:
      return "timeout";
    case MotionStatus::kInfeasible:
      return "infeasible";
    case MotionStatus::kInvalidStart:
      return "invalid_start";
    case MotionStatus::kInvalidGoal:
      return "invalid_goal";
    case MotionStatus::kInvalidInput:
      return "invalid_input";
  }
  return "unknown";
}

// ---- JointSpline
// ----------------------------------------------------------------------------------

JointSpline JointSpline::fit(std::vector<JointVector> points, const model::JointLimits& limits) {
  JointSpline sp;
  for (const auto& p : points)
    if (sp.points.empty() || time_distance(sp.points.back(), p, limits) > 1e-12)
      sp.points.push_back(p);
  const std::size_t n = sp.points.size();
  sp.s.assign(n, 0.0);
  for (std::size_t k = 1; k < n; ++k)
    sp.s[k] = sp.s[k - 1] + time_distance(sp.points[k - 1], sp.points[k], limits);
  if (n < 2) return sp;
  const std::size_t m = n - 1;  // intervals
  sp.b.assign(m, JointVector{});
  sp.c.assign(m, JointVector{});
  sp.d.assign(m, JointVector{});
  std::vector<double> h(m);
  for (std::size_t k = 0; k < m; ++k) h[k] = sp.s[k + 1] - sp.s[k];
  for (std::size_t i = 0; i < N; ++i) {
    // Natural cubic spline: second derivatives M (M_0 = M_n = 0), tridiagonal solve.
    std::vector<double> M(n, 0.0);
    if (n > 2) {
      const std::size_t u = n - 2;
      std::vector<double> diag(u), upper(u), rhs(u);
      for (std::size_t k = 0; k < u; ++k) {
        diag[k] = 2.0 * (h[k] + h[k + 1]);
        upper[k] = h[k + 1];
        rhs[k] = 6.0 * ((sp.points[k + 2][i] - sp.points[k + 1][i]) / h[k + 1] -
                        (sp.points[k + 1][i] - sp.points[k][i]) / h[k]);
      }
      for (std::size_t k = 1; k < u; ++k) {  // Thomas algorithm (lower = h[k])
        const double w = h[k] / diag[k - 1];
        diag[k] -= w * upper[k - 1];
        rhs[k] -= w * rhs[k - 1];
      }
      std::vector<double> x(u);
      x[u - 1] = rhs[u - 1] / diag[u - 1];
      for (std::size_t k = u - 1; k-- > 0;) x[k] = (rhs[k] - upper[k] * x[k + 1]) / diag[k];
      for (std::size_t k = 0; k < u; ++k) M[k + 1] = x[k];
    }
    for (std::size_t k = 0; k < m; ++k) {
      const double y0 = sp.points[k][i], y1 = sp.points[k + 1][i];
      sp.b[k][i] = (y1 - y0) / h[k] - h[k] * (2.0 * M[k] + M[k + 1]) / 6.0;
      sp.c[k][i] = 0.5 * M[k];
      sp.d[k][i] = (M[k + 1] - M[k]) / (6.0 * h[k]);
    }
  }
  return sp;
}

void JointSpline::eval(double at, JointVector& q, JointVector& dq, JointVector& ddq) const {
  dq.fill(0.0);
  ddq.fill(0.0);
  if (points.empty()) {
    q.fill(0.0);
    return;
  }
  if (points.size() == 1) {
    q = points.front();
    return;
  }
  at = std::clamp(at, 0.0, s.back());
  std::size_t k = std::size_t(std::upper_bound(s.begin(), s.end(), at) - s.begin());
  k = std::clamp<std::size_t>(k, 1, s.size() - 1) - 1;
  const double t = at - s[k];
  for (std::size_t i = 0; i < N; ++i) {
    const double b0 = b[k][i], c0 = c[k][i], d0 = d[k][i];
    q[i] = points[k][i] + t * (b0 + t * (c0 + t * d0));
    dq[i] = b0 + t * (2.0 * c0 + 3.0 * d0 * t);
    ddq[i] = 2.0 * c0 + 6.0 * d0 * t;
  }
}

// ---- Trajectory
// -----------------------------------------------------------------------------------

TrajectorySample Trajectory::sample(double t) const {
  TrajectorySample out;
  out.t = t;
  if (segments.empty()) return out;
  std::size_t k = 0;
  while (k + 1 < segments.size() && t >= segments[k + 1].t0) ++k;
  const auto& seg = segments[k];
  out.segment = k;
  const double local = std::clamp(t - seg.t0, 0.0, seg.duration);
  double s = 0.0, sd = 0.0, sdd = 0.0;
  trapezoid(seg.spline.length(), seg.v_s, seg.a_s, local, s, sd, sdd);
  JointVector q{}, dq{}, ddq{};
  seg.spline.eval(s, q, dq, ddq);
  out.q = q;
  for (std::size_t i = 0; i < N; ++i) {
    out.qd[i] = dq[i] * sd;
    out.qdd[i] = ddq[i] * sd * sd + dq[i] * sdd;
  }
  const double f = seg.duration > 0.0 ? local / seg.duration : 1.0;
  out.opening = seg.opening0 + f * (seg.opening1 - seg.opening0);
  return out;
}

std::vector<TrajectorySample> Trajectory::samples(double dt) const {
  std::vector<TrajectorySample> out;
  const double total = duration();
  if (dt <= 0.0) dt = 0.1;
  for (double t = 0.0; t < total; t += dt) out.push_back(sample(t));
  out.push_back(sample(total));
  return out;
}

// ---- verification and segments
// --------------------------------------------------------------------

std::optional<double> first_invalid_time(const PlanningScene& scene,
                                         const TrajectorySegment& segment, double step_m,
                                         double margin, std::string* what) {
  ArmQuery context = segment.context;
  context.margin = margin;
  const auto report = [&](const JointVector& q, double t) -> std::optional<double> {
    const auto r = scene.check(at(context, q));
    if (!r.collision) return std::nullopt;
    if (what) *what = r.what;
    return t;
  };
  const auto& sp = segment.spline;
  if (sp.points.size() < 2 || segment.duration <= 0.0) {
    context.opening = std::max(segment.opening0, segment.opening1);
    return sp.points.empty() ? std::nullopt : report(sp.points.front(), segment.t0);
  }
  context.opening = segment.opening0;
  // Largest machine speed bound: sum_i r_i |dq_i/ds| s' <= v_s * sum_i r_i max|dq_i/ds|.
  const auto levers = scene.lever_arms(context.carried.has_value());
  double rate = 0.0;
  for (std::size_t k = 0; k + 1 < sp.s.size(); ++k) {
    const double h = sp.s[k + 1] - sp.s[k];
    double r_k = 0.0;
    for (std::size_t i = 0; i < N; ++i) {
      const double b = sp.b[k][i], c = sp.c[k][i], d = sp.d[k][i];
      double m = std::max(std::abs(b), std::abs(b + 2.0 * c * h + 3.0 * d * h * h));
      if (std::abs(d) > 1e-15) {
        const double ts = -c / (3.0 * d);
        if (ts > 0.0 && ts < h) m = std::max(m, std::abs(b + 2.0 * c * ts + 3.0 * d * ts * ts));
      }
      r_k += levers[i] * m;
    }
    rate = std::max(rate, r_k);
  }
  rate *= segment.v_s;
  const double dt = rate > 0.0 ? step_m / rate : segment.duration;
  Trajectory single;
  single.segments.push_back(segment);
  single.segments.back().t0 = 0.0;
  for (double t = 0.0;; t += dt) {
    const double tc = std::min(t, segment.duration);
    const auto sample = single.sample(tc);
    if (auto bad = report(sample.q, segment.t0 + tc)) return bad;
    if (tc >= segment.duration) break;
  }
  return std::nullopt;
}

bool make_segments(const PlanningScene& scene, const std::vector<JointVector>& waypoints,
                   const ArmQuery& context, const std::string& name, const MotionSettings& settings,
                   std::vector<TrajectorySegment>& out, std::string& message) {
  const auto& limits = scene.machine().joint_limits();
  if (waypoints.empty()) {
    message = name + ": no waypoints";
    return false;
  }
  const auto make = [&](std::vector<JointVector> pts) {
    TrajectorySegment seg;
    seg.name = name;
    seg.context = context;
    seg.opening0 = seg.opening1 = context.opening;
    seg.spline = JointSpline::fit(std::move(pts), limits);
    scale_time(seg, limits, settings);
    return seg;
  };
  std::vector<JointVector> pts = waypoints;
  for (unsigned refit = 0; refit <= settings.spline_refits; ++refit) {
    auto seg = make(pts);
    if (!first_invalid_time(scene, seg, settings.verify_step_m, context.margin)) {
      out.push_back(std::move(seg));
      return true;
    }
    if (pts.size() < 3) break;  // a straight line: refining cannot help
    std::vector<JointVector> denser{pts.front()};
    for (std::size_t k = 1; k < pts.size(); ++k) {
      denser.push_back(lerp(pts[k - 1], pts[k], 0.5));
      denser.push_back(pts[k]);
    }
    pts = std::move(denser);
  }
  // Fallback: the validated polyline, one straight piece per segment with stops.
  std::vector<TrajectorySegment> pieces;
  for (std::size_t k = 1; k < waypoints.size(); ++k) {
    auto seg = make({waypoints[k - 1], waypoints[k]});
    seg.fallback_polyline = true;
    std::string what;
    if (auto t = first_invalid_time(scene, seg, settings.verify_step_m, context.margin, &what)) {
      message = name + ": straight piece " + std::to_string(k) + " collides (" + what + ")";
      return false;
    }
    pieces.push_back(std::move(seg));
  }
  if (pieces.empty()) pieces.push_back(make({waypoints.front()}));
  for (auto& p : pieces) out.push_back(std::move(p));
  return true;
}

// ---- joint-space planning
// -------------------------------------------------------------------------

MotionResult plan_joint_motion(const PlanningScene& scene, const MotionRequest& request,
                               const MotionSettings& settings) {
  MotionResult result;
  if (!finite(request.start) || !finite(request.goal)) {
    result.message = request.name + ": non-finite start or goal";
    return result;
  }
  const auto& limits = scene.machine().joint_limits();
  const ArmQuery& context = request.context;
  if (auto r = scene.check(at(context, request.start)); r.collision) {
    result.status = MotionStatus::kInvalidStart;
    result.message = request.name + ": start invalid: " + r.what;
    return result;
  }
  if (auto r = scene.check(at(context, request.goal)); r.collision) {
    result.status = MotionStatus::kInvalidGoal;
    result.message = request.name + ": goal invalid: " + r.what;
    return result;
  }
  std::vector<JointVector> path;
  if (motion_valid(scene, context, request.start, request.goal, settings.check_step_m)) {
    path = {request.start, request.goal};
  } else {
    std::lock_guard<std::mutex> lock(ompl_mutex());
    ompl::msg::setLogLevel(ompl::msg::LOG_NONE);
    ompl::RNG::setSeed(std::max<std::uint32_t>(1, settings.seed));
    Scaling scaling;
    auto space = std::make_shared<ob::RealVectorStateSpace>(N);
    ob::RealVectorBounds bounds(N);
    for (std::size_t i = 0; i < N; ++i) {
      scaling.v[i] = limits[i].max_velocity;
      double lo = limits[i].lower, hi = limits[i].upper;
      if (limits[i].continuous) {
        lo = std::min(request.start[i], request.goal[i]) - M_PI;
        hi = std::max(request.start[i], request.goal[i]) + M_PI;
      }
      bounds.setLow(i, lo / scaling.v[i]);
      bounds.setHigh(i, hi / scaling.v[i]);
    }
    space->setBounds(bounds);
    auto si = std::make_shared<ob::SpaceInformation>(space);
    si->setStateValidityChecker(std::make_shared<Checker>(si, scene, context, scaling));
    si->setMotionValidator(
        std::make_shared<DenseMotionValidator>(si, scene, context, scaling, settings.check_step_m));
    si->setup();
    ob::ScopedState<> start(space), goal(space);
    scaling.from_q(request.start, start.get());
    scaling.from_q(request.goal, goal.get());
    auto pdef = std::make_shared<ob::ProblemDefinition>(si);
    pdef->setStartAndGoalStates(start, goal);
    auto planner = std::make_shared<og::RRTConnect>(si);
    planner->setProblemDefinition(pdef);
    planner->setup();
    ob::PlannerStatus status;
    if (request.budget.kind == PlanningBudget::Kind::kIterations) {
      ob::IterationTerminationCondition itc(std::max(1u, request.budget.iterations));
      status = planner->solve(itc);
    } else {
      status = planner->solve(
          ob::timedPlannerTerminationCondition(std::max(1e-3, request.budget.seconds)));
    }
    switch (ob::PlannerStatus::StatusType(status)) {
      case ob::PlannerStatus::EXACT_SOLUTION:
        break;
      case ob::PlannerStatus::APPROXIMATE_SOLUTION:
        result.status = MotionStatus::kApproximate;
        result.message = request.name + ": only an approximate solution within the budget";
        return result;
      case ob::PlannerStatus::TIMEOUT:
        result.status = MotionStatus::kTimeout;
        result.message = request.name + ": no solution within the budget";
        return result;
      case ob::PlannerStatus::INVALID_START:
        result.status = MotionStatus::kInvalidStart;
        result.message = request.name + ": OMPL rejected the start";
        return result;
      case ob::PlannerStatus::INVALID_GOAL:
        result.status = MotionStatus::kInvalidGoal;
        result.message = request.name + ": OMPL rejected the goal";
        return result;
      default:
        result.status = MotionStatus::kInfeasible;
        result.message = request.name + ": planner failed (" + status.asString() + ")";
        return result;
    }
    auto* solution = pdef->getSolutionPath()->as<og::PathGeometric>();
    for (const auto* s : solution->getStates()) path.push_back(scaling.to_q(s));
  }
  result.raw_waypoints = path.size();
  path = shortcut(scene, context, std::move(path), settings);
  result.waypoints = path.size();
  std::string message;
  if (!make_segments(scene, path, context, request.name, settings, result.segments, message)) {
    result.status = MotionStatus::kInfeasible;
    result.message = message;
    result.segments.clear();
    return result;
  }
  result.status = MotionStatus::kExact;
  result.message = request.name + ": " + std::to_string(result.waypoints) + " waypoints";
  return result;
}

// ---- pick and place
// -------------------------------------------------------------------------------

namespace {

struct Line {
  std::vector<JointVector> q;
  std::string error;
};

/// IK along a straight grapple line from `from` (configuration q0 at pose p0) to pose p1; every
/// waypoint valid and each step a valid straight joint motion. When the line is cut short (a
/// joint limit, a collision) after at least `min_fraction` of it, the valid prefix is the line.
Line straight_line(const PlanningScene& scene, const ArmKinematics& kin, const ArmQuery& context,
                   const JointVector& q0, const Transform& site_T_from, const Transform& site_T_to,
                   const MotionSettings& settings, const std::string& name,
                   double min_fraction = 1.0) {
  Line line;
  line.q.push_back(q0);
  const double dist = (site_T_to.translation() - site_T_from.translation()).norm();
  const double angle = model::rotation_angle_between(site_T_from, site_T_to);
  const auto steps = std::max<std::size_t>(
      1, std::size_t(std::ceil(std::max(dist, angle) / settings.cartesian_step_m)));
  const Transform base_T_site = scene.state().site_T_base.inverse(Eigen::Isometry);
  const Eigen::Quaterniond r0(site_T_from.linear()), r1(site_T_to.linear());
  JointVector prev = q0;
  for (std::size_t k = 1; k <= steps; ++k) {
    const double f = double(k) / double(steps);
    Transform pose = Transform::Identity();
    pose.linear() = r0.slerp(f, r1).toRotationMatrix();
    pose.translation() =
        site_T_from.translation() + f * (site_T_to.translation() - site_T_from.translation());
    const Transform base_T_grapple = base_T_site * pose;
    // Keep the telescope where it is, or move it a little when another joint runs into a limit.
    const double t_prev = prev[model::index(model::JointId::kTelescope)];
    std::vector<IkSolution> sols;
    for (double dt : {0.0, 0.01, -0.01, 0.02, -0.02, 0.05, -0.05}) {
      auto part = kin.solve_with_telescope(base_T_grapple, t_prev + dt, prev);
      sols.insert(sols.end(), part.begin(), part.end());
      if (dt == 0.0 && !part.empty()) break;
    }
    if (sols.empty()) sols = kin.solve_all(base_T_grapple, prev);
    std::sort(sols.begin(), sols.end(),
              [](const IkSolution& a, const IkSolution& b) { return a.cost < b.cost; });
    const bool prefix_ok = double(k - 1) / double(steps) >= min_fraction;
    if (sols.empty() || sols.front().cost > settings.max_step_cost_s) {
      if (prefix_ok) return line;
      line.error =
          name + ": no continuous IK at step " + std::to_string(k) + " of " + std::to_string(steps);
      return line;
    }
    const JointVector q = sols.front().q;
    if (auto r = scene.check(at(context, q)); r.collision) {
      if (prefix_ok) return line;
      line.error = name + ": blocked at step " + std::to_string(k) + " (" + r.what + ")";
      return line;
    }
    if (!motion_valid(scene, context, prev, q, settings.check_step_m)) {
      if (prefix_ok) return line;
      line.error = name + ": blocked between steps at " + std::to_string(k);
      return line;
    }
    line.q.push_back(q);
    prev = q;
  }
  return line;
}

Vector3 unit_from(double tilt, double azimuth) {
  return {std::sin(tilt) * std::cos(azimuth), std::sin(tilt) * std::sin(azimuth), std::cos(tilt)};
}

}  // namespace

model::JointVector default_start_configuration(const model::MachineModel& machine) {
  const ArmKinematics kin(machine);
  Transform pose = Transform::Identity();
  pose.linear() = Eigen::Vector3d(1.0, -1.0, -1.0).asDiagonal();  // approach straight down
  pose.translation() = Vector3(4.0, -0.45, 3.5);
  JointVector seed{};
  seed[model::index(model::JointId::kTelescope)] = 0.3;
  if (auto q = kin.solve(pose, seed)) return *q;
  JointVector mid{};
  for (std::size_t i = 0; i < N; ++i) {
    const auto& l = machine.joint_limits()[i];
    mid[i] = l.continuous ? 0.0 : 0.5 * (l.lower + l.upper);
  }
  return mid;
}

PickAndPlaceResult plan_pick_and_place(const PlanningScene& scene, const ArmKinematics& kinematics,
                                       const PickAndPlaceRequest& request,
                                       const GraspSettings& grasp_settings,
                                       const MotionSettings& settings) {
  PickAndPlaceResult result;
  const auto target = scene.stone_index(request.stone_id);
  if (!target || !finite(request.start) || !request.site_T_place.matrix().allFinite()) {
    result.message =
        !target ? "unknown stone id '" + request.stone_id + "'" : "non-finite start or place pose";
    return result;
  }
  const auto& machine = scene.machine();
  ArmQuery transit_probe;
  transit_probe.q = request.start;
  transit_probe.opening = request.start_opening_m.value_or(0.0);
  transit_probe.as_points = *target;
  transit_probe.margin = scene.settings().margin_m;
  if (auto r = scene.check(transit_probe); r.collision) {
    result.status = MotionStatus::kInvalidStart;
    result.message = "start configuration invalid: " + r.what;
    return result;
  }

  GraspRequest greq;
  greq.stone_id = request.stone_id;
  greq.site_T_place = request.site_T_place;
  greq.seed = request.start;
  result.grasps = plan_grasps(scene, kinematics, greq, grasp_settings);
  if (result.grasps.status != GraspStatus::kOk) {
    result.status = result.grasps.status == GraspStatus::kInvalidInput ? MotionStatus::kInvalidInput
                                                                       : MotionStatus::kInfeasible;
    result.message = std::string("grasp planning: ") + to_string(result.grasps.status) + ": " +
                     result.grasps.message;
    return result;
  }

  const auto& stone = scene.state().stones[*target];
  const Transform& site_T_pick = stone.site_T_stone;
  const Transform& site_T_place = request.site_T_place;
  const double jaw_speed = std::max(1e-3, machine.grapple().jaw_speed);
  std::string last_error;
  const std::size_t attempts = std::min(settings.max_grasp_attempts, result.grasps.grasps.size());
  for (std::size_t gi = 0; gi < attempts; ++gi) {
    const Grasp& g = result.grasps.grasps[gi];
    const Transform grapple_T_stone = g.stone_T_grapple.inverse(Eigen::Isometry);
    ArmQuery open_pick;  // jaws open around the stone where it lies
    open_pick.opening = g.open_width;
    open_pick.as_points = *target;
    open_pick.margin = scene.settings().margin_m;
    ArmQuery carry = open_pick;
    carry.as_points.reset();
    carry.opening = g.contact_width;
    carry.carried = *target;
    carry.grapple_T_carried = grapple_T_stone;
    ArmQuery released = open_pick;  // jaws open around the stone where it was put down
    released.site_T_as_points = site_T_place;
    if (request.start_opening_m) {
      // The jaws go from where they are to the approach opening before the arm moves; parallel
      // jaws sweep every opening in between (a start checked closed or at one opening only let
      // the jaws close into a stone beside them).
      ArmQuery opening_probe = transit_probe;
      const double from = *request.start_opening_m;
      const int steps = static_cast<int>(std::ceil(std::abs(g.open_width - from) / 0.02));
      std::string blocked;
      for (int k = 1; k <= steps && blocked.empty(); ++k) {
        opening_probe.opening = from + (g.open_width - from) * k / steps;
        if (auto r = scene.check(opening_probe); r.collision)
          blocked = fmt::format("jaws from {:.2f} to {:.2f} m at the start: {} at {:.2f} m", from,
                                g.open_width, r.what, opening_probe.opening);
      }
      if (!blocked.empty()) {
        last_error = blocked;
        continue;
      }
    }

    const Transform pick_grapple = site_T_pick * g.stone_T_grapple;
    const Transform place_grapple = site_T_place * g.stone_T_grapple;
    const Vector3 pick_approach = pick_grapple.linear().col(2);
    const Vector3 place_approach = place_grapple.linear().col(2);

    // IK candidates for the grasp at the pick and at the place pose: the grasp planner's first,
    // then other valid solutions with clearly different telescope extensions (a straight line
    // that runs into a joint limit from one may be followed from another).
    const Transform base_T_site = scene.state().site_T_base.inverse(Eigen::Isometry);
    const auto ik_candidates = [&](const Transform& site_T_grapple, const JointVector& primary,
                                   const ArmQuery& context) {
      std::vector<JointVector> out{primary};
      for (const auto& s : kinematics.solve_all(base_T_site * site_T_grapple, primary)) {
        if (out.size() >= 5) break;
        bool distinct = true;
        for (const auto& o : out)
          if (std::abs(o[model::index(model::JointId::kTelescope)] -
                       s.q[model::index(model::JointId::kTelescope)]) < 0.15)
            distinct = false;
        if (distinct && scene.valid(at(context, s.q))) out.push_back(s.q);
      }
      return out;
    };

    // Pick: descent onto the grasp (computed backwards from it, then reversed) and the lift.
    Transform lifted = pick_grapple;
    lifted.translation().z() += settings.lift_height_m;
    Line descent, lift;
    descent.error = "descend: no IK";
    // Near the edge of the workspace the full pre-grasp distance may be out of reach: then the
    // descent starts where the line from the grasp leaves the reachable set (at least 1/6 of it).
    Transform pregrasp = pick_grapple;
    pregrasp.translation() -= settings.pregrasp_distance_m * pick_approach;
    for (const auto& q_pick : ik_candidates(pick_grapple, g.q_pick, open_pick)) {
      descent = straight_line(scene, kinematics, open_pick, q_pick, pick_grapple, pregrasp,
                              settings, "descend", 1.0 / 6.0);
      if (!descent.error.empty()) continue;
      lift = straight_line(scene, kinematics, carry, q_pick, pick_grapple, lifted, settings, "lift",
                           0.4);
      if (!lift.error.empty()) {
        descent.error = lift.error;
        continue;
      }
      break;
    }
    if (!descent.error.empty()) {
      last_error = descent.error;
      continue;
    }
    std::reverse(descent.q.begin(), descent.q.end());
    const JointVector q_pick = lift.q.front();

    // Largest-clearance approach direction at the place pose (ray casting).
    std::vector<Vector3> origins;
    for (const auto& v : scene.stone_hull(*target).vertices) origins.push_back(site_T_place * v);
    for (const auto& shape : grapple_shapes(machine, g.contact_width))
      for (const auto& v : shape.vertices) origins.push_back(place_grapple * v);
    const double probe = settings.approach_distance_m + 0.5;
    struct Candidate {
      Vector3 dir;
      double clearance;
    };
    std::vector<Candidate> candidates;
    for (std::size_t ring = 0; ring <= settings.approach_rings; ++ring) {
      const double tilt = settings.approach_cone_rad * double(ring) /
                          double(std::max<std::size_t>(1, settings.approach_rings));
      const std::size_t az_count = ring == 0 ? 1 : settings.approach_azimuths;
      for (std::size_t az = 0; az < az_count; ++az) {
        const Vector3 dir = unit_from(tilt, 2.0 * M_PI * double(az) / double(az_count));
        double clear = probe;
        for (const auto& o : origins)
          clear = std::min(clear, scene.free_distance(o + 1e-3 * dir, dir, probe, *target));
        candidates.push_back({dir, clear});
      }
    }
    // Largest clearance first; within 1 cm the less tilted (earlier) direction wins.
    std::stable_sort(
        candidates.begin(), candidates.end(),
        [](const Candidate& a, const Candidate& b) { return a.clearance > b.clearance + 0.01; });

    // Place: set-down (backwards from the place pose to the hover pose), the final approach along
    // the best direction the arm can follow, and the retreat after release.
    Transform hover = place_grapple;
    hover.translation().z() += settings.hover_m;
    Transform retreat_pose = place_grapple;
    retreat_pose.translation() -= settings.retreat_m * place_approach;
    Line set_down, approach, retreat;
    set_down.error = "set_down: no IK";
    for (const auto& q_place : ik_candidates(place_grapple, g.q_place, carry)) {
      set_down = straight_line(scene, kinematics, carry, q_place, place_grapple, hover, settings,
                               "set_down");
      if (!set_down.error.empty()) continue;
      approach.error = "approach: no direction";
      for (std::size_t c = 0; c < std::min<std::size_t>(candidates.size(), 6); ++c) {
        const double length =
            std::clamp(candidates[c].clearance - 0.05, 0.0, settings.approach_distance_m);
        Transform preplace = hover;
        preplace.translation() += length * candidates[c].dir;
        approach = straight_line(scene, kinematics, carry, set_down.q.back(), hover, preplace,
                                 settings, "approach", 0.0);
        if (approach.error.empty()) {
          result.approach_direction = candidates[c].dir;
          result.approach_clearance_m = candidates[c].clearance;
          break;
        }
      }
      if (!approach.error.empty()) {
        set_down.error = approach.error;
        continue;
      }
      // The widest release opening (2 cm steps) valid at the place pose; the retreat with it,
      // else with the pick's opening.
      released.opening = g.open_width;
      double wide = g.open_width;
      for (double w = std::min(scene.machine().grapple().max_opening,
                               g.open_width + std::max(0.0, settings.release_extra_opening_m));
           w > g.open_width + 1e-9; w -= 0.02) {
        ArmQuery at_place = released;
        at_place.opening = w;
        at_place.q = q_place;
        if (scene.valid(at_place)) {
          wide = w;
          break;
        }
      }
      if (wide > g.open_width) {
        ArmQuery wide_open = released;
        wide_open.opening = wide;
        retreat = straight_line(scene, kinematics, wide_open, q_place, place_grapple, retreat_pose,
                                settings, "retreat", 0.4);
        if (retreat.error.empty()) released.opening = wide;
      }
      if (released.opening == g.open_width)
        retreat = straight_line(scene, kinematics, released, q_place, place_grapple, retreat_pose,
                                settings, "retreat", 0.4);
      if (!retreat.error.empty()) {
        set_down.error = retreat.error;
        continue;
      }
      break;
    }
    if (!set_down.error.empty()) {
      last_error = set_down.error;
      continue;
    }
    const JointVector q_place = set_down.q.front();
    std::reverse(set_down.q.begin(), set_down.q.end());
    std::reverse(approach.q.begin(), approach.q.end());

    // The two free-space motions.
    MotionRequest transit{request.start, descent.q.front(), open_pick, request.budget, "transit"};
    MotionResult transit_result;
    if (settings.transit_margin_m > open_pick.margin) {
      MotionRequest wide = transit;
      wide.context.margin = settings.transit_margin_m;
      transit_result = plan_joint_motion(scene, wide, settings);
    }
    if (transit_result.status != MotionStatus::kExact)
      transit_result = plan_joint_motion(scene, transit, settings);
    if (transit_result.status != MotionStatus::kExact) {
      result.status = transit_result.status;
      last_error = transit_result.message;
      continue;
    }
    MotionRequest carry_req{lift.q.back(), approach.q.front(), carry, request.budget, "carry"};
    const auto carry_result = plan_joint_motion(scene, carry_req, settings);
    if (carry_result.status != MotionStatus::kExact) {
      result.status = carry_result.status;
      last_error = carry_result.message;
      continue;
    }

    // Assemble.
    std::vector<TrajectorySegment> segs = transit_result.segments;
    std::string message;
    bool ok = make_segments(scene, descent.q, open_pick, "descend", settings, segs, message);
    TrajectorySegment close;
    close.name = "close_jaws";
    close.context = open_pick;
    close.spline = JointSpline::fit({q_pick}, machine.joint_limits());
    close.opening0 = g.open_width;
    close.opening1 = g.contact_width;
    close.duration = (g.open_width - g.contact_width) / (2.0 * jaw_speed);
    segs.push_back(close);
    ok = ok && make_segments(scene, lift.q, carry, "lift", settings, segs, message);
    for (const auto& s : carry_result.segments) segs.push_back(s);
    ok = ok && make_segments(scene, approach.q, carry, "approach", settings, segs, message);
    ok = ok && make_segments(scene, set_down.q, carry, "set_down", settings, segs, message);
    TrajectorySegment open = close;
    open.name = "open_jaws";
    open.context = released;
    open.spline = JointSpline::fit({q_place}, machine.joint_limits());
    open.opening0 = g.contact_width;
    open.opening1 = released.opening;
    segs.push_back(open);
    ok = ok && make_segments(scene, retreat.q, released, "retreat", settings, segs, message);
    if (!ok) {
      last_error = message;
      result.status = MotionStatus::kInfeasible;
      continue;
    }
    double t = 0.0;
    for (auto& s : segs) {
      s.t0 = t;
      t += s.duration;
    }
    result.trajectory.segments = std::move(segs);
    result.grasp = gi;
    result.status = MotionStatus::kExact;
    result.message = "pick and place with grasp " + std::to_string(gi) + ": " +
                     std::to_string(result.trajectory.segments.size()) + " segments, " +
                     std::to_string(result.trajectory.duration()) + " s";
    return result;
  }
  if (result.status == MotionStatus::kInvalidInput || result.status == MotionStatus::kExact)
    result.status = MotionStatus::kInfeasible;
  result.message = "no ranked grasp gave a pick-and-place motion; last: " + last_error;
  return result;
}

}  // namespace drystone::planner
