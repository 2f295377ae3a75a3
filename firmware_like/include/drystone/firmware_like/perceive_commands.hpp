#pragma once
/// @file perceive_commands.hpp
/// `drystone perceive map|detect|reconstruct|refine`: the perception steps on the user's own
/// PCD/PLY clouds and PLY/OBJ meshes. Results go to stdout as JSON (plus the files named by
/// --out); bad files and values throw InputError/BadInput (exit status 2). A runtime outcome that
/// is not a success (no ground, stone not found, Poisson not closed) is reported in the JSON's
/// "status" and "message" with exit status 0: it is an answer, not a failure of the command.

#include <CLI/CLI.hpp>

namespace drystone::firmware_like {

/// Adds the `perceive` subcommand tree to the application.
void add_perceive_commands(CLI::App& app);

}  // namespace drystone::firmware_like
