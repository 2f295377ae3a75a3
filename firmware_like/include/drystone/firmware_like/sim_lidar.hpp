#pragma once
/// @file sim_lidar.hpp
/// The controller's end of the simulated VLP-16s in `drystone simulate`: scans on demand for the
/// perception steps (in-grapple localisation in Lift, the wall rescan in Relocalize, the turned
/// stone in RelocalizeFlipped).
///
/// Protocol (lockstep): a perception step on a worker thread calls request_scan(duration), which
/// blocks. The simulation loop, which otherwise waits for the workers between cycles (planning
/// takes no simulated time), sees scan_wanted(), turns the simulator's LiDARs on and keeps
/// cycling: the machine holds still meanwhile (the runtime waits for the step's completion).
/// Every packet the simulator emits goes to add_packet (the simulator's LiDAR sink), and the end
/// of each simulator step to end_step; once `duration` of simulated time is covered the scan is
/// handed to the worker and the LiDARs go off again. A scan therefore takes simulated time, as on
/// the machine, while planning does not; the run stays deterministic.
///
/// Points: each packet is decoded (sim/vlp16.hpp) and its returns are put into the site frame with
/// the sensor pose from the machine's reported cabin slew (the base pose is the site file's: the
/// machine does not walk during a build); returns nearer than min_range_m (cabin, roof) and on the
/// machine itself (every link, the grapple and the jaws at the reported joints and opening, grown
/// by self_margin_m) are removed. The held stone is not part of the machine: its returns stay.
///
/// Thread-safety: request_scan from any worker thread (one scan at a time; a second request waits
/// for the first); the loop-side functions from the simulation loop's thread.

#include <condition_variable>
#include <cstdint>
#include <mutex>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "drystone/hal/time.hpp"
#include "drystone/model/machine_model.hpp"
#include "drystone/model/point_cloud.hpp"
#include "drystone/perception/reconstruction.hpp"
#include "drystone/perception/visibility.hpp"
#include "drystone/sim/vlp16.hpp"
#include "drystone/tasks/cancellation.hpp"

namespace drystone::firmware_like {

struct LidarScan {
  model::PointCloud site_points;  ///< self-filtered returns, site frame
  /// Where each run of site_points was cast from (one entry per VLP-16 packet, the sensor's
  /// site position at the step): the rays of the free-space evidence. Empty for spin recordings.
  std::vector<perception::RayOrigin> ray_origins;
  model::JointVector q{};  ///< the reported joints at the end of the scan
  double opening_m{0.0};   ///< the reported jaw opening at the end of the scan
  double duration_s{0.0};  ///< simulated time covered
  std::size_t packets{0};
  std::size_t returns{0};       ///< before filtering
  std::size_t dropped_self{0};  ///< on the machine (links, grapple, jaws)
  std::size_t dropped_near{0};  ///< nearer than min_range_m
  /// A spin recording (set_recording with a grapple radius): each step's returns within that
  /// radius of the grapple, with the grapple's pose at the step's end (forward kinematics of
  /// the reported joints), as perception::reconstruct_held_stone takes them; `site_points`
  /// then holds the same returns.
  std::vector<perception::GrappleScan> grapple_scans;
};

class SimLidarFeed {
 public:
  /// `machine` must outlive the feed.
  SimLidarFeed(const model::MachineModel& machine, model::Transform site_T_base);

  // ---- worker side ----
  /// Blocks until the loop has delivered a scan of `duration_s` simulated seconds; nullopt when
  /// cancelled or after shutdown().
  std::optional<LidarScan> request_scan(double duration_s, const tasks::CancellationToken& cancel);

  // ---- simulation loop side ----
  /// A scan is requested and not complete yet: keep the LiDARs on and keep cycling.
  bool scan_wanted() const;
  /// One VLP-16 packet (sensor index into the machine's sensor mounts).
  void add_packet(std::size_t sensor, const sim::Vlp16Bytes& packet);
  /// End of a simulator step at `now`: the packets since the last call were fired at the
  /// machine state `q` (reported joints) and jaw `opening_m`.
  void end_step(hal::Time now, const model::JointVector& q, double opening_m);
  /// Releases every waiting request (nullopt); no scan is taken afterwards.
  void shutdown();
  /// Recording (loop side): while on, every step's points are appended to the sweep; switching
  /// it on starts a new sweep. The LiDARs must be active meanwhile (recording()).
  /// `grapple_radius_m` > 0: a spin recording; only returns within that distance of the grapple
  /// origin are kept, step by step as LidarScan::grapple_scans.
  void set_recording(bool on, double grapple_radius_m = 0.0);
  bool recording() const;
  /// The last sweep (worker side; a copy, possibly still growing while recording).
  LidarScan last_sweep() const;
  /// Sweeps started so far (the number of the last one: a worker tells a new sweep from one it
  /// has used already).
  std::size_t sweeps_started() const;

  std::size_t scans_taken() const;
  double simulated_scan_s() const;  ///< simulated time spent scanning, summed

  double min_range_m{1.5};
  double self_margin_m{0.05};

 private:
  void add_points(const std::vector<std::pair<std::size_t, sim::Vlp16Bytes>>& packets,
                  const model::JointVector& q, double opening_m, LidarScan& scan) const;

  const model::MachineModel& machine_;
  model::Transform site_T_base_;
  mutable std::mutex mutex_;
  std::condition_variable cv_;
  bool wanted_{false};
  bool ready_{false};
  bool shutdown_{false};
  bool busy_{false};  ///< a request is being served (one at a time)
  double want_s_{0.0};
  std::optional<hal::Time> started_;
  std::optional<hal::Time> last_step_end_;
  LidarScan scan_;
  std::vector<std::pair<std::size_t, sim::Vlp16Bytes>> pending_;  ///< loop thread only
  bool recording_{false};
  double grapple_radius_m_{0.0};
  LidarScan sweep_;
  std::optional<hal::Time> sweep_start_;
  std::size_t sweeps_{0};
  std::size_t scans_{0};
  double scan_s_{0.0};
};

}  // namespace drystone::firmware_like
