// The two simulated machines `drystone simulate` can run against (simulated_heap.hpp).
#include "drystone/firmware_like/simulated_heap.hpp"

#include "drystone/hal/can_uri.hpp"
#include "drystone/hal/cannelloni_bus.hpp"
#include "drystone/hal/dbc.hpp"
#include "drystone/hal/inproc_bus.hpp"
#include "drystone/hal/lockstep_bus.hpp"
#include "drystone/model/errors.hpp"
#include "drystone/sim/heap_simulator.hpp"

#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <poll.h>
#include <signal.h>
#include <spdlog/spdlog.h>
#include <sys/prctl.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>
#include <nlohmann/json.hpp>

#include <array>
#include <chrono>
#include <cmath>
#include <cstring>
#include <sstream>
#include <stdexcept>
#include <thread>

namespace drystone::firmware_like {
namespace {

// ---- in this process -----------------------------------------------------------------------

class InProcessHeap final : public SimulatedHeap {
 public:
  InProcessHeap(const model::SiteSpec& site, const model::MachineModel& machine,
                const hal::Dbc& dbc, std::uint64_t seed, LidarSink sink)
      : machine_bus_(network_.open("can")),
        controller_bus_(network_.open("can")),
        heap_(site, machine, dbc, *machine_bus_, config(seed)) {
    heap_.set_lidars_active(false);
    heap_.set_lidar_sink(std::move(sink));
  }
  hal::CanBus& controller_bus() override { return *controller_bus_; }
  void step() override { heap_.step(); }
  hal::Time now() const override { return heap_.now(); }
  hal::Duration control_period() const override { return heap_.control_period(); }
  void set_lidars_active(bool active) override { heap_.set_lidars_active(active); }
  std::size_t stone_count() const override { return heap_.stone_count(); }
  const model::Stone& stone(std::size_t i) const override { return heap_.stone(i); }
  model::Transform stone_pose(std::size_t i) const override { return heap_.stone_pose(i); }
  std::optional<std::size_t> held_stone() const override { return heap_.held_stone(); }
  model::Transform site_T_grapple() const override { return heap_.site_T_grapple(); }
  double grapple_opening() const override { return heap_.grapple_opening(); }
  std::vector<sim::MachineContact> machine_contacts() const override {
    return heap_.machine_contacts();
  }
  model::JointVector joint_positions() const override { return heap_.joint_positions(); }
  bool flip_stone(std::size_t i, const model::Vector3& face_down) override {
    return heap_.flip_stone(i, face_down);
  }
  std::string description() const override { return "in-process simulator, in-process CAN bus"; }

 private:
  static sim::HeapSimConfig config(std::uint64_t seed) {
    sim::HeapSimConfig c;
    c.seed = seed;
    return c;
  }
  hal::InprocNetwork network_;
  std::unique_ptr<hal::InprocBus> machine_bus_, controller_bus_;
  sim::HeapSimulator heap_;
};

// ---- a heap-sim child process --------------------------------------------------------------

class Socket {
 public:
  Socket() : fd_(::socket(AF_INET, SOCK_DGRAM | SOCK_CLOEXEC, 0)) {
    if (fd_ < 0) throw std::runtime_error(std::string("simulate: socket: ") + std::strerror(errno));
  }
  ~Socket() { ::close(fd_); }
  Socket(const Socket&) = delete;
  Socket& operator=(const Socket&) = delete;
  int fd() const { return fd_; }
  /// Binds 127.0.0.1:port (0: a free one) and returns the port.
  std::uint16_t bind_loopback(std::uint16_t port) {
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    a.sin_port = htons(port);
    if (::bind(fd_, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0)
      throw std::runtime_error("simulate: cannot bind 127.0.0.1:" + std::to_string(port) + ": " +
                               std::strerror(errno));
    socklen_t len = sizeof a;
    ::getsockname(fd_, reinterpret_cast<sockaddr*>(&a), &len);
    return ntohs(a.sin_port);
  }

 private:
  int fd_;
};

// A free UDP port on loopback (bound and released: the child or our bus binds it next).
std::uint16_t free_port() {
  Socket s;
  return s.bind_loopback(0);
}

// Two consecutive free ports, bound (heap-sim sends lidar_left to P and lidar_right to P+1).
std::pair<std::unique_ptr<Socket>, std::unique_ptr<Socket>> bind_port_pair() {
  for (int attempt = 0; attempt < 50; ++attempt) {
    auto first = std::make_unique<Socket>();
    const std::uint16_t p = first->bind_loopback(0);
    if (p == 65535) continue;
    auto second = std::make_unique<Socket>();
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    a.sin_port = htons(static_cast<std::uint16_t>(p + 1));
    if (::bind(second->fd(), reinterpret_cast<sockaddr*>(&a), sizeof a) == 0)
      return {std::move(first), std::move(second)};
  }
  throw std::runtime_error("simulate: no two consecutive free UDP ports on 127.0.0.1");
}

// Position + row-major rotation matrix, as heap-sim's truth replies carry a pose.
model::Transform pose_from12(const nlohmann::json& j) {
  if (!j.is_array() || j.size() != 12)
    throw std::runtime_error("simulate: heap-sim sent a pose that is not 12 numbers: " + j.dump());
  model::Transform t = model::Transform::Identity();
  t.translation() = model::Vector3(j[0].get<double>(), j[1].get<double>(), j[2].get<double>());
  for (int row = 0; row < 3; ++row)
    for (int col = 0; col < 3; ++col) t.matrix()(row, col) = j[3 + 3 * row + col].get<double>();
  return t;
}

class ChildProcessHeap final : public SimulatedHeap {
 public:
  ChildProcessHeap(const model::SiteSpec& site, const ChildHeapOptions& o, LidarSink sink)
      : options_(o), sink_(std::move(sink)), stones_(model::build_inventory(site.inventory)) {
    // The URI names the controller's end: cannelloni:HOST:REMOTE:LOCAL on loopback.
    std::string host;
    std::uint16_t remote = 0, local = 0;
    parse_uri(o.can_uri, host, remote, local);
    // Our LiDAR sockets first (held, so the free CAN ports below cannot be theirs), so that the
    // child has somewhere to send from its first step.
    auto [left, right] = bind_port_pair();
    lidar_[0] = std::move(left);
    lidar_[1] = std::move(right);
    if (remote != 0 && remote == local)
      throw InputError("--can '" + o.can_uri + "': REMOTE_PORT and LOCAL_PORT must differ");
    const bool pick_remote = remote == 0, pick_local = local == 0;
    while (pick_remote && (remote == 0 || remote == local)) remote = free_port();
    while (pick_local && (local == 0 || local == remote)) local = free_port();
    for (auto& s : lidar_) {
      const int size = 8 << 20;  // a 20 ms step is ~30 packets; generous for a loaded machine
      (void)::setsockopt(s->fd(), SOL_SOCKET, SO_RCVBUF, &size, sizeof size);
      ::fcntl(s->fd(), F_SETFL, ::fcntl(s->fd(), F_GETFL) | O_NONBLOCK);
    }
    sockaddr_in lidar_address{};
    socklen_t len = sizeof lidar_address;
    ::getsockname(lidar_[0]->fd(), reinterpret_cast<sockaddr*>(&lidar_address), &len);
    const int lidar_port = ntohs(lidar_address.sin_port);

    bus_ = std::make_unique<hal::CannelloniBus>(host, remote, local);
    lockstep_ = std::make_unique<hal::LockstepBus>(*bus_);

    const std::string exe = o.executable.empty() ? "/proc/self/exe" : o.executable;
    std::vector<std::string> args{
        exe,
        "heap-sim",
        "--site",
        o.site_file,
        "--can",
        "cannelloni:" + host + ":" + std::to_string(local) + ":" + std::to_string(remote),
        "--lidar",
        "127.0.0.1:" + std::to_string(lidar_port),
        "--debug",
        "0",
        "--lockstep",
        "--seed",
        std::to_string(o.seed)};
    if (o.stones) args.insert(args.end(), {"--stones", std::to_string(*o.stones)});
    if (o.inventory_seed)
      args.insert(args.end(), {"--inventory-seed", std::to_string(*o.inventory_seed)});
    spawn(args);
    try {
      connect_debug();
      check_inventory();
      // The state after start-up settling, as step() reports it.
      read_truth(request("truth"));
    } catch (...) {
      stop_child();  // no simulator is left behind by a refused start
      throw;
    }
    description_ =
        "heap-sim child pid " + std::to_string(pid_) +
        " over cannelloni 127.0.0.1:" + std::to_string(local) + " <-> :" + std::to_string(remote) +
        ", VLP-16 packets to 127.0.0.1:" + std::to_string(lidar_port) + "/" +
        std::to_string(lidar_port + 1) + ", lockstep on debug port " + std::to_string(debug_port_);
  }

  ~ChildProcessHeap() override { stop_child(); }

  hal::CanBus& controller_bus() override { return *lockstep_; }

  void step() override {
    const auto r = request("step " + std::to_string(lockstep_->frames_sent()) + " " +
                           (lidars_active_ ? "1" : "0"));
    now_ = hal::Time{r.at("time_ns").get<std::int64_t>()};
    // Every frame the child sent so far is here before the controller cycles.
    const auto frames = r.at("frames_sent").get<std::uint64_t>();
    if (!lockstep_->await_received(frames, std::chrono::milliseconds(options_.reply_timeout_ms)))
      spdlog::warn("simulate: {} of {} CAN frames from heap-sim arrived (t = {:.2f} s)",
                   lockstep_->frames_received(), frames, hal::to_seconds(now_));
    receive_lidar(r.at("lidar_packets").get<std::array<std::uint64_t, 2>>());
    read_truth(r);
  }
  hal::Time now() const override { return now_; }
  // The child runs the default HeapSimConfig, as make_in_process_heap does.
  hal::Duration control_period() const override { return sim::HeapSimConfig{}.control_period; }
  void set_lidars_active(bool active) override { lidars_active_ = active; }
  std::size_t stone_count() const override { return stones_.size(); }
  const model::Stone& stone(std::size_t i) const override { return stones_.at(i); }
  model::Transform stone_pose(std::size_t i) const override { return poses_.at(i); }
  std::optional<std::size_t> held_stone() const override { return held_; }
  model::Transform site_T_grapple() const override { return grapple_; }
  double grapple_opening() const override { return opening_; }
  std::vector<sim::MachineContact> machine_contacts() const override { return contacts_; }
  model::JointVector joint_positions() const override { return joints_; }
  bool flip_stone(std::size_t i, const model::Vector3& face_down) override {
    std::ostringstream line;
    line.precision(17);
    line << "flip " << i << " " << face_down.x() << " " << face_down.y() << " " << face_down.z();
    const auto r = request(line.str());
    // The flip moved the stone: its new pose, until the next step's reply.
    read_truth(request("truth"));
    return r.at("flipped").get<bool>();
  }
  std::string description() const override { return description_; }

 private:
  static void parse_uri(const std::string& uri, std::string& host, std::uint16_t& remote,
                        std::uint16_t& local) {
    if (uri.rfind("cannelloni:", 0) != 0)
      throw InputError("--can '" + uri +
                       "': the heap-sim child speaks cannelloni (cannelloni:HOST:REMOTE:LOCAL); "
                       "use inproc for the in-process simulator");
    hal::CannelloniUri c;
    try {
      c = hal::parse_cannelloni_uri(uri);
    } catch (const std::invalid_argument& e) {
      throw InputError(std::string("--can: ") + e.what());
    }
    host = c.host, remote = c.remote_port, local = c.local_port;
    in_addr a{};
    if (::inet_pton(AF_INET, host.c_str(), &a) != 1 || (ntohl(a.s_addr) >> 24) != 127)
      throw InputError("--can '" + uri +
                       "': the heap-sim child runs on this machine: HOST must "
                       "be a 127.x.x.x address (got '" +
                       host + "')");
  }

  void spawn(const std::vector<std::string>& args) {
    int out[2];
    if (::pipe2(out, O_CLOEXEC) != 0)
      throw std::runtime_error(std::string("simulate: pipe: ") + std::strerror(errno));
    std::vector<char*> argv;
    for (const auto& a : args) argv.push_back(const_cast<char*>(a.c_str()));
    argv.push_back(nullptr);
    const pid_t parent = ::getpid();
    const pid_t pid = ::fork();
    if (pid < 0) throw std::runtime_error(std::string("simulate: fork: ") + std::strerror(errno));
    if (pid == 0) {
      // The child: dies with the controller (no orphaned simulator), stdout to the pipe.
      ::prctl(PR_SET_PDEATHSIG, SIGTERM);
      if (::getppid() != parent) ::_exit(127);
      ::dup2(out[1], STDOUT_FILENO);
      ::execv(argv[0], argv.data());
      ::_exit(127);
    }
    pid_ = pid;
    ::close(out[1]);
    std::string command;
    for (const auto& a : args) command += (command.empty() ? "" : " ") + a;
    spdlog::info("simulate: started heap-sim (pid {}): {}", pid_, command);
    // The child's ready message is a JSON line on its stdout; the lines before it and after it
    // are its log, forwarded.
    FILE* stream = ::fdopen(out[0], "r");
    char* line = nullptr;
    std::size_t capacity = 0;
    std::string last;
    bool ready = false;
    while (stream && !ready) {
      const ssize_t n = ::getline(&line, &capacity, stream);
      if (n <= 0) break;
      last.assign(line, static_cast<std::size_t>(n));
      while (!last.empty() && last.back() == '\n') last.pop_back();
      if (last.rfind("{", 0) == 0) {
        try {
          const auto j = nlohmann::json::parse(last);
          if (j.value("ready", false)) {
            debug_port_ = j.at("debug_port").get<int>();
            ready = debug_port_ > 0;
            continue;
          }
        } catch (const std::exception&) {
        }
      }
      spdlog::info("heap-sim: {}", last);
    }
    std::free(line);
    if (!ready) {
      if (stream) std::fclose(stream);
      int status = 0;
      ::waitpid(pid_, &status, 0);
      pid_ = -1;
      throw std::runtime_error("simulate: heap-sim did not start (exit status " +
                               std::to_string(WIFEXITED(status) ? WEXITSTATUS(status) : -1) +
                               ", last output '" + last + "'); see its messages above");
    }
    stdout_reader_ = std::thread([stream] {
      char* text = nullptr;
      std::size_t size = 0;
      ssize_t got;
      while ((got = ::getline(&text, &size, stream)) > 0)
        spdlog::info("heap-sim: {}", std::string(text, static_cast<std::size_t>(got - 1)));
      std::free(text);
      std::fclose(stream);
    });
  }

  // Asks the child to quit, gives it a second to log its counters, then makes sure it is gone.
  void stop_child() {
    if (pid_ > 0) {
      if (debug_) {
        try {
          send_line("quit");
        } catch (...) {
        }
      }
      for (int i = 0; i < 50; ++i) {
        if (::waitpid(pid_, nullptr, WNOHANG) == pid_) {
          pid_ = -1;
          break;
        }
        std::this_thread::sleep_for(std::chrono::milliseconds(20));
      }
      if (pid_ > 0) {
        ::kill(pid_, SIGKILL);
        ::waitpid(pid_, nullptr, 0);
        pid_ = -1;
      }
    }
    if (stdout_reader_.joinable()) stdout_reader_.join();  // ends at the pipe's end of file
  }

  void read_truth(const nlohmann::json& r) {
    now_ = hal::Time{r.at("time_ns").get<std::int64_t>()};
    const auto q = r.at("joints").get<std::vector<double>>();
    if (q.size() != joints_.size())
      throw std::runtime_error("simulate: heap-sim reported " + std::to_string(q.size()) +
                               " joints, expected " + std::to_string(joints_.size()));
    std::copy(q.begin(), q.end(), joints_.begin());
    opening_ = r.at("opening_m").get<double>();
    const long held = r.at("held_stone").get<long>();
    held_ = held >= 0 ? std::optional<std::size_t>(static_cast<std::size_t>(held)) : std::nullopt;
    grapple_ = pose_from12(r.at("grapple"));
    const auto& stones = r.at("stones");
    if (stones.size() != stones_.size())
      throw std::runtime_error("simulate: heap-sim reported " + std::to_string(stones.size()) +
                               " stones, expected " + std::to_string(stones_.size()));
    poses_.resize(stones_.size());
    for (std::size_t i = 0; i < poses_.size(); ++i) poses_[i] = pose_from12(stones[i]);
    contacts_.clear();
    for (const auto& c : r.at("machine_contacts")) {
      const auto i = c.at(0).get<std::size_t>();
      if (i >= stones_.size())
        throw std::runtime_error("simulate: heap-sim reported a contact with stone " +
                                 std::to_string(i) + " of " + std::to_string(stones_.size()));
      contacts_.push_back({i, c.at(1).get<int>() != 0, c.at(2).get<double>()});
    }
  }

  void connect_debug() {
    debug_ = std::make_unique<Socket>();
    debug_->bind_loopback(0);
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    a.sin_port = htons(static_cast<std::uint16_t>(debug_port_));
    if (::connect(debug_->fd(), reinterpret_cast<sockaddr*>(&a), sizeof a) != 0)
      throw std::runtime_error(std::string("simulate: connect to heap-sim: ") +
                               std::strerror(errno));
  }

  void check_inventory() {
    const auto r = request("status");
    if (r.at("stones").get<std::size_t>() != stones_.size())
      throw std::runtime_error("simulate: heap-sim has " + r.at("stones").dump() +
                               " stones, this controller " + std::to_string(stones_.size()) +
                               ": they loaded different inventories");
    for (std::size_t i = 0; i < stones_.size(); ++i) {
      const auto s = request("stone " + std::to_string(i));
      const auto id = s.at("id").get<std::string>();
      const double mass = s.at("mass_kg").get<double>();
      if (id != stones_[i].id || std::abs(mass - stones_[i].mass()) > 1e-6 * mass)
        throw std::runtime_error("simulate: heap-sim's stone " + std::to_string(i) + " is " + id +
                                 " (" + std::to_string(mass) + " kg), this controller's " +
                                 stones_[i].id + " (" + std::to_string(stones_[i].mass()) +
                                 " kg): they loaded different inventories");
    }
  }

  void send_line(const std::string& line) {
    if (::send(debug_->fd(), line.data(), line.size(), 0) < 0)
      throw std::runtime_error("simulate: heap-sim debug port: " +
                               std::string(std::strerror(errno)));
  }

  nlohmann::json request(const std::string& line) {
    send_line(line);
    pollfd p{debug_->fd(), POLLIN, 0};
    const int ready = ::poll(&p, 1, options_.reply_timeout_ms);
    if (ready <= 0) {
      int status = 0;
      const bool gone = ::waitpid(pid_, &status, WNOHANG) == pid_;
      if (gone) pid_ = -1;
      throw std::runtime_error("simulate: heap-sim " +
                               std::string(gone ? "exited" : "did not answer") + " ('" + line +
                               "' after " + std::to_string(options_.reply_timeout_ms) + " ms)");
    }
    reply_.resize(65536);
    const ssize_t n = ::recv(debug_->fd(), reply_.data(), reply_.size(), 0);
    if (n <= 0)
      throw std::runtime_error("simulate: heap-sim debug port: no reply to '" + line + "'");
    auto j = nlohmann::json::parse(reply_.begin(), reply_.begin() + n);
    if (!j.value("ok", false))
      throw std::runtime_error("simulate: heap-sim refused '" + line +
                               "': " + j.value("error", std::string("?")));
    return j;
  }

  void receive_lidar(const std::array<std::uint64_t, 2>& totals) {
    const auto deadline =
        std::chrono::steady_clock::now() + std::chrono::milliseconds(options_.reply_timeout_ms);
    sim::Vlp16Bytes packet{};
    for (std::size_t sensor = 0; sensor < 2; ++sensor) {
      while (packets_[sensor] < totals[sensor]) {
        const ssize_t n = ::recv(lidar_[sensor]->fd(), packet.data(), packet.size(), 0);
        if (n == static_cast<ssize_t>(packet.size())) {
          ++packets_[sensor];
          if (sink_) sink_(sensor, packet);
          continue;
        }
        if (n >= 0) continue;  // not a VLP-16 data packet: ignored (not counted by the child)
        if (std::chrono::steady_clock::now() > deadline) {
          spdlog::warn("simulate: {} VLP-16 packets of sensor {} lost",
                       totals[sensor] - packets_[sensor], sensor);
          packets_[sensor] = totals[sensor];
          break;
        }
        pollfd p{lidar_[sensor]->fd(), POLLIN, 0};
        (void)::poll(&p, 1, 50);
      }
    }
  }

  ChildHeapOptions options_;
  LidarSink sink_;
  std::vector<model::Stone> stones_;
  std::vector<model::Transform> poses_;
  std::vector<sim::MachineContact> contacts_;
  std::optional<std::size_t> held_;
  model::Transform grapple_{model::Transform::Identity()};
  double opening_{0.0};
  model::JointVector joints_{};
  hal::Time now_{0};
  bool lidars_active_{false};
  std::array<std::unique_ptr<Socket>, 2> lidar_;
  std::array<std::uint64_t, 2> packets_{};
  std::unique_ptr<hal::CannelloniBus> bus_;
  std::unique_ptr<hal::LockstepBus> lockstep_;
  std::unique_ptr<Socket> debug_;
  int debug_port_{-1};
  pid_t pid_{-1};
  std::thread stdout_reader_;
  std::vector<char> reply_;
  std::string description_;
};

}  // namespace

std::unique_ptr<SimulatedHeap> make_in_process_heap(const model::SiteSpec& site,
                                                    const model::MachineModel& machine,
                                                    const hal::Dbc& dbc, std::uint64_t seed,
                                                    LidarSink sink) {
  return std::make_unique<InProcessHeap>(site, machine, dbc, seed, std::move(sink));
}

std::unique_ptr<SimulatedHeap> make_child_process_heap(const model::SiteSpec& site,
                                                       const ChildHeapOptions& options,
                                                       LidarSink sink) {
  return std::make_unique<ChildProcessHeap>(site, options, std::move(sink));
}

}  // namespace drystone::firmware_like
