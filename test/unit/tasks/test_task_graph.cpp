// Task graph: dependencies, fan-out over the pool, cooperative cancellation within one granule,
// budgets on an injected clock, failures, malformed graphs. No sleeps: tasks rendezvous with the
// test through condition variables (a generous guard turns a deadlock into a failure).
#include <gtest/gtest.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <condition_variable>
#include <mutex>
#include <set>
#include <thread>

#include "drystone/tasks/services.hpp"
#include "drystone/tasks/task_graph.hpp"

using namespace drystone::tasks;
namespace model = drystone::model;
using namespace std::chrono_literals;

namespace {

// A one-shot signal between a task and the test thread.
class Signal {
 public:
  void set() {
    std::lock_guard l(m_);
    set_ = true;
    cv_.notify_all();
  }
  // Guard against a deadlocking implementation only; never a timing assertion.
  bool wait() {
    std::unique_lock l(m_);
    return cv_.wait_for(l, 60s, [&] { return set_; });
  }

 private:
  std::mutex m_;
  std::condition_variable cv_;
  bool set_{false};
};

std::size_t position(const GraphReport& r, const std::string& name) {
  return static_cast<std::size_t>(std::find(r.finish_order.begin(), r.finish_order.end(), name) -
                                  r.finish_order.begin());
}

const TaskReport& task(const GraphReport& r, const std::string& name) {
  for (const TaskReport& t : r.tasks)
    if (t.name == name) return t;
  throw std::out_of_range(name);
}

}  // namespace

TEST(TaskGraph, DependenciesAreRespected) {
  ManualTime time;
  Executor ex(time, 4);
  std::atomic<int> a{0}, b{0}, c{0};
  int d_saw = 0;
  TaskGraph g("select");
  g.add("update_search_space", [&](TaskContext&) {
    a = 1;
    return TaskResult::ok();
  });
  g.add("match",
        [&](TaskContext&) {
          b = a + 1;
          return TaskResult::ok();
        },
        {"update_search_space"});
  g.add("refine",
        [&](TaskContext&) {
          c = a + 2;
          return TaskResult::ok();
        },
        {"update_search_space"});
  g.add("score",
        [&](TaskContext&) {
          d_saw = b + c;
          return TaskResult::ok();
        },
        {"match", "refine"});
  const auto id = ex.submit(std::move(g));
  const GraphReport r = ex.wait(id);
  EXPECT_EQ(r.status, GraphStatus::kSucceeded);
  EXPECT_EQ(d_saw, 2 + 3);
  ASSERT_EQ(r.finish_order.size(), 4U);
  EXPECT_EQ(r.finish_order.front(), "update_search_space");
  EXPECT_EQ(r.finish_order.back(), "score");
  EXPECT_LT(position(r, "match"), position(r, "score"));
  EXPECT_LT(position(r, "refine"), position(r, "score"));
}

TEST(TaskGraph, ParallelFanOutRunsOnEveryWorkerOfThePool) {
  ManualTime time;
  constexpr std::size_t kWorkers = 4;
  Executor ex(time, kWorkers);
  ASSERT_EQ(ex.worker_count(), kWorkers);
  std::mutex m;
  std::condition_variable cv;
  std::size_t active = 0, max_active = 0;
  std::set<std::thread::id> threads;
  bool all_met = true;
  TaskGraph g("refine_and_simulate");
  g.add("candidates", [&](TaskContext& ctx) {
    ctx.parallel_for(kWorkers, [&](std::size_t) {
      std::unique_lock l(m);
      threads.insert(std::this_thread::get_id());
      max_active = std::max(max_active, ++active);
      cv.notify_all();
      // Each item waits until every worker holds one: only possible if they run at once.
      if (!cv.wait_for(l, 60s, [&] { return max_active == kWorkers; })) all_met = false;
      --active;
    });
    return TaskResult::ok();
  });
  const GraphReport r = ex.wait(ex.submit(std::move(g)));
  EXPECT_EQ(r.status, GraphStatus::kSucceeded);
  EXPECT_TRUE(all_met);
  EXPECT_EQ(max_active, kWorkers);
  EXPECT_EQ(threads.size(), kWorkers);
}

TEST(TaskGraph, IndependentTasksFanOutOverTheWorkers) {
  ManualTime time;
  Executor ex(time, 3);
  std::mutex m;
  std::condition_variable cv;
  std::size_t started = 0;
  TaskGraph g("per_candidate");
  g.add("match", [](TaskContext&) { return TaskResult::ok(); });
  for (int i = 0; i < 3; ++i) {
    g.add("simulate_" + std::to_string(i),
          [&](TaskContext&) {
            std::unique_lock l(m);
            ++started;
            cv.notify_all();
            return cv.wait_for(l, 60s, [&] { return started == 3; })
                       ? TaskResult::ok()
                       : TaskResult::failed("not parallel");
          },
          {"match"});
  }
  const GraphReport r = ex.wait(ex.submit(std::move(g)));
  EXPECT_EQ(r.status, GraphStatus::kSucceeded) << r.message;
  std::set<std::size_t> workers;
  for (const TaskReport& t : r.tasks)
    if (t.name != "match") workers.insert(t.worker);
  EXPECT_EQ(workers.size(), 3U);
}

TEST(TaskGraph, CancellationStopsAnInFlightTaskWithinOneGranule) {
  ManualTime time;
  Executor ex(time, 2);
  Signal at_granule_3, cancelled;
  std::atomic<int> granules_done{0};
  std::atomic<bool> dependent_ran{false};
  TaskGraph g("plan");
  g.add("match", [&](TaskContext& ctx) {
    for (int i = 0; i < 1000; ++i) {
      if (!ctx.checkpoint()) return TaskResult::cancelled();
      ++granules_done;  // one granule of work
      if (granules_done == 3) {
        at_granule_3.set();
        cancelled.wait();  // the SafeStop happens while this granule is in flight
      }
    }
    return TaskResult::ok();
  });
  g.add("score",
        [&](TaskContext&) {
          dependent_ran = true;
          return TaskResult::ok();
        },
        {"match"});
  const auto id = ex.submit(std::move(g));
  ASSERT_TRUE(at_granule_3.wait());
  ex.cancel(id, "SafeStop: communication_lost");
  cancelled.set();
  const GraphReport r = ex.wait(id);
  EXPECT_EQ(granules_done, 3);  // stopped at the next checkpoint: no further granule ran
  EXPECT_EQ(r.status, GraphStatus::kCancelled);
  EXPECT_EQ(r.message, "SafeStop: communication_lost");
  EXPECT_EQ(task(r, "match").status, TaskStatus::kCancelled);
  EXPECT_EQ(task(r, "match").granules, 4U);
  EXPECT_EQ(task(r, "score").status, TaskStatus::kCancelled);
  EXPECT_FALSE(dependent_ran);
}

TEST(TaskGraph, CancellationSkipsFanOutItemsNotYetStarted) {
  ManualTime time;
  Executor ex(time, 1);  // one worker: the task runs every item itself, in order
  std::atomic<int> ran{0};
  std::uint64_t id = 0;
  Signal submitted;
  TaskGraph g("fan");
  g.add("items", [&](TaskContext& ctx) {
    submitted.wait();
    const bool complete = ctx.parallel_for(100, [&](std::size_t i) {
      ++ran;
      if (i == 9) ex.cancel(id, "stop");
    });
    return complete ? TaskResult::ok() : TaskResult::cancelled();
  });
  id = ex.submit(std::move(g));
  submitted.set();
  const GraphReport r = ex.wait(id);
  EXPECT_EQ(ran, 10);
  EXPECT_EQ(r.status, GraphStatus::kCancelled);
}

TEST(TaskGraph, TaskOverItsBudgetIsReported) {
  ManualTime time;
  Executor ex(time, 2);
  TaskGraph g("select");
  g.add(
      "icp",
      [&](TaskContext& ctx) {
        for (int i = 0; i < 5; ++i) {
          if (!ctx.checkpoint()) return TaskResult::cancelled();
          time.advance(30ms);  // each granule takes 30 ms of (fake) time
        }
        return TaskResult::ok();
      },
      {}, 100ms, BudgetPolicy::kReport);
  g.add(
      "quick", [](TaskContext&) { return TaskResult::ok(); }, {"icp"}, 100ms);
  const GraphReport r = ex.wait(ex.submit(std::move(g)));
  EXPECT_EQ(r.status, GraphStatus::kSucceeded);
  ASSERT_EQ(r.over_budget.size(), 1U);
  EXPECT_EQ(r.over_budget.front(), "icp");
  EXPECT_TRUE(task(r, "icp").over_budget);
  EXPECT_EQ(task(r, "icp").finished - task(r, "icp").started, 150ms);
  EXPECT_FALSE(task(r, "quick").over_budget);
}

TEST(TaskGraph, BudgetWithCancelPolicyStopsTheTaskAtItsNextCheckpoint) {
  ManualTime time;
  Executor ex(time, 2);
  int granules = 0;
  TaskGraph g("plan");
  g.add(
      "physics",
      [&](TaskContext& ctx) {
        for (int i = 0; i < 100; ++i) {
          if (!ctx.checkpoint()) return TaskResult::cancelled();
          ++granules;
          time.advance(30ms);
        }
        return TaskResult::ok();
      },
      {}, 100ms, BudgetPolicy::kCancel);
  const GraphReport r = ex.wait(ex.submit(std::move(g)));
  EXPECT_EQ(granules, 4);  // 120 ms spent after 4 granules: the 5th checkpoint stops it
  EXPECT_EQ(task(r, "physics").status, TaskStatus::kOverBudget);
  EXPECT_EQ(r.status, GraphStatus::kFailed);
  EXPECT_EQ(r.message, "task 'physics' over_budget: budget spent");
}

TEST(TaskGraph, FailureAndExceptionsSkipDependentsAndAreReported) {
  ManualTime time;
  Executor ex(time, 2);
  TaskGraph g("survey");
  g.add("scan", [](TaskContext&) -> TaskResult { throw std::runtime_error("lidar gone"); });
  g.add("detect", [](TaskContext&) { return TaskResult::ok(); }, {"scan"});
  const GraphReport r = ex.wait(ex.submit(std::move(g)));
  EXPECT_EQ(r.status, GraphStatus::kFailed);
  EXPECT_EQ(task(r, "scan").status, TaskStatus::kFailed);
  EXPECT_EQ(task(r, "scan").message, "exception: lidar gone");
  EXPECT_EQ(task(r, "detect").status, TaskStatus::kSkipped);
}

TEST(TaskGraph, MalformedGraphsAreRejectedAtSubmit) {
  ManualTime time;
  Executor ex(time, 1);
  auto ok = [](TaskContext&) { return TaskResult::ok(); };
  TaskGraph cycle("c");
  cycle.add("a", ok, {"b"}).add("b", ok, {"a"});
  EXPECT_THROW(ex.submit(std::move(cycle)), std::invalid_argument);
  TaskGraph unknown("u");
  unknown.add("a", ok, {"nope"});
  EXPECT_THROW(ex.submit(std::move(unknown)), std::invalid_argument);
  TaskGraph dup("d");
  dup.add("a", ok).add("a", ok);
  EXPECT_THROW(ex.submit(std::move(dup)), std::invalid_argument);
  EXPECT_THROW(ex.submit(TaskGraph("empty")), std::invalid_argument);
}

TEST(TaskGraph, CompletionIsPolledWithoutBlockingAndTheCallbackRuns) {
  ManualTime time;
  Executor ex(time, 1);
  Signal release, called;
  TaskGraph g("relocalize");
  g.add("rescan", [&](TaskContext&) {
    release.wait();
    return TaskResult::ok();
  });
  const auto id = ex.submit(std::move(g), [&](const GraphReport&) { called.set(); });
  EXPECT_FALSE(ex.poll_completion().has_value());  // still running: the cycle moves on
  EXPECT_EQ(ex.active_runs(), 1U);
  release.set();
  ASSERT_TRUE(called.wait());
  std::optional<GraphReport> r;
  while (!(r = ex.poll_completion())) std::this_thread::yield();  // callback ran after queueing
  EXPECT_EQ(r->id, id);
  EXPECT_EQ(r->status, GraphStatus::kSucceeded);
}

TEST(Trajectory, SamplesLinearlyAndClampsAtTheEnds) {
  Trajectory t;
  t.points.push_back({0.0, {}});
  TrajectoryPoint p{2.0, {}};
  p.position[1] = 1.0;
  t.points.push_back(p);
  EXPECT_DOUBLE_EQ(t.sample(1.0)[1], 0.5);
  EXPECT_DOUBLE_EQ(t.sample(-1.0)[1], 0.0);
  EXPECT_DOUBLE_EQ(t.sample(5.0)[1], 1.0);
  EXPECT_DOUBLE_EQ(t.duration_s(), 2.0);
}

TEST(Trajectory, TheHeightAboveTheReleasePoseIsReadAtTheMeasuredJoints) {
  // A 1 s carry (slew 0 -> 1 rad), then a 2 s guarded set-down (boom 0 -> 0.4 rad) over 0.3 m.
  Trajectory t;
  const auto point = [](double t_s, double slew, double boom) {
    TrajectoryPoint p{t_s, {}};
    p.position[0] = slew;
    p.position[1] = boom;
    return p;
  };
  t.points = {point(0.0, 0.0, 0.0), point(1.0, 1.0, 0.0), point(2.0, 1.0, 0.2),
              point(3.0, 1.0, 0.4)};
  EXPECT_FALSE(t.guarded_remaining_at(t.points[2].position).has_value());  // no distances
  t.guarded_from_s = 1.0;
  t.guarded_length_m = 0.3;
  t.guarded_remaining_m = {0.0, 0.3, 0.12, 0.0};  // not linear in time: the profile's shape
  model::JointVector q{};
  q[0] = 1.0;
  q[1] = 0.1;  // halfway between the set-down's first two points
  ASSERT_TRUE(t.guarded_remaining_at(q).has_value());
  EXPECT_NEAR(*t.guarded_remaining_at(q), 0.21, 1e-9);
  q[0] = 1.0 + 2.0 * M_PI;  // the slew written a turn away: the same pose
  q[1] = 0.4;
  EXPECT_NEAR(*t.guarded_remaining_at(q), 0.0, 1e-9);
  q[1] = 0.3;
  q[2] = 0.01;  // a little off the path (tracking error): the nearest point of it
  EXPECT_NEAR(*t.guarded_remaining_at(q), 0.06, 1e-9);
}

TEST(Trajectory, TheWayBackFromWhereTheArmStoppedRunsBackToTheStart) {
  // A 3 s slew 0 -> 3 rad, stopped at 1.6 rad: back through the points at 1 and 0 rad.
  Trajectory t;
  for (int k = 0; k <= 3; ++k) {
    TrajectoryPoint p{double(k), {}};
    p.position[0] = double(k);
    t.points.push_back(p);
  }
  model::JointVector stopped{};
  stopped[0] = 1.6;
  const auto back = t.path_back_from(stopped, 0.0, 3.0);
  ASSERT_EQ(back.size(), 3U);
  EXPECT_DOUBLE_EQ(back[0][0], 1.6);
  EXPECT_DOUBLE_EQ(back[1][0], 1.0);
  EXPECT_DOUBLE_EQ(back[2][0], 0.0);
  EXPECT_TRUE(Trajectory{}.path_back_from(stopped, 0.0, 1.0).empty());
  // The path written a turn away on the slew (a planner's wrapped output): the same way back,
  // next to where the arm stands, not a full turn of the cabin.
  Trajectory wrapped = t;
  for (auto& p : wrapped.points) p.position[0] += 2.0 * M_PI;
  const auto unwrapped = wrapped.path_back_from(stopped, 0.0, 3.0);
  ASSERT_EQ(unwrapped.size(), 3U);
  EXPECT_NEAR(unwrapped[1][0], 1.0, 1e-9);
  EXPECT_NEAR(unwrapped[2][0], 0.0, 1e-9);
}
