#include "drystone/sim/heap_sim_command.hpp"

#include "drystone/hal/can_uri.hpp"
#include "drystone/hal/cannelloni_bus.hpp"
#include "drystone/model/errors.hpp"
#include "drystone/sim/heap_simulator.hpp"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <spdlog/spdlog.h>
#include <sys/socket.h>
#include <unistd.h>
#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include <atomic>
#include <csignal>
#include <iostream>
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

// One debug command -> one JSON reply.
nlohmann::json handle_debug(HeapSimulator& sim, const std::string& line, bool& quit) {
  std::istringstream in(line);
  std::string cmd;
  in >> cmd;
  nlohmann::json r{{"ok", true}, {"command", cmd}, {"time_s", hal::to_seconds(sim.now())}};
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
  } else if (cmd == "stone" || cmd == "flip") {
    std::size_t i = 0;
    if (!(in >> i) || i >= sim.stone_count()) return {{"ok", false}, {"error", "bad stone index"}};
    if (cmd == "flip") r["flipped"] = sim.flip_stone(i);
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
  const model::SiteSpec site = model::load_site(o.site);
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

  HeapSimConfig config;
  config.seed = o.seed;
  config.lidars_enabled = !o.lidar.empty();
  HeapSimulator sim(site, machine, dbc, *bus, config);

  std::unique_ptr<UdpSocket> lidar_socket;
  std::array<sockaddr_in, 2> lidar_to{};
  if (!o.lidar.empty()) {
    lidar_to[0] = parse_address(o.lidar, "--lidar");
    lidar_to[1] = lidar_to[0];
    lidar_to[1].sin_port = htons(static_cast<std::uint16_t>(ntohs(lidar_to[0].sin_port) + 1));
    lidar_socket = std::make_unique<UdpSocket>();
    sim.set_lidar_sink([&](std::size_t sensor, const Vlp16Bytes& packet) {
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
  while (!g_stop && !quit) {
    if (o.duration_s > 0.0 && hal::to_seconds(sim.now() - sim_start) >= o.duration_s) break;
    sim.step();
    if (debug) {
      sockaddr_in from{};
      socklen_t from_len = sizeof from;
      const ssize_t n = ::recvfrom(debug->fd(), buffer.data(), buffer.size(), 0,
                                   reinterpret_cast<sockaddr*>(&from), &from_len);
      if (n > 0) {
        const std::string reply =
            handle_debug(sim, std::string(buffer.data(), static_cast<std::size_t>(n)), quit).dump();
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
  cmd->add_option("--urdf", options->urdf, "Machine URDF (default: config/machine/heap.urdf)");
  cmd->add_option("--dbc", options->dbc, "CAN database (default: hal/dbc/heap.dbc)");
  cmd->callback([options] { run(*options); });
}

}  // namespace drystone::sim
