// The real-time loop: the only place of the controller that reads the clock and sleeps.
#include <poll.h>
#include <unistd.h>

#include <cmath>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <iostream>
#include <thread>

#include "drystone/firmware_like/runtime_loop.hpp"

namespace drystone::firmware_like {
namespace {
std::atomic<bool> g_shutdown{false};
extern "C" void on_signal(int) {
  g_shutdown.store(true);
}
std::atomic<MachineLink*> g_assert_link{nullptr};
std::atomic<const hal::Clock*> g_assert_clock{nullptr};

[[noreturn]] void safe_stop_on_assertion(std::string_view file, int line,
                                         std::string_view condition, std::string_view message) {
  MachineLink* link = g_assert_link.load();
  const hal::Clock* clock = g_assert_clock.load();
  std::string_view arm = "no link";
  if (link && clock) {
    const hal::Time now = clock->now();
    hal::JointCommand stop;  // velocity mode, all zero: stop and hold
    arm = hal::to_string(link->arm().command_joints(stop, now));
    (void)link->grapple().command_grapple(hal::GrappleCommand{}, now);  // keep the grip
  }
  std::fprintf(
      stderr, "drystone: internal error at %.*s:%d: %.*s (%.*s); safe stop commanded (arm: %.*s)\n",
      static_cast<int>(file.size()), file.data(), line, static_cast<int>(condition.size()),
      condition.data(), static_cast<int>(message.size()), message.data(),
      static_cast<int>(arm.size()), arm.data());
  std::abort();
}
}  // namespace

AssertionHandler install_safe_stop_assertion_handler(MachineLink& link, const hal::Clock& clock) {
  g_assert_link = &link;
  g_assert_clock = &clock;
  return set_assertion_handler(&safe_stop_on_assertion);
}

std::atomic<bool>& shutdown_requested() {
  return g_shutdown;
}

void install_shutdown_signals() {
  struct sigaction sa {};
  sa.sa_handler = on_signal;
  sigemptyset(&sa.sa_mask);
  sigaction(SIGINT, &sa, nullptr);
  sigaction(SIGTERM, &sa, nullptr);
}

LoopStats run_realtime(Runtime& runtime, MachineLink& link, std::istream* console,
                       std::optional<hal::Duration> max_duration) {
  hal::SteadyClock clock;
  const AssertionHandler previous = install_safe_stop_assertion_handler(link, clock);
  LoopStats stats;
  std::atomic<bool> reader_stop{false};
  std::thread reader;
  if (console) {
    // stdin is polled so the reader can be joined at shutdown.
    const bool is_stdin = console == &std::cin;
    reader = std::thread([&] {
      std::string line;
      while (!reader_stop) {
        if (is_stdin) {
          pollfd p{STDIN_FILENO, POLLIN, 0};
          if (poll(&p, 1, 100) <= 0) continue;
        }
        if (!std::getline(*console, line)) break;
        runtime.post_command(line);
      }
    });
  }
  const hal::Duration period = runtime.config().cycle;
  const hal::Time start = clock.now();
  hal::Time next = start;
  std::optional<hal::Time> stop_began;
  for (;;) {
    const hal::Time now = clock.now();
    const double err_us = std::abs(hal::to_seconds(now - next)) * 1e6;
    stats.max_period_error_us = std::max(stats.max_period_error_us, err_us);
    if (stats.start_error_us.size() < 100000)
      stats.start_error_us.push_back(hal::to_seconds(now - next) * 1e6);
    if (now - next > 2 * period) {
      ++stats.overruns;
      report_internal_error("control cycle overrun");
      next = now;  // re-phase instead of bursting to catch up
    }
    runtime.cycle(now);
    ++stats.cycles;
    const bool timeout = max_duration && now - start > *max_duration;
    if (!stop_began && (g_shutdown || runtime.finished() || timeout)) {
      stop_began = now;
      runtime.begin_shutdown(now);
    }
    // Leave once the arm is at rest (or after 3 s of stopping, e.g. with the link lost).
    if (stop_began && (runtime.arm_at_rest() || now - *stop_began > std::chrono::seconds(3))) break;
    next += period;
    std::this_thread::sleep_until(std::chrono::steady_clock::time_point(
        std::chrono::duration_cast<std::chrono::steady_clock::duration>(next)));
  }
  link.stop(clock.now());
  reader_stop = true;
  if (reader.joinable()) reader.join();
  set_assertion_handler(previous);
  return stats;
}

}  // namespace drystone::firmware_like
