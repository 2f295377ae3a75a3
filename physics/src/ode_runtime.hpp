#pragma once
// Internal: process-wide ODE set-up shared by every world. Include only from physics/src.

#include <ode/ode.h>

#include <cstdint>

static_assert(sizeof(dReal) == sizeof(double), "drystone_physics needs ODE in double precision");

namespace drystone::physics::detail {

// dInitODE2 once per process, dAllocateODEDataForThread once per thread (released at thread
// exit). Call before any other ODE function in the current thread.
void ensure_ode_for_this_thread();

// Runs dWorldQuickStep with `seed` as the state of QuickStep's constraint-order randomisation and
// stores the advanced state back. ODE keeps that state in one process-global variable (dRand),
// which would make concurrent worlds perturb each other; see ode_runtime.cpp.
void quick_step(dWorldID world, double step_s, std::uint32_t& seed);

// Whether the per-thread dRand replacement is active (otherwise steps are serialised).
bool per_thread_solver_random();

}  // namespace drystone::physics::detail
