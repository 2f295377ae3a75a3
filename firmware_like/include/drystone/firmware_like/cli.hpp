#pragma once
/// @file cli.hpp
/// The `drystone` command line: one executable, subcommands built with CLI11.
///
/// Exit status: 0 on success, 2 on bad usage or bad input (the message names the problem: file,
/// field, value), 1 on an internal failure.

#include "drystone/model/site.hpp"

#include <CLI/CLI.hpp>

#include <string>
#include <vector>

namespace drystone::firmware_like {

inline constexpr int kExitOk = 0;
inline constexpr int kExitInternalError = 1;
inline constexpr int kExitBadInput = 2;

/// Thrown by command implementations for bad input (files, values); mapped to exit status 2.
class BadInput : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// Loads a site file and applies a command's `--stones N` and `--seed S` overrides (only the
/// options given on `command`'s line count). Throws BadInput for --seed on a directory inventory
/// or --stones 0; model::SiteError (file, field, value) for a bad site file.
model::SiteSpec load_site_with_overrides(const CLI::App& command, const std::string& site_file,
                                         std::size_t stones, std::uint64_t seed);

/// Adds `drystone stones ...` (generate, info).
void add_stones_commands(CLI::App& app);
/// Adds `drystone site check`.
void add_site_commands(CLI::App& app);
/// Adds `drystone plan` (virtual wall build with the geometric planner).
void add_plan_command(CLI::App& app);
/// Adds `drystone render` (headless PNG previews of meshes).
void add_render_command(CLI::App& app);

/// Runs the whole command line; returns the exit status. Never throws.
int run_cli(int argc, char** argv);

}  // namespace drystone::firmware_like
