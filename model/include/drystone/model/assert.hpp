#pragma once
/// @file assert.hpp
/// The one assertion hook for programmer bugs (tier 1 of the error policy).
///
/// DRYSTONE_DEMAND(condition, message) checks an invariant in every build type. On failure it
/// logs file, line, condition and message, then calls the installed failure handler. The default
/// handler aborts. The runtime installs a handler that commands the machine's safe stop first
/// (arm stops and holds, grapple keeps its grip) before terminating.
///
/// Bad configuration or input files are NOT programmer bugs: they throw at start-up instead.
/// Runtime faults inside loops are reported as status values and fault flags, never through here.

#include <string_view>

namespace drystone {

/// Called after an assertion failure was logged. Must not return; if it does, std::abort follows.
using AssertionHandler = void (*)(std::string_view file, int line, std::string_view condition,
                                  std::string_view message);

/// Installs a new handler and returns the previous one. Thread-safe.
AssertionHandler set_assertion_handler(AssertionHandler handler);

[[noreturn]] void assertion_failed(std::string_view file, int line, std::string_view condition,
                                   std::string_view message);

}  // namespace drystone

#define DRYSTONE_DEMAND(condition, message)                              \
  do {                                                                   \
    if (!(condition)) [[unlikely]] {                                     \
      ::drystone::assertion_failed(__FILE__, __LINE__, #condition, message); \
    }                                                                    \
  } while (false)
