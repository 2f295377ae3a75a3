#pragma once
/// @file heap_sim_command.hpp
/// `drystone heap-sim --site SITE --can URI [--lidar HOST:PORT] [--seed S] [--rate R]
///  [--duration S] [--debug PORT] [--urdf FILE] [--dbc FILE]`: runs the simulated HEAP as its own
/// process that a controller reaches only through CAN (the URI, e.g.
/// cannelloni:127.0.0.1:20000:20001) and VLP-16 UDP packets (lidar_left to HOST:PORT,
/// lidar_right to HOST:PORT+1; no --lidar: LiDARs off).
///
/// Pacing: --rate R runs R simulated seconds per wall-clock second (default 1; 0 = as fast as
/// possible). The simulation itself is lockstep and never reads the clock; only this loop does.
/// Start-up: once the world has settled and the first frames are sent, one JSON line goes to
/// stdout: {"ready":true,"can":URI,"can_local_port":P,"debug_port":D}.
///
/// Debug channel (--debug PORT, UDP on 127.0.0.1; 0 = an ephemeral port): one text command per
/// datagram, one JSON reply to the sender: "status", "stone I" (pose, held), "flip I" (turn stone
/// I over where it lies), "slip 0|1", "silent 0|1" (machine stops sending CAN), "quit".
/// SIGINT/SIGTERM end the loop cleanly.

namespace CLI {
class App;
}

namespace drystone::sim {

/// Adds the heap-sim subcommand to the drystone CLI.
void add_heap_sim_command(CLI::App& app);

}  // namespace drystone::sim
