// drystone run: the real-machine entry point. Loads the run configuration, runs the start-up
// self-test and reports every check; a failed check (e.g. no CAN interface) ends the run with
// exit status 1 and the reason, before anything could move.
#include "drystone/firmware_like/run_command.hpp"

#include <spdlog/spdlog.h>

#include <fstream>
#include <iostream>

#include "drystone/firmware_like/cli.hpp"
#include "drystone/firmware_like/runtime_loop.hpp"
#include "drystone/fsm/diagram.hpp"

namespace drystone::firmware_like {

void add_run_command(CLI::App& app) {
  auto* cmd =
      app.add_subcommand("run",
                         "Run the controller on the real machine (SocketCAN, real LiDAR packets); "
                         "starts with the start-up self-test");
  auto config_file = std::make_shared<std::string>();
  auto can = std::make_shared<std::string>();
  cmd->add_option("--config", *config_file,
                  "Run configuration (YAML: machine_urdf, dbc, site, can)")
      ->required();
  cmd->add_option("--can", *can, "Override the configuration's CAN URI");
  cmd->callback([config_file, can] {
    RunConfig config = load_run_config(*config_file);
    if (!can->empty()) config.can = *can;
    spdlog::info("run: self-test of {} (CAN {})", config.source.string(), config.can);
    const SelfTestReport report = run_self_test(config);
    for (const SelfTestCheck& c : report.checks)
      spdlog::log(c.ok ? spdlog::level::info : spdlog::level::err, "self-test: {}: {}: {}", c.name,
                  c.ok ? "ok" : "FAILED", c.detail);
    std::cout << report.json() << std::endl;
    if (!report.ok()) {
      std::string failed;
      for (const SelfTestCheck& c : report.checks)
        if (!c.ok) failed += (failed.empty() ? "" : "; ") + c.name + ": " + c.detail;
      throw std::runtime_error("self-test failed: " + failed);  // exit status 1
    }
    // The world (perception + placement planner) and grasp/motion services are wired in by the
    // end-to-end integration (drystone simulate); until then a passed self-test ends here.
    throw std::runtime_error(
        "self-test passed; the autonomous run on the real machine needs the world and "
        "grasp/motion services (integration pending)");
  });
}

void add_fsm_diagram_command(CLI::App& app) {
  auto* cmd = app.add_subcommand("fsm-diagram",
                                 "Write the controller state machine as Mermaid markdown "
                                 "(generated from the transition table)");
  auto out = std::make_shared<std::string>();
  cmd->add_option("--out", *out, "Output file (default: stdout), e.g. docs/fsm-diagram.md");
  cmd->callback([out] {
    const std::string doc = fsm::markdown_document();
    if (out->empty()) {
      std::cout << doc;
      return;
    }
    std::ofstream f(*out);
    if (!f) throw BadInput("cannot write " + *out);
    f << doc;
  });
}

}  // namespace drystone::firmware_like
