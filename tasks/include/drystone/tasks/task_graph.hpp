#pragma once
/// @file task_graph.hpp
/// The task graph: each state's work is a graph of named tasks with dependencies, run on a worker
/// pool sized to the cores, with per-task budgets, cooperative cancellation and a completion
/// report back to the control cycle (which turns it into a state-machine event).
///
/// Why our own small executor and not oneTBB's flow graph (packaged in Debian as libtbb-dev):
///  - time is an input: budgets are measured on an injected TimeSource (a fake clock in tests, the
///    simulator's lockstep clock in `drystone simulate`); TBB has no notion of that;
///  - cancellation must be observable inside a task at granule boundaries (checkpoint()) and be
///    reported per task; TBB's task_group_context cancels only tasks not yet started, so the
///    same cooperative token would be needed anyway;
///  - the control cycle must never block on planning: completions are polled (non-blocking) from
///    a queue; with TBB we would still write that queue and the run bookkeeping;
///  - graphs are small (a handful of tasks, fan-out of tens of candidates), so work stealing buys
///    nothing measurable; about 300 lines keep the whole behaviour testable and dependency-free.
///
/// Errors: a malformed graph (duplicate name, unknown dependency, cycle, empty function) is a
/// programmer error -> std::invalid_argument from submit(). A task's failure is a status (its
/// TaskResult, or an exception caught at the task boundary and reported as kFailed).
/// Thread-safety: Executor's public functions are thread-safe. A TaskContext belongs to its task.

#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "drystone/tasks/cancellation.hpp"

namespace drystone::tasks {

enum class TaskStatus : std::uint8_t {
  kPending,  ///< not started
  kRunning,
  kSucceeded,
  kFailed,      ///< returned failure or threw
  kCancelled,   ///< stopped at a checkpoint after cancel(), or never started because of it
  kOverBudget,  ///< stopped at a checkpoint because its budget ran out (BudgetPolicy::kCancel)
  kSkipped,     ///< not started because a task it depends on did not succeed
};
std::string_view to_string(TaskStatus status);

/// What a task returns.
struct TaskResult {
  TaskStatus status{TaskStatus::kSucceeded};
  std::string message;
  static TaskResult ok() { return {}; }
  static TaskResult failed(std::string why) { return {TaskStatus::kFailed, std::move(why)}; }
  static TaskResult cancelled() { return {TaskStatus::kCancelled, {}}; }
};

/// kReport: an overrun is reported when the task ends; kCancel: checkpoint() also returns false
/// once the budget is spent, and the task ends as kOverBudget.
enum class BudgetPolicy : std::uint8_t { kReport, kCancel };

class Executor;
struct Run;

/// Handed to each running task.
class TaskContext {
 public:
  /// Call between granules of work. false: stop now (return TaskResult::cancelled()); the run
  /// was cancelled, or the budget is spent under BudgetPolicy::kCancel. Counts granules.
  bool checkpoint();
  bool cancelled() const { return token_.cancelled(); }
  const CancellationToken& token() const { return token_; }
  /// The executor's time source (thread-safe).
  Time now() const;
  /// Time since this task started.
  Duration elapsed() const { return now() - started_; }
  /// Runs fn(i) for every i in [0, n) on the pool; the calling task takes part, so it completes
  /// even when no other worker is free. Items not started when the run is cancelled are skipped.
  /// Returns false if the run was cancelled (some items may not have run).
  bool parallel_for(std::size_t n, const std::function<void(std::size_t i)>& fn);
  const std::string& task_name() const { return name_; }
  /// Index of the worker thread running this task (0..worker_count-1).
  std::size_t worker() const { return worker_; }
  std::uint64_t granules() const { return granules_; }

 private:
  friend class Executor;
  TaskContext(Executor& ex, CancellationToken token, std::string name, Duration budget,
              BudgetPolicy policy, Time started, std::size_t worker)
      : ex_(ex),
        token_(std::move(token)),
        name_(std::move(name)),
        budget_(budget),
        policy_(policy),
        started_(started),
        worker_(worker) {}
  Executor& ex_;
  CancellationToken token_;
  std::string name_;
  Duration budget_;
  BudgetPolicy policy_;
  Time started_;
  std::size_t worker_;
  std::uint64_t granules_{0};
  bool over_budget_{false};
};

using TaskFn = std::function<TaskResult(TaskContext&)>;

/// A graph under construction: tasks are added by name, each after the tasks it depends on.
class TaskGraph {
 public:
  explicit TaskGraph(std::string name) : name_(std::move(name)) {}
  /// budget 0 = none.
  TaskGraph& add(std::string task_name, TaskFn fn, std::vector<std::string> after = {},
                 Duration budget = Duration{0}, BudgetPolicy policy = BudgetPolicy::kReport);
  const std::string& name() const { return name_; }
  std::size_t size() const { return tasks_.size(); }

 private:
  friend class Executor;
  friend struct Run;
  struct Spec {
    std::string name;
    TaskFn fn;
    std::vector<std::string> after;
    Duration budget{0};
    BudgetPolicy policy{BudgetPolicy::kReport};
  };
  std::string name_;
  std::vector<Spec> tasks_;
};

struct TaskReport {
  std::string name;
  TaskStatus status{TaskStatus::kPending};
  std::string message;
  Time started{0};
  Time finished{0};
  Duration budget{0};
  bool over_budget{false};  ///< finished - started > budget (budget > 0)
  std::uint64_t granules{0};
  std::size_t worker{0};
};

enum class GraphStatus : std::uint8_t { kSucceeded, kFailed, kCancelled };
std::string_view to_string(GraphStatus status);

struct GraphReport {
  std::uint64_t id{0};
  std::string name;
  GraphStatus status{GraphStatus::kSucceeded};
  std::string message;                   ///< first failure / cancellation reason
  std::vector<TaskReport> tasks;         ///< in the order they were added
  std::vector<std::string> over_budget;  ///< names of tasks that ran over their budget
  /// Order in which tasks finished (names), for dependency checks.
  std::vector<std::string> finish_order;
};

class Executor {
 public:
  /// workers 0 = std::thread::hardware_concurrency() (at least 1). `time` must outlive this and
  /// be thread-safe.
  explicit Executor(const TimeSource& time, std::size_t workers = 0);
  /// Cancels every run and joins the workers (in-flight tasks finish their current granule).
  ~Executor();
  Executor(const Executor&) = delete;
  Executor& operator=(const Executor&) = delete;

  /// Starts a graph; returns its run id (> 0). Throws std::invalid_argument if malformed.
  /// on_complete (optional) is called once on a worker thread after the report is queued.
  std::uint64_t submit(TaskGraph graph, std::function<void(const GraphReport&)> on_complete = {});
  /// Cancels a run: no further task starts, running tasks see it at their next checkpoint.
  /// Unknown or finished ids are ignored. Returns at once.
  void cancel(std::uint64_t run_id, std::string reason = "cancelled");
  /// Non-blocking: the next finished run's report, if any (for the control cycle).
  std::optional<GraphReport> poll_completion();
  /// Blocking: waits for that run's report (tests, offline tools; never the control cycle).
  /// The report is also left in the completion queue unless take_from_queue.
  GraphReport wait(std::uint64_t run_id, bool take_from_queue = true);
  std::size_t worker_count() const { return threads_.size(); }
  const TimeSource& time() const { return time_; }
  /// Runs in flight.
  std::size_t active_runs() const;

 private:
  friend class TaskContext;
  void worker_loop(std::size_t index);
  void push(std::function<void(std::size_t worker)> job);
  void start_ready(const std::shared_ptr<Run>& run);
  void run_task(const std::shared_ptr<Run>& run, std::size_t task, std::size_t worker);
  void finish_task(const std::shared_ptr<Run>& run, std::size_t task, TaskReport report);
  void maybe_complete(const std::shared_ptr<Run>& run, std::unique_lock<std::mutex>& lock);

  const TimeSource& time_;
  mutable std::mutex mutex_;
  std::condition_variable work_cv_;
  std::condition_variable done_cv_;
  std::deque<std::function<void(std::size_t)>> queue_;
  bool stopping_{false};
  std::vector<std::thread> threads_;
  std::uint64_t next_id_{1};
  std::map<std::uint64_t, std::shared_ptr<Run>> runs_;
  std::deque<GraphReport> completed_;
};

}  // namespace drystone::tasks
