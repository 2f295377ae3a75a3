// Run configuration and the start-up self-test of `drystone run`.
#include <yaml-cpp/yaml.h>

#include <chrono>
#include <set>
#include <thread>

#include "drystone/firmware_like/runtime_loop.hpp"
#include "drystone/hal/can_uri.hpp"
#include "drystone/hal/dbc.hpp"
#include "drystone/hal/heap_can_driver.hpp"
#include "drystone/hal/heap_protocol.hpp"
#include "drystone/model/errors.hpp"
#include "drystone/model/machine_model.hpp"
#include "drystone/model/site.hpp"

namespace drystone::firmware_like {
namespace {

std::string field_error(const std::filesystem::path& file, const std::string& field,
                        const std::string& problem) {
  return file.string() + ": " + field + ": " + problem;
}

std::string scalar(const YAML::Node& root, const std::filesystem::path& file,
                   const std::string& key, bool required) {
  const YAML::Node n = root[key];
  if (!n) {
    if (required) throw InputError(field_error(file, key, "missing"));
    return {};
  }
  if (!n.IsScalar()) throw InputError(field_error(file, key, "must be a string"));
  return n.as<std::string>();
}

std::filesystem::path relative_to(const std::filesystem::path& file, const std::string& p) {
  const std::filesystem::path path(p);
  return path.is_absolute() ? path : file.parent_path() / path;
}

}  // namespace

RunConfig load_run_config(const std::filesystem::path& file) {
  YAML::Node root;
  try {
    root = YAML::LoadFile(file.string());
  } catch (const YAML::BadFile&) {
    throw InputError(file.string() + ": cannot read the run configuration");
  } catch (const YAML::Exception& e) {
    throw InputError(file.string() + ": " + e.what());
  }
  if (!root.IsMap()) throw InputError(file.string() + ": must be a mapping");
  static const std::set<std::string> known = {
      "machine_urdf", "dbc", "site", "can", "mode", "event_log", "machine_timeout_s"};
  for (const auto& kv : root) {
    const std::string key = kv.first.as<std::string>();
    if (!known.count(key)) throw InputError(field_error(file, key, "unknown key"));
  }
  RunConfig c;
  c.source = file;
  c.machine_urdf = relative_to(file, scalar(root, file, "machine_urdf", true));
  c.dbc = relative_to(file, scalar(root, file, "dbc", true));
  c.site = relative_to(file, scalar(root, file, "site", true));
  c.can = scalar(root, file, "can", true);
  const std::string mode = scalar(root, file, "mode", false);
  if (mode == "supervised")
    c.mode = fsm::Mode::kSupervised;
  else if (!mode.empty() && mode != "autonomous")
    throw InputError(
        field_error(file, "mode", "must be autonomous or supervised (got " + mode + ")"));
  const std::string log = scalar(root, file, "event_log", false);
  c.event_log = log.empty() ? std::filesystem::path("events.jsonl") : std::filesystem::path(log);
  const std::string timeout = scalar(root, file, "machine_timeout_s", false);
  if (!timeout.empty()) {
    try {
      c.machine_timeout_s = std::stod(timeout);
    } catch (const std::exception&) {
      c.machine_timeout_s = -1.0;
    }
    if (!(c.machine_timeout_s > 0.0))
      throw InputError(field_error(file, "machine_timeout_s", "must be > 0 (got " + timeout + ")"));
  }
  return c;
}

bool SelfTestReport::ok() const {
  for (const SelfTestCheck& c : checks)
    if (!c.ok) return false;
  return !checks.empty();
}

std::string SelfTestReport::json() const {
  std::string s =
      "{\"self_test\":{\"ok\":" + std::string(ok() ? "true" : "false") + ",\"checks\":[";
  for (std::size_t i = 0; i < checks.size(); ++i) {
    if (i) s += ",";
    s += "{\"name\":" + json_string(checks[i].name) +
         ",\"ok\":" + (checks[i].ok ? "true" : "false") +
         ",\"detail\":" + json_string(checks[i].detail) + "}";
  }
  return s + "]}}";
}

SelfTestReport run_self_test(const RunConfig& config) {
  SelfTestReport r;
  const auto check = [&](const std::string& name, auto&& fn) {
    SelfTestCheck c{name, false, {}};
    try {
      c.detail = fn();
      c.ok = true;
    } catch (const std::exception& e) {
      c.detail = e.what();
    }
    r.checks.push_back(c);
    return c.ok;
  };
  std::optional<model::MachineModel> machine;
  check("machine model", [&] {
    machine.emplace(model::MachineModel::load(config.machine_urdf));
    return config.machine_urdf.string() + ": " + std::to_string(model::kJointCount) + " joints";
  });
  std::optional<hal::Dbc> dbc;
  RuntimeConfig rc;
  check("dbc", [&] {
    dbc.emplace(hal::Dbc::from_file(config.dbc.string()));
    const hal::HeapMessages messages(*dbc);  // every message and signal the protocol uses
    rc = RuntimeConfig::from_dbc(*dbc);
    return config.dbc.string() + ": " + std::to_string(dbc->messages().size()) +
           " messages, cycle " +
           std::to_string(std::chrono::duration_cast<std::chrono::milliseconds>(rc.cycle).count()) +
           " ms, deadman " +
           std::to_string(
               std::chrono::duration_cast<std::chrono::milliseconds>(rc.deadman).count()) +
           " ms";
  });
  check("site", [&] {
    const model::SiteSpec site = model::load_site(config.site);
    return config.site.string() + ": " + site.name;
  });
  std::unique_ptr<hal::CanBus> bus;
  const bool bus_ok = check("transport", [&] {
    bus = hal::open_can_bus(config.can);
    return bus->name() + " open";
  });
  if (bus_ok && machine && dbc) {
    check("machine reachable", [&]() -> std::string {
      hal::HeapDriverConfig dc;
      dc.joint_limits = machine->joint_limits();
      dc.protocol = hal::ProtocolConfig::from_dbc(*dbc);
      hal::HeapCanDriver driver(*bus, *dbc, dc);
      hal::SteadyClock clock;
      if (!driver.configure(clock.now())) throw std::runtime_error("driver configure refused");
      const hal::Time end = clock.now() + hal::from_seconds(config.machine_timeout_s);
      while (clock.now() < end) {
        driver.update(clock.now());
        // Received, not merely "not yet timed out": every state message and the status.
        if (driver.joint_state().valid && driver.machine_status().valid &&
            !driver.fault_flags().communication_lost)
          return "machine heartbeat and states fresh on " + bus->name();
        std::this_thread::sleep_for(std::chrono::milliseconds(10));
      }
      throw std::runtime_error("no machine heartbeat within " +
                               std::to_string(config.machine_timeout_s) + " s on " + bus->name());
    });
  }
  return r;
}

}  // namespace drystone::firmware_like
