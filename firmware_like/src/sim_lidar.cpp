// Scans on demand from the simulated VLP-16s (sim_lidar.hpp says how the loop and the workers
// meet). The simulated clock is the only clock: a request waits for the loop's steps, never for
// wall-clock time (the wait below only bounds how long a cancelled request takes to notice).
#include "drystone/firmware_like/sim_lidar.hpp"

#include "drystone/perception/self_filter.hpp"

#include <chrono>
#include <cmath>

namespace drystone::firmware_like {

SimLidarFeed::SimLidarFeed(const model::MachineModel& machine, model::Transform site_T_base)
    : machine_(machine), site_T_base_(std::move(site_T_base)) {}

std::optional<LidarScan> SimLidarFeed::request_scan(double duration_s,
                                                    const tasks::CancellationToken& cancel) {
  std::unique_lock lock(mutex_);
  cv_.wait(lock, [&] { return !busy_ || shutdown_; });
  if (shutdown_ || cancel.cancelled()) return std::nullopt;
  busy_ = true;
  wanted_ = true;
  ready_ = false;
  want_s_ = duration_s;
  started_.reset();
  scan_ = LidarScan{};
  // The loop keeps cycling while wanted_, so this wait ends after `duration_s` simulated seconds;
  // the timeout only lets a cancelled request look at its token.
  while (!ready_ && !shutdown_) cv_.wait_for(lock, std::chrono::milliseconds(20));
  std::optional<LidarScan> out;
  if (ready_ && !cancel.cancelled()) out = std::move(scan_);
  wanted_ = false;
  ready_ = false;
  busy_ = false;
  cv_.notify_all();
  return out;
}

bool SimLidarFeed::scan_wanted() const {
  std::lock_guard lock(mutex_);
  return wanted_ && !ready_;
}

void SimLidarFeed::add_packet(std::size_t sensor, const sim::Vlp16Bytes& packet) {
  pending_.emplace_back(sensor, packet);
}

void SimLidarFeed::end_step(hal::Time now, const model::JointVector& q, double opening_m) {
  std::vector<std::pair<std::size_t, sim::Vlp16Bytes>> packets;
  packets.swap(pending_);
  std::lock_guard lock(mutex_);
  const hal::Time step_start = last_step_end_.value_or(now);
  last_step_end_ = now;
  const bool scanning = wanted_ && !ready_;
  if (!scanning && !recording_) return;
  if (scanning && !started_) started_ = step_start;  // the LiDARs were on for this whole step
  if (recording_ && !sweep_start_) sweep_start_ = step_start;
  LidarScan step;
  add_points(packets, q, opening_m, step);
  if (recording_ && grapple_radius_m_ > 0.0) {
    // A spin recording: the held stone's returns, each step in the grapple pose of its end (the
    // rotator turns ~7 mrad per 10 ms step at its top speed: ~3 mm at 0.5 m).
    perception::GrappleScan g;
    g.site_T_grapple = site_T_base_ * machine_.base_T_grapple(q);
    const double r2 = grapple_radius_m_ * grapple_radius_m_;
    for (const auto& pt : step.site_points)
      if ((pt.as_vector() - g.site_T_grapple.translation()).squaredNorm() <= r2)
        g.points_site.push_back(pt.as_vector());
    step.site_points = g.points_site;
    step.ray_origins.clear();  // a spin recording keeps only the held stone's returns
    if (!g.points_site.empty()) sweep_.grapple_scans.push_back(std::move(g));
  }
  // One step's returns go into the sweep being recorded and into the requested scan alike.
  auto accumulate = [&](LidarScan& into, hal::Time since) {
    for (const auto& o : step.ray_origins)
      into.ray_origins.push_back({o.first_point + into.site_points.size(), o.origin});
    // Returns with no origin (a spin recording's) must not pass as cast from the last one.
    if (step.ray_origins.empty() && !step.site_points.empty())
      into.ray_origins.push_back(
          {into.site_points.size(), model::Vector3::Constant(std::nan(""))});
    into.site_points.append(step.site_points);
    into.packets += step.packets;
    into.returns += step.returns;
    into.dropped_self += step.dropped_self;
    into.dropped_near += step.dropped_near;
    into.q = q;
    into.opening_m = opening_m;
    into.duration_s = hal::to_seconds(now - since);
  };
  if (recording_) accumulate(sweep_, *sweep_start_);
  if (!scanning) return;
  accumulate(scan_, *started_);
  if (scan_.duration_s + 1e-9 >= want_s_) {
    ready_ = true;
    ++scans_;
    scan_s_ += scan_.duration_s;
    cv_.notify_all();
  }
}

void SimLidarFeed::add_points(const std::vector<std::pair<std::size_t, sim::Vlp16Bytes>>& packets,
                              const model::JointVector& q, double opening_m, LidarScan& out) const {
  // One machine pose for the step (10 ms: the cabin turns by at most ~4 mrad meanwhile).
  const double slew = q[model::index(model::JointId::kCabinSlew)];
  const auto self = perception::machine_self_geometry(machine_, q, opening_m, site_T_base_);
  sim::Vlp16Packet decoded;
  std::vector<hal::LidarPoint> points;
  for (const auto& [sensor, bytes] : packets) {
    if (sensor >= machine_.sensor_mounts().size()) continue;
    if (!sim::decode_vlp16_packet(bytes, decoded).ok()) continue;
    ++out.packets;
    points.clear();
    sim::vlp16_points(decoded, points);
    const model::Transform site_T_sensor =
        site_T_base_ * machine_.base_T_sensor(machine_.sensor_mounts()[sensor], slew);
    if (out.ray_origins.empty() ||
        (out.ray_origins.back().origin - site_T_sensor.translation()).squaredNorm() > 0.0)
      out.ray_origins.push_back({out.site_points.size(), site_T_sensor.translation()});
    for (const hal::LidarPoint& lp : points) {
      ++out.returns;
      const model::Vector3 local(lp.x, lp.y, lp.z);
      if (local.norm() < min_range_m) {
        ++out.dropped_near;
        continue;
      }
      const model::Vector3 p = site_T_sensor * local;
      bool on_machine = false;
      for (const auto& shape : self)
        if (shape.contains(p, self_margin_m)) {
          on_machine = true;
          break;
        }
      if (on_machine) {
        ++out.dropped_self;
        continue;
      }
      out.site_points.push_back(p);
    }
  }
}

void SimLidarFeed::set_recording(bool on, double grapple_radius_m) {
  std::lock_guard lock(mutex_);
  if (on && (!recording_ || grapple_radius_m != grapple_radius_m_)) {
    sweep_ = LidarScan{};
    sweep_start_.reset();
    ++sweeps_;
  }
  recording_ = on;
  grapple_radius_m_ = on ? grapple_radius_m : 0.0;
}

bool SimLidarFeed::recording() const {
  std::lock_guard lock(mutex_);
  return recording_;
}

LidarScan SimLidarFeed::last_sweep() const {
  std::lock_guard lock(mutex_);
  return sweep_;
}

std::size_t SimLidarFeed::sweeps_started() const {
  std::lock_guard lock(mutex_);
  return sweeps_;
}

void SimLidarFeed::shutdown() {
  std::lock_guard lock(mutex_);
  shutdown_ = true;
  cv_.notify_all();
}

std::size_t SimLidarFeed::scans_taken() const {
  std::lock_guard lock(mutex_);
  return scans_;
}

double SimLidarFeed::simulated_scan_s() const {
  std::lock_guard lock(mutex_);
  return scan_s_;
}

}  // namespace drystone::firmware_like
