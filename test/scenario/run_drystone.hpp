#pragma once
// The scenario tests run `drystone` commands in their own process through the CLI's entry point.
#include <string>
#include <vector>

#include "drystone/firmware_like/cli.hpp"

namespace drystone::testing {

/// run_cli on `args` (args[0] is the program name); returns its exit status.
inline int run_drystone(std::vector<std::string> args) {
  std::vector<char*> argv;
  for (auto& a : args) argv.push_back(a.data());
  return firmware_like::run_cli(static_cast<int>(argv.size()), argv.data());
}

}  // namespace drystone::testing
