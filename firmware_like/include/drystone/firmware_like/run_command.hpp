#pragma once
/// @file run_command.hpp
/// `drystone run --config FILE` (the real-machine entry point: self-test, then the control loop)
/// and `drystone fsm-diagram [--out FILE]` (writes docs/fsm-diagram.md from the fsm table).

#include <CLI/CLI.hpp>

namespace drystone::firmware_like {

void add_run_command(CLI::App& app);
void add_fsm_diagram_command(CLI::App& app);

}  // namespace drystone::firmware_like
