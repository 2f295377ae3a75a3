#include "drystone/tasks/task_graph.hpp"

#include <algorithm>
#include <atomic>
#include <set>
#include <stdexcept>

namespace drystone::tasks {

std::string_view to_string(TaskStatus status) {
  switch (status) {
    case TaskStatus::kPending:
      return "pending";
    case TaskStatus::kRunning:
      return "running";
    case TaskStatus::kSucceeded:
      return "succeeded";
    case TaskStatus::kFailed:
      return "failed";
    case TaskStatus::kCancelled:
      return "cancelled";
    case TaskStatus::kOverBudget:
      return "over_budget";
    case TaskStatus::kSkipped:
      return "skipped";
  }
  return "?";
}

std::string_view to_string(GraphStatus status) {
  switch (status) {
    case GraphStatus::kSucceeded:
      return "succeeded";
    case GraphStatus::kFailed:
      return "failed";
    case GraphStatus::kCancelled:
      return "cancelled";
  }
  return "?";
}

TaskGraph& TaskGraph::add(std::string task_name, TaskFn fn, std::vector<std::string> after,
                          Duration budget, BudgetPolicy policy) {
  tasks_.push_back(Spec{std::move(task_name), std::move(fn), std::move(after), budget, policy});
  return *this;
}

// One graph in flight. Guarded by Executor::mutex_.
struct Run {
  std::uint64_t id{0};
  std::string name;
  CancellationToken token;
  std::vector<TaskGraph::Spec> specs;
  std::vector<std::vector<std::size_t>> dependents;
  std::vector<std::size_t> waiting;  // unfinished dependencies per task
  std::vector<TaskReport> reports;
  std::vector<std::string> finish_order;
  std::size_t in_flight{0};
  bool failed{false};
  bool cancelled{false};  // by Executor::cancel()
  std::string message;
  std::function<void(const GraphReport&)> on_complete;
};

// ---- TaskContext
// ---------------------------------------------------------------------------------

Time TaskContext::now() const {
  return ex_.time().now();
}

bool TaskContext::checkpoint() {
  ++granules_;
  if (token_.cancelled()) return false;
  if (budget_ > Duration{0} && now() - started_ > budget_) {
    over_budget_ = true;
    if (policy_ == BudgetPolicy::kCancel) return false;
  }
  return true;
}

bool TaskContext::parallel_for(std::size_t n, const std::function<void(std::size_t)>& fn) {
  if (n == 0) return !cancelled();
  struct Batch {
    std::atomic<std::size_t> next{0};
    std::size_t done{0};
    std::size_t n{0};
    const std::function<void(std::size_t)>* fn{nullptr};
    CancellationToken token;
    std::mutex m;
    std::condition_variable cv;
    std::string error;
  };
  auto batch = std::make_shared<Batch>();
  batch->n = n;
  batch->fn = &fn;
  batch->token = token_;
  // Items are claimed from a shared counter; the caller claims too, so the batch finishes even if
  // every other worker is busy. fn is only touched for claimed items, while the caller waits.
  auto work = [batch] {
    for (;;) {
      const std::size_t i = batch->next.fetch_add(1);
      if (i >= batch->n) return;
      if (!batch->token.cancelled()) {
        try {
          (*batch->fn)(i);
        } catch (const std::exception& e) {
          std::lock_guard lock(batch->m);
          if (batch->error.empty()) batch->error = e.what();
        }
      }
      std::lock_guard lock(batch->m);
      if (++batch->done == batch->n) batch->cv.notify_all();
    }
  };
  const std::size_t helpers = std::min(n - 1, ex_.worker_count() - 1);
  for (std::size_t h = 0; h < helpers; ++h) ex_.push([work](std::size_t) { work(); });
  work();
  std::unique_lock lock(batch->m);
  batch->cv.wait(lock, [&] { return batch->done == batch->n; });
  if (!batch->error.empty()) throw std::runtime_error("parallel_for item: " + batch->error);
  return !token_.cancelled();
}

// ---- Executor
// ------------------------------------------------------------------------------------

Executor::Executor(const TimeSource& time, std::size_t workers) : time_(time) {
  if (workers == 0) workers = std::max(1U, std::thread::hardware_concurrency());
  threads_.reserve(workers);
  for (std::size_t i = 0; i < workers; ++i) threads_.emplace_back([this, i] { worker_loop(i); });
}

Executor::~Executor() {
  {
    std::lock_guard lock(mutex_);
    for (auto& [id, run] : runs_) run->token.cancel("executor shut down");
    stopping_ = true;
  }
  work_cv_.notify_all();
  for (std::thread& t : threads_) t.join();
}

void Executor::push(std::function<void(std::size_t)> job) {
  {
    std::lock_guard lock(mutex_);
    queue_.push_back(std::move(job));
  }
  work_cv_.notify_one();
}

void Executor::worker_loop(std::size_t index) {
  for (;;) {
    std::function<void(std::size_t)> job;
    {
      std::unique_lock lock(mutex_);
      work_cv_.wait(lock, [&] { return stopping_ || !queue_.empty(); });
      if (stopping_) return;
      job = std::move(queue_.front());
      queue_.pop_front();
    }
    job(index);
  }
}

std::uint64_t Executor::submit(TaskGraph graph,
                               std::function<void(const GraphReport&)> on_complete) {
  auto run = std::make_shared<Run>();
  run->name = graph.name_;
  run->specs = std::move(graph.tasks_);
  run->on_complete = std::move(on_complete);
  const std::size_t n = run->specs.size();
  if (n == 0) throw std::invalid_argument("task graph '" + run->name + "' has no tasks");
  std::map<std::string, std::size_t> by_name;
  for (std::size_t i = 0; i < n; ++i) {
    if (!run->specs[i].fn)
      throw std::invalid_argument("task '" + run->specs[i].name + "' has no function");
    if (!by_name.emplace(run->specs[i].name, i).second)
      throw std::invalid_argument("task graph '" + run->name + "': duplicate task '" +
                                  run->specs[i].name + "'");
  }
  run->dependents.resize(n);
  run->waiting.assign(n, 0);
  run->reports.resize(n);
  for (std::size_t i = 0; i < n; ++i) {
    run->reports[i].name = run->specs[i].name;
    run->reports[i].budget = run->specs[i].budget;
    for (const std::string& dep : run->specs[i].after) {
      const auto it = by_name.find(dep);
      if (it == by_name.end())
        throw std::invalid_argument("task '" + run->specs[i].name + "' depends on unknown task '" +
                                    dep + "'");
      run->dependents[it->second].push_back(i);
      ++run->waiting[i];
    }
  }
  // Cycle check (Kahn): every task must be reachable from the roots.
  {
    std::vector<std::size_t> w = run->waiting, ready;
    for (std::size_t i = 0; i < n; ++i)
      if (w[i] == 0) ready.push_back(i);
    std::size_t seen = 0;
    while (!ready.empty()) {
      const std::size_t t = ready.back();
      ready.pop_back();
      ++seen;
      for (std::size_t d : run->dependents[t])
        if (--w[d] == 0) ready.push_back(d);
    }
    if (seen != n) throw std::invalid_argument("task graph '" + run->name + "' has a cycle");
  }
  std::lock_guard lock(mutex_);
  run->id = next_id_++;
  runs_[run->id] = run;
  start_ready(run);
  return run->id;
}

void Executor::start_ready(const std::shared_ptr<Run>& run) {
  // mutex_ held.
  for (std::size_t i = 0; i < run->specs.size(); ++i) {
    if (run->waiting[i] != 0 || run->reports[i].status != TaskStatus::kPending) continue;
    run->reports[i].status = TaskStatus::kRunning;
    ++run->in_flight;
    queue_.push_back([this, run, i](std::size_t worker) { run_task(run, i, worker); });
    work_cv_.notify_one();
  }
}

void Executor::run_task(const std::shared_ptr<Run>& run, std::size_t task, std::size_t worker) {
  const TaskGraph::Spec& spec = run->specs[task];
  TaskReport report;
  report.name = spec.name;
  report.budget = spec.budget;
  report.worker = worker;
  report.started = time_.now();
  if (run->token.cancelled()) {
    report.status = TaskStatus::kCancelled;
    report.message = run->token.reason();
    report.finished = report.started;
    finish_task(run, task, std::move(report));
    return;
  }
  TaskContext ctx(*this, run->token, spec.name, spec.budget, spec.policy, report.started, worker);
  TaskResult result;
  try {
    result = spec.fn(ctx);
  } catch (const std::exception& e) {
    result = TaskResult::failed(std::string("exception: ") + e.what());
  } catch (...) {
    result = TaskResult::failed("unknown exception");
  }
  report.finished = time_.now();
  report.granules = ctx.granules_;
  report.over_budget = ctx.over_budget_ || (spec.budget > Duration{0} &&
                                            report.finished - report.started > spec.budget);
  report.status = result.status;
  report.message = std::move(result.message);
  if (report.status == TaskStatus::kCancelled && ctx.over_budget_ &&
      spec.policy == BudgetPolicy::kCancel && !run->token.cancelled()) {
    report.status = TaskStatus::kOverBudget;
    report.message = "budget spent";
  }
  if (report.status == TaskStatus::kCancelled && report.message.empty())
    report.message = run->token.reason();
  finish_task(run, task, std::move(report));
}

void Executor::finish_task(const std::shared_ptr<Run>& run, std::size_t task, TaskReport report) {
  std::unique_lock lock(mutex_);
  const TaskStatus status = report.status;
  run->reports[task] = std::move(report);
  run->finish_order.push_back(run->specs[task].name);
  --run->in_flight;
  if (status == TaskStatus::kSucceeded) {
    for (std::size_t d : run->dependents[task]) --run->waiting[d];
    if (!run->failed && !run->token.cancelled()) start_ready(run);
  } else if (!run->failed && !run->cancelled) {
    run->failed = status != TaskStatus::kCancelled || !run->token.cancelled();
    run->message = "task '" + run->specs[task].name + "' " + std::string(to_string(status)) +
                   (run->reports[task].message.empty() ? "" : ": " + run->reports[task].message);
    // The graph's result is decided: stop the siblings at their next checkpoint.
    run->token.cancel(run->message);
  }
  maybe_complete(run, lock);
}

void Executor::maybe_complete(const std::shared_ptr<Run>& run, std::unique_lock<std::mutex>& lock) {
  if (run->in_flight != 0) return;
  const bool aborted = run->failed || run->token.cancelled();
  const bool all_done =
      std::all_of(run->reports.begin(), run->reports.end(), [](const TaskReport& r) {
        return r.status != TaskStatus::kPending && r.status != TaskStatus::kRunning;
      });
  if (!aborted && !all_done) return;  // cannot happen: an acyclic graph always has a ready task
  GraphReport report;
  report.id = run->id;
  report.name = run->name;
  report.status = run->cancelled ? GraphStatus::kCancelled
                  : run->failed  ? GraphStatus::kFailed
                                 : GraphStatus::kSucceeded;
  report.message = run->message;
  for (TaskReport& r : run->reports) {
    if (r.status == TaskStatus::kPending)
      r.status = run->cancelled ? TaskStatus::kCancelled : TaskStatus::kSkipped;
    if (r.over_budget) report.over_budget.push_back(r.name);
  }
  report.tasks = run->reports;
  report.finish_order = run->finish_order;
  runs_.erase(run->id);
  completed_.push_back(report);
  auto callback = std::move(run->on_complete);
  lock.unlock();
  done_cv_.notify_all();
  if (callback) callback(report);
  lock.lock();
}

void Executor::cancel(std::uint64_t run_id, std::string reason) {
  std::lock_guard lock(mutex_);
  const auto it = runs_.find(run_id);
  if (it == runs_.end()) return;
  if (!it->second->failed && !it->second->cancelled) {
    it->second->cancelled = true;
    it->second->message = reason;
  }
  it->second->token.cancel(std::move(reason));
}

std::optional<GraphReport> Executor::poll_completion() {
  std::lock_guard lock(mutex_);
  if (completed_.empty()) return std::nullopt;
  GraphReport r = std::move(completed_.front());
  completed_.pop_front();
  return r;
}

GraphReport Executor::wait(std::uint64_t run_id, bool take_from_queue) {
  std::unique_lock lock(mutex_);
  for (;;) {
    for (auto it = completed_.begin(); it != completed_.end(); ++it) {
      if (it->id != run_id) continue;
      GraphReport r = *it;
      if (take_from_queue) completed_.erase(it);
      return r;
    }
    done_cv_.wait(lock);
  }
}

std::size_t Executor::active_runs() const {
  std::lock_guard lock(mutex_);
  return runs_.size();
}

}  // namespace drystone::tasks
