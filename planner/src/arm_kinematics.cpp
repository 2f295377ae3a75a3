#include "drystone/planner/arm_kinematics.hpp"

#include "drystone/model/errors.hpp"

#include <algorithm>
#include <cmath>
#include <random>
#include <string>

namespace drystone::planner {
namespace {

using model::index;
using model::JointId;
using model::JointVector;
using model::MachineLink;
using model::Matrix3;
using model::Transform;
using model::Vector3;

Matrix3 rot_x(double a) {
  return Eigen::AngleAxisd(a, Vector3::UnitX()).toRotationMatrix();
}
Matrix3 rot_y(double a) {
  return Eigen::AngleAxisd(a, Vector3::UnitY()).toRotationMatrix();
}
Matrix3 rot_z(double a) {
  return Eigen::AngleAxisd(a, Vector3::UnitZ()).toRotationMatrix();
}

double wrap_pi(double a) {
  return std::remainder(a, 2.0 * M_PI);
}

/// The representative of angle `a` (mod 2 pi) nearest `reference`.
double unwrap_near(double a, double reference) {
  return reference + wrap_pi(a - reference);
}

void demand_form(bool ok, const std::string& what) {
  if (!ok)
    throw InputError("machine model: arm is not of the HEAP form expected by the IK: " + what);
}

}  // namespace

ArmKinematics::ArmKinematics(const model::MachineModel& machine, IkSettings settings)
    : machine_(&machine), settings_(settings), limits_(machine.joint_limits()) {
  if (settings_.telescope_samples < 2) settings_.telescope_samples = 2;
  const auto jt = [&](MachineLink link) { return machine.joint_transform(link, 0.0); };
  const auto ry_angle = [](const Transform& t) {
    return std::atan2(t.linear()(0, 2), t.linear()(0, 0));
  };
  const double tol = 1e-9;

  const Transform cabin = jt(MachineLink::kCabin);
  demand_form(cabin.linear().isIdentity(tol), "cabin_slew frame rotated");
  cabin_offset_ = cabin.translation();
  const Transform boom = jt(MachineLink::kBoom);
  boom_foot_ = boom.translation();
  boom_offset_angle_ = ry_angle(boom);
  demand_form(boom.linear().isApprox(rot_y(boom_offset_angle_), tol),
              "boom frame not a pitch about y");
  const Transform dipper = jt(MachineLink::kDipper);
  boom_length_ = dipper.translation().x();
  const Transform telescope = jt(MachineLink::kTelescope);
  dipper_length_ = telescope.translation().x();
  const Transform pitch = jt(MachineLink::kGrapplePitch);
  pitch_offset_ = pitch.translation().x();
  pitch_offset_angle_ = ry_angle(pitch);
  roll_offset_ = jt(MachineLink::kGrappleRoll).translation().z();
  yaw_offset_ = jt(MachineLink::kGrappleYaw).translation().z();
  grapple_offset_ = jt(MachineLink::kGrapple).translation().z();

  // Check the closed form against the model's own forward kinematics.
  std::mt19937_64 rng(12345);
  for (int trial = 0; trial < 20; ++trial) {
    JointVector q{};
    for (std::size_t i = 0; i < model::kJointCount; ++i) {
      const auto& l = limits_[i];
      const double lo = l.continuous ? -M_PI : l.lower, hi = l.continuous ? M_PI : l.upper;
      q[i] = std::uniform_real_distribution<double>(lo, hi)(rng);
    }
    const Transform a = forward(q), b = machine.base_T_grapple(q);
    demand_form(
        (a.translation() - b.translation()).norm() < 1e-6 && a.linear().isApprox(b.linear(), 1e-6),
        "closed-form forward kinematics disagrees with the URDF (" + machine.source() + ")");
  }
}

Transform ArmKinematics::forward(const JointVector& q) const {
  const double s = q[index(JointId::kCabinSlew)];
  const double b1 = boom_offset_angle_ + q[index(JointId::kBoom)];
  const double b2 = b1 + q[index(JointId::kDipper)];
  const double l2 = dipper_length_ + q[index(JointId::kTelescope)] + pitch_offset_;
  const double theta = b2 + pitch_offset_angle_ + q[index(JointId::kGrapplePitch)];
  const double roll = q[index(JointId::kGrappleRoll)];
  const double yaw = q[index(JointId::kGrappleYaw)];
  // Pitch axis in the cabin frame: Ry(a) * (L, 0, 0) = (L cos a, 0, -L sin a).
  const Vector3 p_pitch = boom_foot_ +
                          Vector3(boom_length_ * std::cos(b1), 0.0, -boom_length_ * std::sin(b1)) +
                          Vector3(l2 * std::cos(b2), 0.0, -l2 * std::sin(b2));
  const Matrix3 r_pitch = rot_y(theta);
  const Matrix3 r_roll = r_pitch * rot_x(roll);
  const Vector3 p_grapple = p_pitch + r_pitch * Vector3(0, 0, roll_offset_) +
                            r_roll * Vector3(0, 0, yaw_offset_ + grapple_offset_);
  Transform out = Transform::Identity();
  out.linear() = rot_z(s) * r_roll * rot_z(yaw);
  out.translation() = cabin_offset_ + rot_z(s) * p_grapple;
  return out;
}

bool ArmKinematics::within_limits(const JointVector& q) const {
  for (std::size_t i = 0; i < model::kJointCount; ++i) {
    if (!std::isfinite(q[i])) return false;
    if (!limits_[i].within(q[i])) return false;
  }
  return true;
}

double ArmKinematics::cost(const JointVector& a, const JointVector& b) const {
  double max_t = 0.0, sum_t = 0.0;
  for (std::size_t i = 0; i < model::kJointCount; ++i) {
    const double t = std::abs(a[i] - b[i]) / limits_[i].max_velocity;
    max_t = std::max(max_t, t);
    sum_t += t;
  }
  return max_t + 0.1 * sum_t;
}

std::vector<IkSolution> ArmKinematics::solve_with_telescope(const Transform& base_T_grapple,
                                                            double telescope,
                                                            const JointVector& seed) const {
  std::vector<IkSolution> out;
  const auto& tl = limits_[index(JointId::kTelescope)];
  if (!(telescope >= tl.lower - settings_.limit_margin &&
        telescope <= tl.upper + settings_.limit_margin))
    return out;
  telescope = std::clamp(telescope, tl.lower, tl.upper);
  const Vector3 p = base_T_grapple.translation();
  const Matrix3 r = base_T_grapple.linear();
  if (!p.allFinite() || !r.allFinite()) return out;
  const Vector3 d = r.col(2);
  // w: the roll joint's position minus the cabin offset (the roll-to-grapple offset is along d).
  const Vector3 w = p - cabin_offset_ - (yaw_offset_ + grapple_offset_) * d;
  const double rho = std::hypot(w.x(), w.y());
  const double by = boom_foot_.y();
  if (rho < std::abs(by) + 1e-9) return out;  // on the slew axis: no solution with this offset
  const double alpha = std::atan2(w.y(), w.x());
  const double asin_term = std::asin(std::clamp(by / rho, -1.0, 1.0));
  // -sin(s) w_x + cos(s) w_y = by  <=>  rho sin(alpha - s) = by.
  const double slews[2] = {alpha - asin_term, alpha - M_PI + asin_term};
  const double l1 = boom_length_;
  const double l2 = dipper_length_ + telescope + pitch_offset_;
  for (double s_raw : slews) {
    const Matrix3 rz_inv = rot_z(-s_raw);
    const Vector3 dl = rz_inv * d;  // (cr sin th, -sr, cr cos th)
    const double roll = std::asin(std::clamp(-dl.y(), -1.0, 1.0));
    const double cr = std::cos(roll);
    if (cr < 1e-9) continue;
    const double theta = std::atan2(dl.x(), dl.z());
    const Matrix3 m = (rot_z(s_raw) * rot_y(theta) * rot_x(roll)).transpose() * r;
    const double yaw_raw = std::atan2(m(1, 0), m(0, 0));
    const Vector3 wl = rz_inv * w;
    const Vector3 pitch_axis = wl - roll_offset_ * Vector3(std::sin(theta), 0.0, std::cos(theta));
    const double u = pitch_axis.x() - boom_foot_.x();
    const double v = pitch_axis.z() - boom_foot_.z();
    const double dist2 = u * u + v * v;
    const double c2 = (dist2 - l1 * l1 - l2 * l2) / (2.0 * l1 * l2);
    if (c2 < -1.0 - 1e-12 || c2 > 1.0 + 1e-12) continue;
    const double phi2_abs = std::acos(std::clamp(c2, -1.0, 1.0));
    for (double phi2 : {phi2_abs, -phi2_abs}) {
      // Planar angles measured upwards (phi = -beta): (u, v) = l1 e(phi1) + l2 e(phi1 + phi2).
      const double phi1 =
          std::atan2(v, u) - std::atan2(l2 * std::sin(phi2), l1 + l2 * std::cos(phi2));
      const double beta1 = -phi1;
      const double dipper = -phi2;
      const double beta2 = beta1 + dipper;
      JointVector q{};
      q[index(JointId::kCabinSlew)] = unwrap_near(s_raw, seed[index(JointId::kCabinSlew)]);
      q[index(JointId::kBoom)] = wrap_pi(beta1 - boom_offset_angle_);
      q[index(JointId::kDipper)] = wrap_pi(dipper);
      q[index(JointId::kTelescope)] = telescope;
      q[index(JointId::kGrapplePitch)] = wrap_pi(theta - beta2 - pitch_offset_angle_);
      q[index(JointId::kGrappleRoll)] = roll;
      q[index(JointId::kGrappleYaw)] = unwrap_near(yaw_raw, seed[index(JointId::kGrappleYaw)]);
      // Revolute joints with limits: the 2 pi representative inside them, if any.
      bool ok = true;
      for (std::size_t i = 0; i < model::kJointCount && ok; ++i) {
        const auto& l = limits_[i];
        if (l.continuous || model::is_prismatic(static_cast<JointId>(i))) continue;
        if (!l.within(q[i])) {
          if (l.within(q[i] + 2.0 * M_PI))
            q[i] += 2.0 * M_PI;
          else if (l.within(q[i] - 2.0 * M_PI))
            q[i] -= 2.0 * M_PI;
          else
            ok = false;
        }
      }
      if (!ok || !within_limits(q)) continue;
      out.push_back({q, cost(q, seed)});
    }
  }
  return out;
}

std::vector<IkSolution> ArmKinematics::solve_all(const Transform& base_T_grapple,
                                                 const JointVector& seed) const {
  const auto& tl = limits_[index(JointId::kTelescope)];
  std::vector<double> telescopes;
  for (std::size_t k = 0; k < settings_.telescope_samples; ++k)
    telescopes.push_back(tl.lower + (tl.upper - tl.lower) * double(k) /
                                        double(settings_.telescope_samples - 1));
  const double seed_t = seed[index(JointId::kTelescope)];
  if (std::isfinite(seed_t) && seed_t >= tl.lower && seed_t <= tl.upper)
    telescopes.push_back(seed_t);
  std::vector<IkSolution> out;
  for (double t : telescopes) {
    auto part = solve_with_telescope(base_T_grapple, t, seed);
    out.insert(out.end(), part.begin(), part.end());
  }
  std::stable_sort(out.begin(), out.end(),
                   [](const IkSolution& a, const IkSolution& b) { return a.cost < b.cost; });
  return out;
}

std::optional<JointVector> ArmKinematics::solve(const Transform& base_T_grapple,
                                                const JointVector& seed) const {
  auto all = solve_all(base_T_grapple, seed);
  if (all.empty()) return std::nullopt;
  return all.front().q;
}

}  // namespace drystone::planner
