#include "drystone/sim/heap_sim_command.hpp"

#include "drystone/hal/can_uri.hpp"
#include "drystone/hal/cannelloni_bus.hpp"
#include "drystone/hal/lockstep_bus.hpp"
#include "drystone/model/errors.hpp"
#include "drystone/sim/heap_simulator.hpp"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <poll.h>
#include <spdlog/spdlog.h>
#include <sys/socket.h>
#include <unistd.h>
#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include <atomic>
#include <csignal>
#include <iostream>
#include <optional>
#include <sstream>
#include <thread>

namespace drystone::sim {

namespace {

std::atomic<bool> g_stop{false};
extern "C" void on_signal(int) {
  g_stop = true;
}

struct Options {
  std::string site;
  std::string can;
  std::string lidar;
  std::uint64_t seed{0};
  double rate{1.0};
  double duration_s{0.0};
  int debug_port{-1};
  std::string urdf;
  std::string dbc;
  bool lockstep{false};
  std::size_t stones{0};  ///< 0: the site's inventory count
  std::optional<std::uint64_t> inventory_seed;
};

// A non-blocking UDP socket; closes itself.
class UdpSocket {
 public:
  UdpSocket() {
    fd_ = ::socket(AF_INET, SOCK_DGRAM | SOCK_NONBLOCK | SOCK_CLOEXEC, 0);
    if (fd_ < 0) throw std::runtime_error("heap-sim: cannot create a UDP socket");
  }
  ~UdpSocket() {
    if (fd_ >= 0) ::close(fd_);
  }
  UdpSocket(const UdpSocket&) = delete;
  UdpSocket& operator=(const UdpSocket&) = delete;
  int fd() const { return fd_; }

 private:
  int fd_{-1};
};

sockaddr_in parse_address(const std::string& text, const char* option) {
  const auto colon = text.rfind(':');
  sockaddr_in a{};
  a.sin_family = AF_INET;
  int port = -1;
  if (colon != std::string::npos) {
    try {
      port = std::stoi(text.substr(colon + 1));
    } catch (const std::exception&) {
      port = -1;
    }
  }
  if (colon == std::string::npos || port <= 0 || port > 65534 ||
      ::inet_pton(AF_INET, text.substr(0, colon).c_str(), &a.sin_addr) != 1) {
    throw InputError(std::string("heap-sim: ") + option + ": expected IPV4:PORT (got '" + text +
                     "')");
  }
  a.sin_port = htons(static_cast<std::uint16_t>(port));
  return a;
}

nlohmann::json pose_json(const model::Transform& t) {
  const Eigen::Quaterniond q(t.linear());
  return {{"position", {t.translation().x(), t.translation().y(), t.translation().z()}},
          {"quaternion_wxyz", {q.w(), q.x(), q.y(), q.z()}}};
}

// What a lockstep step needs beyond the simulator: the counting bus and the LiDAR packet totals.
struct Lockstep {
  hal::LockstepBus* bus{nullptr};  ///< null: not in lockstep mode
  std::array<std::uint64_t, 2> lidar_packets{};
  std::uint64_t frames_missing{0};  ///< steps taken before every announced frame had arrived
};

// The ground truth a lockstep controller reads after each step: time, the totals of frames and
// LiDAR packets sent so far, the joints, the grip, and every pose as position + row-major
// rotation matrix (12 numbers; JSON doubles round-trip, so the controller sees the simulator's
// poses bit for bit), and the stones the machine touched during the step.
nlohmann::json truth_json(const HeapSimulator& sim, const Lockstep& lockstep) {
  nlohmann::json r{{"ok", true},
                   {"command", "truth"},
                   {"time_ns", sim.now().count()},
                   {"frames_sent", lockstep.bus ? lockstep.bus->frames_sent() : 0},
                   {"lidar_packets", lockstep.lidar_packets}};
  const auto q = sim.joint_positions();
  r["joints"] = std::vector<double>(q.begin(), q.end());
  r["opening_m"] = sim.grapple_opening();
  r["held_stone"] = sim.held_stone() ? static_cast<long>(*sim.held_stone()) : -1L;
  auto pose12 = [](const model::Transform& t) {
    std::vector<double> v{t.translation().x(), t.translation().y(), t.translation().z()};
    for (int row = 0; row < 3; ++row)
      for (int col = 0; col < 3; ++col) v.push_back(t.linear()(row, col));
    return v;
  };
  r["grapple"] = pose12(sim.site_T_grapple());
  nlohmann::json stones = nlohmann::json::array();
  for (std::size_t i = 0; i < sim.stone_count(); ++i) stones.push_back(pose12(sim.stone_pose(i)));
  r["stones"] = std::move(stones);
  nlohmann::json contacts = nlohmann::json::array();  // [stone, by_held_stone 0|1, force N]
  for (const MachineContact& c : sim.machine_contacts())
    contacts.push_back({c.stone, c.by_held_stone ? 1 : 0, c.max_normal_force_N});
  r["machine_contacts"] = std::move(contacts);
  return r;
}

// `step FRAMES LIDAR`: waits until FRAMES controller frames (a running total) have arrived,
// turns the LiDARs on or off, steps once and replies with the ground truth the controller's
// simulation loop reads (every stone's pose, exactly: JSON doubles round-trip) and the totals
// of frames and packets sent so far, so the controller in turn waits for all of them.
nlohmann::json handle_step(HeapSimulator& sim, Lockstep& lockstep, std::istringstream& in) {
  if (lockstep.bus == nullptr)
    return {{"ok", false}, {"error", "step needs --lockstep (the simulation runs by itself)"}};
  std::uint64_t frames = 0;
  int lidar = 0;
  if (!(in >> frames >> lidar))
    return {{"ok", false}, {"error", "expected: step FRAMES_SENT LIDAR(0|1)"}};
  if (!lockstep.bus->await_received(frames, std::chrono::milliseconds(2000))) {
    ++lockstep.frames_missing;
    spdlog::warn("heap-sim: step at t = {:.2f} s with {} of {} controller frames",
                 hal::to_seconds(sim.now()), lockstep.bus->frames_received(), frames);
  }
  sim.set_lidars_active(lidar != 0);
  sim.step();
  return truth_json(sim, lockstep);
}

// One debug command -> one JSON reply.
nlohmann::json handle_debug(HeapSimulator& sim, Lockstep& lockstep, const std::string& line,
                            bool& quit) {
  std::istringstream in(line);
  std::string cmd;
  in >> cmd;
  nlohmann::json r{{"ok", true},
                   {"command", cmd},
                   {"time_s", hal::to_seconds(sim.now())},
                   {"time_ns", sim.now().count()}};
  if (cmd == "step") return handle_step(sim, lockstep, in);
  if (cmd == "truth") return truth_json(sim, lockstep);
  if (cmd == "status") {
    const auto q = sim.joint_positions();
    r["joints"] = std::vector<double>(q.begin(), q.end());
    r["opening_m"] = sim.grapple_opening();
    r["holding"] = sim.grapple_holding();
    r["held_stone"] = sim.held_stone() ? static_cast<long>(*sim.held_stone()) : -1L;
    r["controller_timed_out"] = sim.controller_timed_out();
    r["arm_holding"] = sim.arm_holding();
    r["stones"] = sim.stone_count();
    r["grapple"] = pose_json(sim.site_T_grapple());
    r["frames_rejected"] = sim.counters().frames_rejected;
    r["lockstep_frames_missing"] = lockstep.frames_missing;
  } else if (cmd == "stone" || cmd == "flip") {
    std::size_t i = 0;
    if (!(in >> i) || i >= sim.stone_count()) return {{"ok", false}, {"error", "bad stone index"}};
    if (cmd == "flip") {
      // `flip I` turns it about its long axis; `flip I X Y Z` lays that side (stone frame) down.
      model::Vector3 face;
      if (in >> face.x() >> face.y() >> face.z()) {
        if (!(face.norm() > 1e-9)) return {{"ok", false}, {"error", "face direction is zero"}};
        r["flipped"] = sim.flip_stone(i, face.normalized());
      } else {
        r["flipped"] = sim.flip_stone(i);
      }
    }
    r["index"] = i;
    r["id"] = sim.stone(i).id;
    r["mass_kg"] = sim.stone(i).mass();
    r["held"] = sim.held_stone() == i;
    r["pose"] = pose_json(sim.stone_pose(i));
  } else if (cmd == "slip" || cmd == "silent") {
    int on = 0;
    if (!(in >> on)) return {{"ok", false}, {"error", "expected 0 or 1"}};
    (cmd == "slip" ? sim.faults().slip : sim.faults().machine_silent) = on != 0;
  } else if (cmd == "quit") {
    quit = true;
  } else {
    return {{"ok", false}, {"error", "unknown command '" + cmd + "'"}};
  }
  return r;
}

void run(const Options& o) {
  model::SiteSpec site = model::load_site(o.site);
  // The same overrides as `drystone simulate --stones/--seed`, so that a controller starting this
  // process sees the inventory it built itself.
  if (o.stones > 0) site.inventory.count = o.stones;
  if (o.inventory_seed) site.inventory.seed = *o.inventory_seed;
  const model::MachineModel machine = model::MachineModel::load(
      o.urdf.empty() ? model::default_machine_urdf_path() : std::filesystem::path(o.urdf));
  const hal::Dbc dbc = [&] {
    try {
      return hal::Dbc::from_file(o.dbc.empty() ? hal::default_heap_dbc_path() : o.dbc);
    } catch (const hal::DbcError& e) {
      throw InputError(e.what());  // a bad DBC is bad input: exit status 2
    }
  }();
  std::unique_ptr<hal::CanBus> bus;
  try {
    bus = hal::open_can_bus(o.can);
  } catch (const std::invalid_argument& e) {
    throw InputError(std::string("heap-sim: --can: ") + e.what());
  }

  if (o.lockstep && o.debug_port < 0)
    throw InputError("heap-sim: --lockstep needs --debug (the step commands come on that port)");
  HeapSimConfig config;
  config.seed = o.seed;
  config.lidars_enabled = !o.lidar.empty();
  // In lockstep the simulator sees the bus through the counting wrapper.
  std::optional<hal::LockstepBus> lockstep_bus;
  if (o.lockstep) lockstep_bus.emplace(*bus);
  HeapSimulator sim(site, machine, dbc,
                    lockstep_bus ? static_cast<hal::CanBus&>(*lockstep_bus) : *bus, config);
  Lockstep lockstep;
  if (lockstep_bus) {
    lockstep.bus = &*lockstep_bus;
    sim.set_lidars_active(false);  // until a step asks for them
  }

  std::unique_ptr<UdpSocket> lidar_socket;
  std::array<sockaddr_in, 2> lidar_to{};
  if (!o.lidar.empty()) {
    lidar_to[0] = parse_address(o.lidar, "--lidar");
    lidar_to[1] = lidar_to[0];
    lidar_to[1].sin_port = htons(static_cast<std::uint16_t>(ntohs(lidar_to[0].sin_port) + 1));
    lidar_socket = std::make_unique<UdpSocket>();
    sim.set_lidar_sink([&](std::size_t sensor, const Vlp16Bytes& packet) {
      ++lockstep.lidar_packets[sensor % 2];
      // A full socket buffer drops the packet, as a real sensor's network would.
      (void)::sendto(lidar_socket->fd(), packet.data(), packet.size(), 0,
                     reinterpret_cast<const sockaddr*>(&lidar_to[sensor % 2]), sizeof(sockaddr_in));
    });
  }

  std::unique_ptr<UdpSocket> debug;
  int debug_port = -1;
  if (o.debug_port >= 0) {
    debug = std::make_unique<UdpSocket>();
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    a.sin_port = htons(static_cast<std::uint16_t>(o.debug_port));
    if (::bind(debug->fd(), reinterpret_cast<sockaddr*>(&a), sizeof a) != 0) {
      throw std::runtime_error("heap-sim: cannot bind the debug port " +
                               std::to_string(o.debug_port));
    }
    socklen_t len = sizeof a;
    ::getsockname(debug->fd(), reinterpret_cast<sockaddr*>(&a), &len);
    debug_port = ntohs(a.sin_port);
  }

  int can_local_port = -1;
  if (const auto* c = dynamic_cast<const hal::CannelloniBus*>(bus.get()))
    can_local_port = c->local_port();
  std::cout << nlohmann::json{{"ready", true},
                              {"can", o.can},
                              {"can_local_port", can_local_port},
                              {"debug_port", debug_port},
                              {"lockstep", o.lockstep},
                              {"stones", sim.stone_count()}}
                   .dump()
            << std::endl;

  std::signal(SIGINT, on_signal);
  std::signal(SIGTERM, on_signal);
  // Pacing is the only place that reads the wall clock: the simulation steps in lockstep.
  const auto wall_start = std::chrono::steady_clock::now();
  const hal::Time sim_start = sim.now();
  bool quit = false;
  std::array<char, 512> buffer{};
  if (o.lockstep) {
    // Steps come from the controller only; between them the world stands still (planning takes
    // no simulated time). The poll timeout only lets a signal end the wait.
    while (!g_stop && !quit) {
      pollfd p{debug->fd(), POLLIN, 0};
      if (::poll(&p, 1, 100) <= 0) continue;
      sockaddr_in from{};
      socklen_t from_len = sizeof from;
      const ssize_t n = ::recvfrom(debug->fd(), buffer.data(), buffer.size(), 0,
                                   reinterpret_cast<sockaddr*>(&from), &from_len);
      if (n <= 0) continue;
      std::string reply =
          handle_debug(sim, lockstep, std::string(buffer.data(), static_cast<std::size_t>(n)), quit)
              .dump();
      // One reply is one datagram: a site too large for it gets an error, not silence.
      if (reply.size() > 65000)
        reply = nlohmann::json{{"ok", false},
                               {"error", "reply of " + std::to_string(reply.size()) +
                                             " bytes exceeds one UDP datagram (" +
                                             std::to_string(sim.stone_count()) + " stones)"}}
                    .dump();
      if (::sendto(debug->fd(), reply.data(), reply.size(), 0, reinterpret_cast<sockaddr*>(&from),
                   from_len) < 0)
        spdlog::error("heap-sim: debug reply of {} bytes not sent", reply.size());
    }
  }
  while (!o.lockstep && !g_stop && !quit) {
    if (o.duration_s > 0.0 && hal::to_seconds(sim.now() - sim_start) >= o.duration_s) break;
    sim.step();
    if (debug) {
      sockaddr_in from{};
      socklen_t from_len = sizeof from;
      const ssize_t n = ::recvfrom(debug->fd(), buffer.data(), buffer.size(), 0,
                                   reinterpret_cast<sockaddr*>(&from), &from_len);
      if (n > 0) {
        const std::string reply =
            handle_debug(sim, lockstep, std::string(buffer.data(), static_cast<std::size_t>(n)),
                         quit)
                .dump();
        (void)::sendto(debug->fd(), reply.data(), reply.size(), 0,
                       reinterpret_cast<sockaddr*>(&from), from_len);
      }
    }
    if (o.rate > 0.0) {
      const auto due =
          wall_start +
          std::chrono::duration_cast<std::chrono::steady_clock::duration>(
              std::chrono::duration<double>(hal::to_seconds(sim.now() - sim_start) / o.rate));
      std::this_thread::sleep_until(due);
    }
  }
  spdlog::info("heap-sim: stopped at t = {:.2f} s ({} frames sent, {} received, {} rejected)",
               hal::to_seconds(sim.now()), sim.counters().frames_sent,
               sim.counters().frames_received, sim.counters().frames_rejected);
}

}  // namespace

void add_heap_sim_command(CLI::App& app) {
  auto options = std::make_shared<Options>();
  auto* cmd = app.add_subcommand(
      "heap-sim", "Run the simulated HEAP (CAN + VLP-16 packets) as its own process");
  cmd->add_option("--site", options->site, "Site file (YAML)")->required();
  cmd->add_option("--can", options->can, "CAN URI, e.g. cannelloni:127.0.0.1:20000:20001")
      ->required();
  cmd->add_option("--lidar", options->lidar,
                  "VLP-16 packets to IPV4:PORT (left) and PORT+1 (right)");
  cmd->add_option("--seed", options->seed, "Seed of every simulated noise source");
  cmd->add_option("--rate", options->rate, "Simulated seconds per wall second (0 = unpaced)")
      ->check(CLI::NonNegativeNumber);
  cmd->add_option("--duration", options->duration_s,
                  "Stop after this many simulated seconds (0 = run)")
      ->check(CLI::NonNegativeNumber);
  cmd->add_option("--debug", options->debug_port, "Debug UDP port on 127.0.0.1 (0 = ephemeral)")
      ->check(CLI::Range(0, 65535));
  cmd->add_flag("--lockstep", options->lockstep,
                "Step only on `step` commands on the debug port (a controller drives the clock, as "
                "ArduPilot SITL's lockstep does); needs --debug");
  cmd->add_option("--stones", options->stones, "Use this many stones (the site's inventory count)")
      ->check(CLI::PositiveNumber);
  cmd->add_option("--inventory-seed", options->inventory_seed,
                  "Seed of the generated inventory (the site's inventory seed)");
  cmd->add_option("--urdf", options->urdf, "Machine URDF (default: config/machine/heap.urdf)");
  cmd->add_option("--dbc", options->dbc, "CAN database (default: hal/dbc/heap.dbc)");
  cmd->callback([options] { run(*options); });
}

}  // namespace drystone::sim
