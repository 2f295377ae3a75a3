#include "ode_runtime.hpp"

#include "drystone/model/assert.hpp"

#include <spdlog/spdlog.h>

#include <cstdarg>
#include <cstdio>
#include <mutex>

// ODE 0.16's QuickStep shuffles constraint rows every 8 iterations with dRandInt(), which draws
// from a single process-global seed (dRand). Two worlds stepping on two threads would then
// consume each other's random numbers and lose determinism. libode calls dRand through its PLT,
// so the definition below (same LCG as ODE's) takes precedence and keeps the state per thread;
// quick_step() loads each world's own seed into it around the step. If the dynamic linker does
// not bind ODE to this definition (checked once at start-up), steps fall back to a global mutex
// around dRandSetSeed/dWorldQuickStep/dRandGetSeed: still deterministic, but serialised.
namespace {
thread_local std::uint32_t t_solver_seed = 0;
}  // namespace

extern "C" unsigned long dRand() {
  t_solver_seed = 1664525u * t_solver_seed + 1013904223u;
  return t_solver_seed;
}

namespace drystone::physics::detail {
namespace {

std::string format(const char* fmt, va_list ap) {
  char buffer[1024];
  std::vsnprintf(buffer, sizeof(buffer), fmt, ap);
  return buffer;
}

[[noreturn]] void ode_fatal(int errnum, const char* msg, va_list ap) {
  const std::string text = "ODE error " + std::to_string(errnum) + ": " + format(msg, ap);
  ::drystone::assertion_failed(__FILE__, __LINE__, "ODE internal check", text);
}

void ode_message(int errnum, const char* msg, va_list ap) {
  spdlog::warn("ODE message {}: {}", errnum, format(msg, ap));
}

bool g_per_thread_random = false;

void init_process() {
  dSetErrorHandler(&ode_fatal);
  dSetDebugHandler(&ode_fatal);
  dSetMessageHandler(&ode_message);
  dInitODE2(0);
  // Probe: if libode's dRandInt reaches our dRand, only the thread-local seed advances.
  dRandSetSeed(12345);
  t_solver_seed = 1;
  (void)dRandInt(1000);
  g_per_thread_random = (t_solver_seed != 1) && (dRandGetSeed() == 12345);
  if (!g_per_thread_random) {
    spdlog::warn(
        "drystone_physics: ODE's dRand is not interposed; physics steps are serialised across "
        "threads to stay deterministic");
  }
}

struct ThreadData {
  ThreadData() { dAllocateODEDataForThread(dAllocateMaskAll); }
  ~ThreadData() { dCleanupODEAllDataForThread(); }
};

std::mutex g_step_mutex;

}  // namespace

void ensure_ode_for_this_thread() {
  static std::once_flag once;
  std::call_once(once, &init_process);
  thread_local ThreadData data;
  (void)data;
}

bool per_thread_solver_random() {
  ensure_ode_for_this_thread();
  return g_per_thread_random;
}

void quick_step(dWorldID world, double step_s, std::uint32_t& seed) {
  if (g_per_thread_random) {
    t_solver_seed = seed;
    dWorldQuickStep(world, step_s);
    seed = t_solver_seed;
    return;
  }
  const std::lock_guard lock(g_step_mutex);
  dRandSetSeed(seed);
  dWorldQuickStep(world, step_s);
  seed = static_cast<std::uint32_t>(dRandGetSeed());
}

}  // namespace drystone::physics::detail
