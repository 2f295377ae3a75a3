#pragma once
/// @file runtime_loop.hpp
/// Start-up self-test, the real-time loop around Runtime::cycle() and the operator console.
///
/// Self-test (before anything moves): the machine model (URDF + dynamics) loads, the DBC parses
/// and has every message of the protocol plus its cycle time and deadman, the site file loads,
/// the CAN transport opens, and (if it opened) the machine answers within a timeout. Each check
/// is reported with what it found or why it failed (file, field, errno).
///
/// The loop runs Runtime::cycle() at the DBC's command period on the steady clock
/// (sleep_until the next period start; a cycle that starts more than two periods late is an
/// internal error, like ArduPilot's main-loop lockup check). SIGINT/SIGTERM stop it cleanly:
/// running work is cancelled, the arm ramps to a stop and holds, the grapple keeps its grip, the
/// link is deactivated, then the loop returns.
/// Console: line commands on the console stream (a reader thread), or a script file.

#include <atomic>
#include <filesystem>
#include <iosfwd>
#include <optional>
#include <string>
#include <vector>

#include "drystone/firmware_like/runtime.hpp"
#include "drystone/model/assert.hpp"

namespace drystone::firmware_like {

struct RunConfig {
  std::filesystem::path source;  ///< the file it was read from
  std::filesystem::path machine_urdf;
  std::filesystem::path dbc;
  std::filesystem::path site;
  std::string can;  ///< CAN URI (hal/can_uri.hpp), e.g. socketcan:can0
  fsm::Mode mode{fsm::Mode::kAutonomous};
  std::filesystem::path event_log;  ///< events.jsonl
  double machine_timeout_s{2.0};    ///< self-test: the machine must answer within this
};

/// Reads a run configuration (YAML; relative paths are relative to the file). Throws
/// InputError naming the file, the field and the value.
RunConfig load_run_config(const std::filesystem::path& file);

struct SelfTestCheck {
  std::string name;
  bool ok{false};
  std::string detail;
};

struct SelfTestReport {
  std::vector<SelfTestCheck> checks;
  bool ok() const;
  std::string json() const;
};

/// Runs the start-up self-test; never throws (each failure is a check with its reason).
SelfTestReport run_self_test(const RunConfig& config);

/// Installs the DRYSTONE_DEMAND handler of a running controller (tier 1 of the error policy):
/// on a programmer bug it commands the arm to stop (zero velocity) and the grapple to hold
/// through `link`, logs "safe stop commanded" with the failed condition, then aborts. The link
/// and clock must outlive the installation; run_realtime() installs it for its duration.
/// Returns the previous handler.
AssertionHandler install_safe_stop_assertion_handler(MachineLink& link, const hal::Clock& clock);

/// SIGINT/SIGTERM set this flag (installed by install_shutdown_signals()).
std::atomic<bool>& shutdown_requested();
void install_shutdown_signals();

struct LoopStats {
  std::uint64_t cycles{0};
  std::uint64_t overruns{0};           ///< cycles started more than two periods late
  double max_period_error_us{0.0};     ///< |actual start - scheduled start|
  std::vector<double> start_error_us;  ///< per cycle: actual - scheduled start, us (first 100k)
};

/// Runs the cycle at its period until the run is Done, `max_duration` passed, or a shutdown was
/// requested; then stops the arm and deactivates. `console` (may be null) is read line by line
/// on a thread and posted to the runtime. Reads the steady clock: firmware_like only.
LoopStats run_realtime(Runtime& runtime, MachineLink& link, std::istream* console,
                       std::optional<hal::Duration> max_duration = std::nullopt);

}  // namespace drystone::firmware_like
