// bench_control_cycle: the controller's control cycle on the HAL mock.
//  - ControlCycleCost: CPU time of one Runtime::cycle() while streaming a trajectory.
//  - CyclePeriodJitter: the real-time loop (run_realtime, steady clock, 50 Hz) for 2 s; counters
//    give the cycle start error against the schedule (mean/p99/max, us).
//  - HeartbeatLossToStop: the machine falls silent while the arm follows a lift trajectory, on
//    the real clock at 50 Hz; counters give the time from the last machine sample received to
//    the first stop command and to the SafeStop transition (ms), and from the first missed
//    sample to the stop command; the deadman is 100 ms (DBC), samples come every 20 ms.
#include <benchmark/benchmark.h>

#include <algorithm>
#include <cmath>
#include <numeric>
#include <thread>

#include "drystone/firmware_like/runtime_loop.hpp"
#include "drystone/hal/mock/mock_machine.hpp"

namespace dh = drystone::hal;
namespace dt = drystone::tasks;
namespace fl = drystone::firmware_like;
using namespace std::chrono_literals;

namespace {

class World final : public dt::WorldService {
 public:
  dt::SurveyResult survey(const dt::CancellationToken&) override {
    return {dt::ServiceStatus::kOk, {"s1"}, {}};
  }
  dt::DigitizeTarget digitize_next(const dt::CancellationToken&) override {
    dt::DigitizeTarget t;
    t.status = dt::ServiceStatus::kOk;
    return t;
  }
  dt::ServiceStatus reconstruct_held(const std::string&, const dt::CancellationToken&) override {
    return dt::ServiceStatus::kOk;
  }
  dt::ServiceStatus locate_digitized(const std::string&, const dt::CancellationToken&) override {
    return dt::ServiceStatus::kOk;
  }
  dt::PlacementResult plan_placement(std::size_t, const dt::AvoidByStone&,
                                     const dt::CancellationToken&) override {
    dt::PlacementResult r;
    r.status = dt::ServiceStatus::kOk;
    r.ranked.push_back({"s1", drystone::model::Transform::Identity(), 0.1, ""});
    return r;
  }
  dt::PlacementResult plan_placement_for(const std::string& id,
                                         const std::vector<drystone::model::Vector3>&, std::size_t,
                                         const dt::CancellationToken&) override {
    dt::PlacementResult r;
    r.status = dt::ServiceStatus::kOk;
    r.ranked.push_back({id, drystone::model::Transform::Identity(), 0.1, ""});
    return r;
  }
  void exclude_stone(const std::string&) override {}
  dt::ServiceStatus relocalize(const std::string&, const dt::CancellationToken&) override {
    return dt::ServiceStatus::kOk;
  }
  dt::ServiceStatus relocalize_stone(const std::string&, const dt::CancellationToken&) override {
    return dt::ServiceStatus::kOk;
  }
  dt::ServiceStatus localize_in_grapple(const std::string&, const dt::CancellationToken&) override {
    return dt::ServiceStatus::kOk;
  }
};

dt::Trajectory line(const drystone::model::JointVector& start, std::size_t joint, double delta,
                    double duration) {
  dt::Trajectory t;
  for (int i = 0; i <= 50; ++i) {
    dt::TrajectoryPoint p{duration * i / 50.0, start};
    p.position[joint] += delta * i / 50.0;
    t.points.push_back(p);
  }
  return t;
}

class Motion final : public dt::GraspMotionService {
 public:
  dt::GraspPlan plan_grasp(const dt::GraspRequest& r, const dt::CancellationToken&) override {
    dt::GraspPlan p;
    p.status = dt::ServiceStatus::kOk;
    p.approach = line(r.start, 1, -0.05, 1.0);
    return p;
  }
  dt::MotionPlan plan_motion(const dt::MotionRequest& r, const dt::CancellationToken&) override {
    dt::MotionPlan p;
    p.status = dt::ServiceStatus::kOk;
    p.trajectory = line(r.start, 1, 0.5, 100.0);  // a long lift: still moving when silenced
    return p;
  }
};

dh::mock::MockConfig mock_config() {
  dh::mock::MockConfig c;
  for (auto& l : c.joint_limits) l = {-3.0, 3.0, 1.0, 2.0, false};
  c.initial_position = {0.0, -0.5, 1.2, 0.5, 0.8, 0.0, 0.0};
  return c;
}

struct Rig {
  Rig()
      : machine(mock_config()), link(fl::make_mock_link(machine)), executor(time, 2), log(nullptr) {
    runtime =
        std::make_unique<fl::Runtime>(*link, executor, world, motion, log, fl::RuntimeConfig{});
    machine.set_object_between_jaws(0.6);
    (void)runtime->start(t);
  }
  void cycle(dh::Time now) {
    t = now;
    time.set(now);
    runtime->cycle(now);
    while (executor.active_runs() > 0) std::this_thread::yield();
  }
  /// Fake time until the arm follows the lift trajectory.
  void to_lift() {
    runtime->post_command("start");
    while (!(runtime->machine().state() == drystone::fsm::State::kLift && runtime->following()))
      cycle(t + 20ms);
    for (int i = 0; i < 25; ++i) cycle(t + 20ms);
  }
  dh::mock::MockMachine machine;
  std::unique_ptr<fl::MachineLink> link;
  World world;
  Motion motion;
  dt::ManualTime time;
  dt::Executor executor;
  fl::EventLog log;
  std::unique_ptr<fl::Runtime> runtime;
  dh::Time t{0};
};

double percentile(std::vector<double> v, double p) {
  if (v.empty()) return 0.0;
  std::sort(v.begin(), v.end());
  return v[static_cast<std::size_t>(p * static_cast<double>(v.size() - 1))];
}

void ControlCycleCost(benchmark::State& state) {
  Rig rig;
  rig.to_lift();
  for (auto _ : state) rig.cycle(rig.t + 20ms);
  state.counters["following"] = rig.runtime->following() ? 1 : 0;
}
BENCHMARK(ControlCycleCost)->Unit(benchmark::kMicrosecond);

void CyclePeriodJitter(benchmark::State& state) {
  std::vector<double> errors;
  std::uint64_t overruns = 0;
  for (auto _ : state) {
    dh::mock::MockMachine machine(mock_config());
    auto link = fl::make_mock_link(machine);
    dh::SteadyClock clock;
    World world;
    Motion motion;
    dt::ManualTime time;
    dt::Executor executor(time, 2);
    fl::EventLog log(nullptr);
    fl::Runtime runtime(*link, executor, world, motion, log, fl::RuntimeConfig{});
    (void)runtime.start(clock.now());
    const fl::LoopStats s = fl::run_realtime(runtime, *link, nullptr, 2s);
    errors.insert(errors.end(), s.start_error_us.begin(), s.start_error_us.end());
    overruns += s.overruns;
  }
  std::vector<double> abs_err;
  for (double e : errors) abs_err.push_back(std::abs(e));
  double mean = 0.0;
  for (double e : abs_err) mean += e / static_cast<double>(abs_err.size());
  state.counters["cycles"] = static_cast<double>(errors.size());
  state.counters["start_err_mean_us"] = mean;
  state.counters["start_err_p99_us"] = percentile(abs_err, 0.99);
  state.counters["start_err_max_us"] = percentile(abs_err, 1.0);
  state.counters["overruns"] = static_cast<double>(overruns);
}
BENCHMARK(CyclePeriodJitter)->Iterations(2)->Unit(benchmark::kMillisecond);

void HeartbeatLossToStop(benchmark::State& state) {
  std::vector<double> to_stop_ms, to_safestop_ms, missed_to_stop_ms;
  for (auto _ : state) {
    Rig rig;
    rig.to_lift();
    // From here on: the real clock, offset to continue the fake one, at the 20 ms period.
    dh::SteadyClock clock;
    const dh::Time offset = rig.t + 20ms - clock.now();
    const dh::Time silent = clock.now() + offset;
    rig.machine.faults().silent_from = silent;
    const dh::Time last_sample = rig.machine.arm().joint_state().stamp;  // the deadman runs from it
    std::optional<dh::Time> safestop;
    dh::Time next = clock.now();
    while (!safestop || !rig.runtime->stats().first_stop_command) {
      const dh::Time now = clock.now() + offset;
      rig.cycle(now);
      if (!safestop && rig.runtime->machine().state() == drystone::fsm::State::kSafeStop)
        safestop = now;
      next += 20ms;
      std::this_thread::sleep_until(std::chrono::steady_clock::time_point(
          std::chrono::duration_cast<std::chrono::steady_clock::duration>(next)));
    }
    to_stop_ms.push_back(dh::to_seconds(*rig.runtime->stats().first_stop_command - last_sample) *
                         1e3);
    to_safestop_ms.push_back(dh::to_seconds(*safestop - last_sample) * 1e3);
    missed_to_stop_ms.push_back(dh::to_seconds(*rig.runtime->stats().first_stop_command - silent) *
                                1e3);
  }
  state.counters["deadman_ms"] = 100;
  state.counters["loss_to_stop_cmd_mean_ms"] =
      std::accumulate(to_stop_ms.begin(), to_stop_ms.end(), 0.0) /
      static_cast<double>(to_stop_ms.size());
  state.counters["loss_to_stop_cmd_max_ms"] = percentile(to_stop_ms, 1.0);
  state.counters["loss_to_safestop_max_ms"] = percentile(to_safestop_ms, 1.0);
  state.counters["first_missed_sample_to_stop_cmd_max_ms"] = percentile(missed_to_stop_ms, 1.0);
}
BENCHMARK(HeartbeatLossToStop)->Iterations(5)->Unit(benchmark::kMillisecond);

}  // namespace
