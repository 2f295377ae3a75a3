#pragma once
/// @file spin_recorder.hpp
/// Records the in-grapple scan sequence of a held stone on the simulated HEAP (issue 4 item 3,
/// paper 3.2 "Reconstruction"): the arm brings the grapple in front of the horizontal VLP-16
/// (lidar_left), then for each station (a height offset and a tilt of the rotator by grapple roll
/// and pitch) the rotator turns the stone through full revolutions while the LiDAR packets are
/// decoded and every return near the grapple is kept, paired with the grapple pose at its firing
/// time. The result is what perception::reconstruct_held_stone() takes.
///
/// Control: the helper is the controller for the duration. It speaks the HEAP CAN protocol over
/// `controller_bus` (heartbeat Active, position commands to the stations, velocity commands on the
/// rotator for the spins, the grapple kept closed at closing_pressure_pa) and steps the simulator
/// in lockstep; it installs its own LiDAR sink and removes it (empty sink) when it returns.
/// It never opens the grapple.
///
/// Poses: the ray-cast scene is posed at the end of each control step, so a return fired during
/// step k hit the stone where it was at the end of step k; it is paired with that site_T_grapple
/// (the simulator's forward kinematics of its joint state, as the controller computes it from the
/// reported joints; the cabin pose's GNSS noise is left out because it moves the sensor and the
/// grapple alike and cancels in the grapple frame). Returns on the machine itself (arm links,
/// rotator, grapple housing, jaws; machine model at that step's joints, grown by
/// self_filter_margin_m) are removed here, since the links above the rotator move relative to the
/// grapple frame; the grapple's own geometry is also returned for the reconstruction's filter.
///
/// Frames: points in the site frame; the stations' reach and height in the base frame at the
/// current cabin slew (the slew is not moved). Units: SI (m, rad, Pa, s of simulated time).
/// Errors: status values, never exceptions: not holding a stone, a station the arm cannot reach,
/// the stone lost during the spin, no LiDARs. Deterministic for the same simulator state.

#include "drystone/hal/can_bus.hpp"
#include "drystone/hal/dbc.hpp"
#include "drystone/perception/reconstruction.hpp"
#include "drystone/perception/self_filter.hpp"
#include "drystone/sim/heap_simulator.hpp"

#include <string>
#include <vector>

namespace drystone::sim {

/// One pose of the rotator axis from which the stone is spun.
struct SpinStation {
  double height_offset_m{0.0};   ///< added to SpinRecordingPlan::height_m
  double roll_rad{0.0};          ///< grapple roll (tilts the rotator sideways), within +-0.698
  double pitch_offset_rad{0.0};  ///< added to the grapple pitch that makes the rotator vertical
};

struct SpinRecordingPlan {
  /// Grapple origin (jaw closing centre) in the base frame: `reach_m` ahead of the slew axis in
  /// the arm's plane, `height_m` above the base origin; the default puts a held stone about 3.6 m
  /// in front of lidar_left (roof height 3.2 m), inside its +-15 deg fan.
  double reach_m{4.0};
  double height_m{3.05};
  /// Stations in order; each is visited, then spun `revolutions` times. The default: the rotator
  /// vertical at three heights, tilted +-35 deg sideways, and pitched forward and back.
  std::vector<SpinStation> stations{{0.0, 0.0, 0.0},  {0.06, 0.0, 0.0},  {-0.06, 0.0, 0.0},
                                    {0.0, 0.61, 0.0}, {0.0, -0.61, 0.0}, {0.0, 0.0, 0.5},
                                    {0.0, 0.0, -0.35}};
  double revolutions{1.0};
  double yaw_rate_rad_s{0.6};  ///< rotator speed during the spins (limit 0.898)
  double keep_radius_m{1.3};   ///< returns farther than this from the grapple origin are dropped
  double self_filter_margin_m{0.03};
  double closing_pressure_pa{30.0e6};
  double move_timeout_s{30.0};      ///< per station move (simulated time)
  double move_tolerance_rad{0.01};  ///< joint error (rad or m) that counts as arrived
};

enum class SpinRecordingStatus {
  kOk,
  kNotHolding,   ///< the grapple holds no stone at the start
  kNoLidars,     ///< the simulator runs without LiDARs
  kUnreachable,  ///< no joint solution for a station, or the arm did not get there in time
  kStoneLost,    ///< the stone slipped out during the recording (scans so far are kept)
};
const char* to_string(SpinRecordingStatus status);

struct SpinRecording {
  SpinRecordingStatus status{SpinRecordingStatus::kNotHolding};
  std::vector<perception::GrappleScan>
      scans;  ///< site-frame returns + site_T_grapple, in time order
  /// The grapple housing and jaws at the held opening, grapple frame (for reconstruct_held_stone).
  std::vector<perception::ConvexPolytope> grapple_geometry;
  std::size_t stone{0};         ///< index of the held stone in the simulator
  std::size_t points{0};        ///< returns kept
  std::size_t dropped_self{0};  ///< returns on the machine removed
  std::size_t stations_done{0};
  double simulated_s{0.0};
  std::string message;
};

/// Runs the recording (see the file comment). `controller_bus` is the controller's end of the bus
/// the simulator was built with; `dbc` the same DBC.
SpinRecording record_spin_scan(HeapSimulator& sim, hal::CanBus& controller_bus, const hal::Dbc& dbc,
                               const SpinRecordingPlan& plan = {});

}  // namespace drystone::sim
