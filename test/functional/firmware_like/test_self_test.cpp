// drystone run's start-up self-test: the real configuration gets as far as the transport and
// fails there clearly on this kernel (no AF_CAN); configuration errors name file, field, value.
#include <gtest/gtest.h>

#include <fstream>

#include "drystone/firmware_like/runtime_loop.hpp"
#include "drystone/model/errors.hpp"

using namespace drystone::firmware_like;

namespace {
std::filesystem::path write_config(const std::string& name, const std::string& text) {
  const auto path = std::filesystem::path(DRYSTONE_BINARY_DIR) / name;
  std::ofstream(path) << text;
  return path;
}
std::string repo(const std::string& rel) {
  return std::string(DRYSTONE_SOURCE_DIR) + "/" + rel;
}
}  // namespace

TEST(SelfTest, RealMachineConfigPassesModelDbcSiteAndFailsClearlyOnTheMissingCanInterface) {
  const RunConfig config = load_run_config(repo("config/run/heap-socketcan.yaml"));
  EXPECT_EQ(config.can, "socketcan:can0");
  const SelfTestReport r = run_self_test(config);
  ASSERT_EQ(r.checks.size(), 4U);  // no "machine reachable" without a transport
  EXPECT_EQ(r.checks[0].name, "machine model");
  EXPECT_TRUE(r.checks[0].ok) << r.checks[0].detail;
  EXPECT_EQ(r.checks[1].name, "dbc");
  EXPECT_TRUE(r.checks[1].ok) << r.checks[1].detail;
  EXPECT_NE(r.checks[1].detail.find("cycle 20 ms, deadman 100 ms"), std::string::npos);
  EXPECT_TRUE(r.checks[2].ok) << r.checks[2].detail;
  EXPECT_EQ(r.checks[3].name, "transport");
  EXPECT_FALSE(r.checks[3].ok);
  EXPECT_NE(r.checks[3].detail.find("can0"), std::string::npos) << r.checks[3].detail;
  EXPECT_NE(r.checks[3].detail.find("Address family not supported by protocol (errno 97)"),
            std::string::npos)
      << r.checks[3].detail;
  EXPECT_FALSE(r.ok());
  EXPECT_NE(r.json().find("\"name\":\"transport\",\"ok\":false"), std::string::npos);
}

TEST(SelfTest, SilentMachineOnAnOpenTransportFailsTheReachabilityCheck) {
  RunConfig config = load_run_config(repo("config/run/heap-socketcan.yaml"));
  config.can = "cannelloni:127.0.0.1:29871:29872";  // nobody on the other end
  config.machine_timeout_s = 0.1;
  const SelfTestReport r = run_self_test(config);
  ASSERT_EQ(r.checks.size(), 5U);
  EXPECT_TRUE(r.checks[3].ok) << r.checks[3].detail;
  EXPECT_FALSE(r.checks[4].ok);
  EXPECT_NE(r.checks[4].detail.find("no machine heartbeat"), std::string::npos);
}

TEST(SelfTest, BadConfigurationNamesFileFieldAndValue) {
  const auto unknown =
      write_config("run_unknown.yaml", "machine_urdf: a\ndbc: b\nsite: c\ncan: d\nspeed: 3\n");
  try {
    load_run_config(unknown);
    FAIL();
  } catch (const drystone::InputError& e) {
    EXPECT_NE(std::string(e.what()).find("run_unknown.yaml: speed: unknown key"),
              std::string::npos);
  }
  const auto mode =
      write_config("run_mode.yaml", "machine_urdf: a\ndbc: b\nsite: c\ncan: d\nmode: fast\n");
  try {
    load_run_config(mode);
    FAIL();
  } catch (const drystone::InputError& e) {
    EXPECT_NE(std::string(e.what()).find("mode: must be autonomous or supervised (got fast)"),
              std::string::npos);
  }
  const auto missing = write_config("run_missing.yaml", "dbc: b\nsite: c\ncan: d\n");
  EXPECT_THROW(load_run_config(missing), drystone::InputError);
}

TEST(SelfTest, MissingModelFileIsAFailedCheckNotACrash) {
  RunConfig config = load_run_config(repo("config/run/heap-socketcan.yaml"));
  config.machine_urdf = "/nonexistent/heap.urdf";
  const SelfTestReport r = run_self_test(config);
  EXPECT_FALSE(r.checks[0].ok);
  EXPECT_NE(r.checks[0].detail.find("/nonexistent/heap.urdf"), std::string::npos)
      << r.checks[0].detail;
}
