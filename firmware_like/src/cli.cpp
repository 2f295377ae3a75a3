#include "drystone/firmware_like/cli.hpp"
#include "drystone/firmware_like/perceive_commands.hpp"
#include "drystone/firmware_like/run_command.hpp"

#include "drystone/model/errors.hpp"
#include "drystone/sim/heap_sim_command.hpp"

#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>

#include <iostream>

namespace drystone::firmware_like {

/// `drystone grasp-plan` (grasp_command.cpp).
void add_grasp_plan_command(CLI::App& app);
/// `drystone simulate` (simulate_command.cpp).
void add_simulate_command(CLI::App& app);

int run_cli(int argc, char** argv) {
  // Logs go to stderr so that stdout carries only results (JSON, summaries) for other tools.
  // One logger per process: run_cli may be called more than once (the scenario tests do).
  auto logger = spdlog::get("drystone");
  if (!logger) logger = spdlog::stderr_color_mt("drystone");
  spdlog::set_default_logger(logger);
  spdlog::set_pattern("[%H:%M:%S.%e] [%^%l%$] %v");

  CLI::App app{"drystone: autonomous dry stone wall construction with a HEAP-class excavator"};
  app.require_subcommand(1);
  bool verbose = false;
  app.add_flag("-v,--verbose", verbose, "Debug logging");
  app.parse_complete_callback([&] { spdlog::set_level(verbose ? spdlog::level::debug : spdlog::level::info); });
  add_stones_commands(app);
  add_site_commands(app);
  add_perceive_commands(app);
  add_plan_command(app);
  add_grasp_plan_command(app);
  add_render_command(app);
  drystone::sim::add_heap_sim_command(app);
  add_run_command(app);
  add_simulate_command(app);
  add_fsm_diagram_command(app);

  try {
    app.parse(argc, argv);
  } catch (const CLI::CallForHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForAllHelp& e) {
    return app.exit(e);
  } catch (const CLI::ParseError& e) {
    app.exit(e);
    return kExitBadInput;
  } catch (const InputError& e) {
    std::cerr << "drystone: error: " << e.what() << '\n';
    return kExitBadInput;
  } catch (const BadInput& e) {
    std::cerr << "drystone: error: " << e.what() << '\n';
    return kExitBadInput;
  } catch (const std::invalid_argument& e) {
    std::cerr << "drystone: error: " << e.what() << '\n';
    return kExitBadInput;
  } catch (const std::exception& e) {
    std::cerr << "drystone: internal error: " << e.what() << '\n';
    return kExitInternalError;
  }
  return kExitOk;
}

}  // namespace drystone::firmware_like
