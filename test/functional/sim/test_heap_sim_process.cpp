// Two processes: `drystone heap-sim` as a child and this test as the controller, exchanging CAN in
// the cannelloni format over 127.0.0.1. The client drives each joint through a trajectory and
// reads back states that track it within the model's dynamics; then it closes the grapple on a
// stone, lifts it, and (asked over the sim's debug channel) the stone rises with it.
// No sleeps: every wait is a poll() on a socket or pipe with a bounded timeout. The child is
// killed at the end of the suite whatever happens.
#include "drystone/hal/cannelloni_bus.hpp"
#include "drystone/sim/heap_simulator.hpp"
#include "sim_test_support.hpp"

#include <arpa/inet.h>
#include <gtest/gtest.h>
#include <netinet/in.h>
#include <poll.h>
#include <signal.h>
#include <spawn.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>
#include <nlohmann/json.hpp>

#include <fstream>

extern char** environ;

namespace ds = drystone::sim;
namespace dm = drystone::model;
namespace dh = drystone::hal;

namespace {

std::uint16_t free_udp_port() {
  const int fd = ::socket(AF_INET, SOCK_DGRAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  ::bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof a);
  socklen_t len = sizeof a;
  ::getsockname(fd, reinterpret_cast<sockaddr*>(&a), &len);
  ::close(fd);
  return ntohs(a.sin_port);
}

// The heap-sim child process; killed and reaped in the destructor.
class Child {
 public:
  explicit Child(const std::vector<std::string>& args) {
    int out[2];
    if (::pipe(out) != 0) throw std::runtime_error("pipe");
    posix_spawn_file_actions_t fa;
    posix_spawn_file_actions_init(&fa);
    posix_spawn_file_actions_adddup2(&fa, out[1], STDOUT_FILENO);
    posix_spawn_file_actions_addclose(&fa, out[0]);
    std::vector<char*> argv;
    for (const auto& a : args) argv.push_back(const_cast<char*>(a.c_str()));
    argv.push_back(nullptr);
    if (posix_spawn(&pid_, argv[0], &fa, nullptr, argv.data(), environ) != 0) pid_ = -1;
    posix_spawn_file_actions_destroy(&fa);
    ::close(out[1]);
    stdout_ = out[0];
  }
  ~Child() {
    if (pid_ > 0) {
      ::kill(pid_, SIGKILL);
      ::waitpid(pid_, nullptr, 0);
    }
    if (stdout_ >= 0) ::close(stdout_);
  }
  bool running() const { return pid_ > 0; }
  // One line of the child's stdout, or "" after timeout_ms.
  std::string read_line(int timeout_ms) {
    std::string line;
    const auto end = std::chrono::steady_clock::now() + std::chrono::milliseconds(timeout_ms);
    while (std::chrono::steady_clock::now() < end) {
      pollfd p{stdout_, POLLIN, 0};
      const int left = static_cast<int>(std::chrono::duration_cast<std::chrono::milliseconds>(
                                            end - std::chrono::steady_clock::now())
                                            .count());
      if (::poll(&p, 1, std::max(left, 1)) <= 0) continue;
      char c;
      if (::read(stdout_, &c, 1) != 1) return "";
      if (c == '\n') return line;
      line.push_back(c);
    }
    return "";
  }

 private:
  pid_t pid_{-1};
  int stdout_{-1};
};

// Debug channel client (UDP request/response on 127.0.0.1).
class Debug {
 public:
  explicit Debug(int port) : fd_(::socket(AF_INET, SOCK_DGRAM, 0)) {
    to_.sin_family = AF_INET;
    to_.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    to_.sin_port = htons(static_cast<std::uint16_t>(port));
  }
  ~Debug() { ::close(fd_); }
  nlohmann::json ask(const std::string& command) {
    ::sendto(fd_, command.data(), command.size(), 0, reinterpret_cast<sockaddr*>(&to_), sizeof to_);
    pollfd p{fd_, POLLIN, 0};
    if (::poll(&p, 1, 5000) <= 0) return {};
    char buf[8192];
    const ssize_t n = ::recv(fd_, buf, sizeof buf, 0);
    return n > 0 ? nlohmann::json::parse(std::string(buf, n), nullptr, false) : nlohmann::json{};
  }

 private:
  int fd_;
  sockaddr_in to_{};
};

const dm::MachineModel& machine() {
  static const dm::MachineModel m = dm::MachineModel::load(dm::default_machine_urdf_path());
  return m;
}

dm::Transform pose_from(const nlohmann::json& j) {
  const auto p = j["position"], q = j["quaternion_wxyz"];
  dm::Transform t = dm::Transform::Identity();
  t.linear() = Eigen::Quaterniond(q[0], q[1], q[2], q[3]).toRotationMatrix();
  t.translation() = dm::Vector3(p[0], p[1], p[2]);
  return t;
}

constexpr double kRate = 2.0;  // simulated seconds per wall second in the child

class HeapSimProcess : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    // The paper-wall site with 6 stones (fast start-up), written beside the build.
    const std::string site = std::string(DRYSTONE_BINARY_DIR) + "/heap-sim-functional-site.yaml";
    {
      std::ifstream in(std::string(DRYSTONE_SOURCE_DIR) + "/config/sites/paper-wall.yaml");
      std::string yaml((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
      yaml.replace(yaml.find("count: 40"), 9, "count: 6");
      std::ofstream(site) << yaml;
    }
    const std::uint16_t sim_port = free_udp_port();
    bus_ = new dh::CannelloniBus("127.0.0.1", sim_port, 0);
    const std::string uri = "cannelloni:127.0.0.1:" + std::to_string(bus_->local_port()) + ":" +
                            std::to_string(sim_port);
    child_ =
        new Child({std::string(DRYSTONE_BINARY_DIR) + "/bin/drystone", "heap-sim", "--site", site,
                   "--can", uri, "--rate", std::to_string(kRate), "--debug", "0", "--seed", "1"});
    const std::string ready = child_->read_line(90000);
    const auto j = nlohmann::json::parse(ready, nullptr, false);
    if (j.is_object() && j.value("ready", false)) debug_ = new Debug(j["debug_port"].get<int>());
    dbc_ = new dh::Dbc(dh::Dbc::from_file(dh::default_heap_dbc_path()));
    controller_ = new ds::testing::TestController(*bus_, *dbc_);
    controller_->start(now());
  }
  static void TearDownTestSuite() {
    delete controller_;
    delete debug_;
    delete child_;  // kills the child
    delete bus_;
    delete dbc_;
  }
  void SetUp() override { ASSERT_NE(debug_, nullptr) << "heap-sim did not report ready"; }

  static dh::Time now() { return dh::SteadyClock().now(); }
  // One controller cycle paced by the bus socket: wait (bounded) for machine frames, then send.
  static void cycle() {
    pollfd p{bus_->native_handle(), POLLIN, 0};
    (void)::poll(&p, 1, 10);
    controller_->cycle(now());
  }
  static void run_wall(double seconds) {
    const auto end = std::chrono::steady_clock::now() + std::chrono::duration<double>(seconds);
    while (std::chrono::steady_clock::now() < end) cycle();
  }
  // Streams a position target; true once the joints are within tol. Tracks the peak velocity.
  static bool track(const dm::JointVector& target, double timeout_wall_s, double tol,
                    dm::JointVector* peak = nullptr) {
    controller_->arm_command = {dh::JointCommandMode::kPosition, target};
    const auto end =
        std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_wall_s);
    while (std::chrono::steady_clock::now() < end) {
      cycle();
      const auto js = controller_->joints(now());
      if (!js.valid) continue;
      if (peak)
        for (std::size_t i = 0; i < dm::kJointCount; ++i)
          (*peak)[i] = std::max((*peak)[i], std::abs(js.velocity[i]));
      if (ds::testing::max_joint_error(js.position, target) < tol) return true;
    }
    return false;
  }

  static inline dh::CannelloniBus* bus_{nullptr};
  static inline Child* child_{nullptr};
  static inline Debug* debug_{nullptr};
  static inline dh::Dbc* dbc_{nullptr};
  static inline ds::testing::TestController* controller_{nullptr};
};

}  // namespace

TEST_F(HeapSimProcess, EachJointTracksATrajectoryWithinTheModelDynamics) {
  run_wall(0.3);
  auto js = controller_->joints(now());
  ASSERT_TRUE(js.valid) << "no joint states over cannelloni";
  const std::array<double, dm::kJointCount> delta = {0.5, -0.2, 0.25, 0.6, 0.3, 0.3, 0.8};
  for (std::size_t j = 0; j < dm::kJointCount; ++j) {
    dm::JointVector target = controller_->joints(now()).position;
    target[j] += delta[j];
    const auto& l = machine().joint_limits()[j];
    const double tau = machine().joint_dynamics()[j].time_constant_s;
    // Model bound: accelerate, cruise, brake, settle the lag; generous factor for the 2 mm tail.
    const double model_time =
        std::abs(delta[j]) / l.max_velocity + l.max_velocity / l.max_acceleration + 8 * tau;
    dm::JointVector peak{};
    const auto start = std::chrono::steady_clock::now();
    EXPECT_TRUE(track(target, 2.0 * model_time / kRate + 2.0, 0.005, &peak)) << dm::kJointNames[j];
    const double sim_elapsed =
        kRate * std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    EXPECT_LT(sim_elapsed, 2.0 * model_time + 1.0) << dm::kJointNames[j];
    EXPECT_LE(peak[j], l.max_velocity + 1e-3) << dm::kJointNames[j];
    EXPECT_GT(peak[j], 0.3 * std::min(l.max_velocity, std::abs(delta[j]))) << dm::kJointNames[j];
  }
}

TEST_F(HeapSimProcess, ClosesOnAStoneLiftsItAndTheStoneRises) {
  const auto status = debug_->ask("status");
  ASSERT_TRUE(status.is_object());
  std::vector<dm::Transform> poses;
  std::vector<dm::Vector3> extents;
  const std::size_t n = status["stones"].get<std::size_t>();
  // Extents are those of the site's generated inventory (same seed, same stones).
  const auto inventory =
      dm::build_inventory(ds::testing::small_site(static_cast<int>(n)).inventory);
  for (std::size_t i = 0; i < n; ++i) {
    poses.push_back(pose_from(debug_->ask("stone " + std::to_string(i))["pose"]));
    extents.push_back(inventory[i].extents());
  }
  const dm::Transform site_T_base = ds::testing::small_site().machine.site_T_base();
  const auto plan = ds::testing::plan_grasp(machine(), site_T_base, poses, extents,
                                            controller_->joints(now()).position);
  ASSERT_TRUE(plan);
  const double z0 = poses[plan->stone].translation().z();
  controller_->grapple_command = {dh::GrappleMode::kOpen, plan->open_m, 0.0};
  ASSERT_TRUE(track(plan->above, 15.0, 0.01));
  run_wall(0.6);
  ASSERT_TRUE(track(plan->at, 10.0, 0.01));
  controller_->grapple_command = {dh::GrappleMode::kClose, 0.0, 30e6};
  const auto end = std::chrono::steady_clock::now() + std::chrono::seconds(5);
  while (std::chrono::steady_clock::now() < end && !controller_->grapple(now()).holding) cycle();
  ASSERT_TRUE(controller_->grapple(now()).holding) << "the grapple reports no grip";
  ASSERT_TRUE(track(plan->lifted, 10.0, 0.01));
  const auto stone = debug_->ask("stone " + std::to_string(plan->stone));
  EXPECT_TRUE(stone["held"].get<bool>());
  EXPECT_GT(pose_from(stone["pose"]).translation().z() - z0, 0.9);
  EXPECT_EQ(debug_->ask("status")["frames_rejected"].get<int>(), 0);
}
