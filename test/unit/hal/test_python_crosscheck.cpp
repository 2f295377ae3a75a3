// Cross-checks our DBC codec against an independent decoder: Debian's python3-canmatrix reads
// heap.dbc and decodes frames we encoded; a from-scratch Python CRC-8 checks our Crc8 signals.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <random>
#include <sstream>

#include "drystone/hal/e2e.hpp"
#include "drystone/hal/heap_protocol.hpp"
#include "hal_test_support.hpp"

namespace drystone::hal {
namespace {

constexpr const char* kPython = "/usr/bin/python3";

std::string hex(const CanFrame& f) {
  std::string s;
  char b[3];
  for (std::size_t i = 0; i < f.length; ++i) {
    std::snprintf(b, sizeof b, "%02X", f.data[i]);
    s += b;
  }
  return s;
}

TEST(PythonCanmatrixCrossCheck, IndependentDecoderGivesTheSamePhysicalValuesAndCrc) {
  if (::access(kPython, X_OK) != 0)
    GTEST_SKIP() << kPython << " not found: install Debian's python3";
  if (std::system("/usr/bin/python3 -c 'import canmatrix.formats' >/dev/null 2>&1") != 0) {
    GTEST_SKIP() << "python3-canmatrix not importable by /usr/bin/python3: apt-get install "
                    "python3-canmatrix";
  }
  const Dbc& dbc = test::heap_dbc_for_tests();
  E2eEndpoint controller(dbc, heap_dbc::kControllerNode, ProtocolConfig::from_dbc(dbc));
  E2eEndpoint machine(dbc, heap_dbc::kMachineNode, ProtocolConfig::from_dbc(dbc));
  std::vector<CanFrame> frames;
  std::vector<std::map<std::string, double>> expected;
  std::mt19937_64 rng(2024);
  // Every message at its minimum, its maximum and at seeded random values; counter and CRC by us.
  for (const auto& m : dbc.messages()) {
    for (int trial = 0; trial < 6; ++trial) {
      CanFrame f = E2eEndpoint::blank_frame(m);
      std::map<std::string, double> values;
      for (const auto& s : m.signals) {
        if (s.name == "Counter" || s.name == "Crc8") continue;
        const double v = trial == 0 ? s.minimum
                         : trial == 1
                             ? s.maximum
                             : std::uniform_real_distribution<double>(s.minimum, s.maximum)(rng);
        ASSERT_EQ(s.encode(v, f.bytes()), CodecStatus::kOk) << m.name << "." << s.name;
        values[s.name] = v;
      }
      (m.sender == heap_dbc::kControllerNode ? controller : machine).protect(m, f);
      frames.push_back(f);
      expected.push_back(values);
    }
  }
  // Frames as the protocol classes build them.
  MachineSideProtocol machine_side(dbc);
  JointState js;
  js.position = test::mid_joint_positions();
  js.velocity = {0.5, -0.25, 0.125, -0.75, 1.0, -1.5, 0.9};
  std::array<CanFrame, 5> joint_frames;
  ASSERT_EQ(machine_side.encode_joint_state(js, joint_frames), CodecStatus::kOk);
  for (const auto& f : joint_frames) {
    frames.push_back(f);
    expected.emplace_back();
  }
  const auto dir = std::filesystem::temp_directory_path() /
                   ("drystone_hal_xcheck_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  const auto frames_path = dir / "frames.txt";
  const auto stderr_path = dir / "stderr.txt";
  {
    std::ofstream out(frames_path);
    for (const auto& f : frames) {
      char id[16];
      std::snprintf(id, sizeof id, "%X", f.id);
      out << id << ' ' << hex(f) << '\n';
    }
  }
  const std::string command =
      std::string(kPython) + " " + DRYSTONE_SOURCE_DIR "/test/unit/hal/decode_frames.py " +
      default_heap_dbc_path() + " " + frames_path.string() + " 2>" + stderr_path.string();
  FILE* pipe = ::popen(command.c_str(), "r");
  ASSERT_NE(pipe, nullptr);
  std::string output;
  char buffer[4096];
  while (std::size_t n = std::fread(buffer, 1, sizeof buffer, pipe)) output.append(buffer, n);
  const int status = ::pclose(pipe);
  std::ifstream err_in(stderr_path);
  const std::string err((std::istreambuf_iterator<char>(err_in)), std::istreambuf_iterator<char>());
  std::filesystem::remove_all(dir);
  ASSERT_EQ(status, 0) << "decoder failed: " << err;
  const auto decoded = nlohmann::json::parse(output);
  ASSERT_EQ(decoded.size(), frames.size());
  std::size_t compared = 0;
  for (std::size_t i = 0; i < frames.size(); ++i) {
    const MessageDef& m = *dbc.find(frames[i].id);
    for (const auto& s : m.signals) {
      ASSERT_TRUE(decoded[i].contains(s.name)) << m.name << "." << s.name;
      const double theirs = decoded[i][s.name].get<double>();
      EXPECT_NEAR(theirs, s.decode(frames[i].bytes()), std::abs(s.factor) * 1e-6)
          << m.name << "." << s.name;
      if (auto it = expected[i].find(s.name); it != expected[i].end()) {
        EXPECT_NEAR(theirs, it->second, std::abs(s.factor) * 0.5 + 1e-12)
            << m.name << "." << s.name;
      }
      ++compared;
    }
    EXPECT_EQ(decoded[i]["_crc8"].get<int>(), frames[i].data[7]) << m.name;
  }
  // The protocol's joint frames carry the joint values we put in.
  const std::size_t first_joint_frame = frames.size() - joint_frames.size();
  ControllerSideProtocol reader(dbc);
  for (std::size_t j = 0; j < model::kJointCount; ++j) {
    const JointSignals& js_sig = reader.joint_signals()[j];
    for (std::size_t k = first_joint_frame; k < frames.size(); ++k) {
      if (frames[k].id == js_sig.position_message->id) {
        EXPECT_NEAR(decoded[k][js_sig.position->name].get<double>(), js.position[j], 1e-4)
            << model::kJointNames[j];
      }
      if (frames[k].id == js_sig.velocity_message->id) {
        EXPECT_NEAR(decoded[k][js_sig.velocity->name].get<double>(), js.velocity[j], 1e-4)
            << model::kJointNames[j];
      }
    }
  }
  EXPECT_GT(compared, 400U);
}

}  // namespace
}  // namespace drystone::hal
