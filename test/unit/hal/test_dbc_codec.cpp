#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <random>

#include "drystone/hal/crc8.hpp"
#include "drystone/hal/dbc.hpp"
#include "drystone/hal/e2e.hpp"
#include "hal_test_support.hpp"

namespace drystone::hal {
namespace {

using test::heap_dbc_for_tests;

TEST(Crc8, J1850CheckValueMatchesTheStandard) {
  const std::string check = "123456789";
  EXPECT_EQ(
      crc8_j1850(std::span(reinterpret_cast<const std::uint8_t*>(check.data()), check.size())),
      0x4B);
}

TEST(Crc8, EverySingleBitFlipChangesTheFrameCrc) {
  CanFrame f;
  f.id = 0x200;
  f.length = 8;
  f.data = {1, 2, 3, 4, 5, 6, 7, 0};
  const auto reference = e2e_frame_crc(f, 7);
  for (unsigned bit = 0; bit < 56; ++bit) {
    CanFrame g = f;
    g.data[bit / 8] ^= static_cast<std::uint8_t>(1U << (bit % 8));
    EXPECT_NE(e2e_frame_crc(g, 7), reference) << "bit " << bit;
  }
  CanFrame other_id = f;
  other_id.id = 0x201;
  EXPECT_NE(e2e_frame_crc(other_id, 7), reference);
}

TEST(DbcParser, HeapDbcDefinesEveryProtocolMessageWithCycleTimes) {
  const Dbc& dbc = heap_dbc_for_tests();
  EXPECT_EQ(dbc.messages().size(), 18U);
  EXPECT_EQ(dbc.integer_attribute("DrystoneDeadmanTimeMs"), 100);
  for (const auto& m : dbc.messages()) {
    EXPECT_EQ(m.dlc, 8U) << m.name;
    EXPECT_NE(m.find_signal("Counter"), nullptr) << m.name;
    EXPECT_NE(m.find_signal("Crc8"), nullptr) << m.name;
    if (m.name.rfind("OPERATOR_", 0) == 0) {
      EXPECT_EQ(m.cycle_time_ms, 0) << m.name;
    } else {
      EXPECT_EQ(m.cycle_time_ms, 20) << m.name;
    }
  }
  const MessageDef& orientation = dbc.message("CABIN_POSE_ORIENTATION");
  EXPECT_EQ(orientation.signal("Roll").byte_order, ByteOrder::kMotorola);
  EXPECT_EQ(dbc.message("MACHINE_STATUS").signal("MachineMode").value_descriptions.at(4), "Fault");
  EXPECT_EQ(ProtocolConfig::from_dbc(dbc).deadman, std::chrono::milliseconds(100));
}

TEST(DbcParser, MissingFileThrowsNamingTheFile) {
  try {
    (void)Dbc::from_file("/nonexistent/heap.dbc");
    FAIL() << "no exception";
  } catch (const DbcError& e) {
    EXPECT_NE(std::string(e.what()).find("/nonexistent/heap.dbc"), std::string::npos) << e.what();
  }
}

struct MalformedCase {
  const char* text;
  int line;
  const char* problem;
};

TEST(DbcParser, MalformedInputThrowsNamingLineAndProblem) {
  const MalformedCase cases[] = {
      {"BU_: A\nBO_ 100 M: 8 A\n SG_ S : 0|16@2+ (1,0) [0|1] \"\" A\n", 3, "byte order"},
      {"BU_: A\nBO_ 100 M: 8 A\n SG_ S : 60|16@1+ (1,0) [0|1] \"\" A\n", 3, "does not fit"},
      {"BU_: A\nBO_ 100 M: 9 A\n", 2, "DLC 9"},
      {"BU_: A\nBO_ 100 M: 8 A\n SG_ S : 0|8@1+ (1,0) [0|1] \"\" A\n SG_ T : 4|8@1+ (1,0) [0|1] "
       "\"\" A\n",
       4, "overlaps"},
      {"BU_: A\nBO_ 100 M: 8 A\n SG_ S : 0|8@1+ (1,0 [0|1] \"\" A\n", 3, "expected ')'"},
      {"BU_: A\nBO_ 100 M: 8 A\n\nFOO_ 1;\n", 4, "unknown DBC keyword"},
      {"BU_: A\nBO_ 100 M: 8 A\nBA_ \"GenMsgCycleTime\" BO_ 100 20;\n", 3, "without BA_DEF_"},
      {"BU_: A\nBO_ 100 M: 8 A\nCM_ BO_ 101 \"x\";\n", 3, "undefined message"},
      {"BU_: A\nBO_ 100 M: 8 B\n", 2, "not a BU_ node"},
      {"BU_: A\nBO_ 100 M: 8 A\n SG_ S m0 : 0|8@1+ (1,0) [0|1] \"\" A\n", 3, "multiplexed"},
      {"BU_: A\nBO_ 100 M: 8 A\nCM_ \"unterminated;\n", 3, "unterminated string"},
      {"BU_: A\nBO_ 100 M: 8 A\nBO_ 100 N: 8 A\n", 3, "duplicate message id"},
  };
  for (const auto& c : cases) {
    try {
      (void)Dbc::from_string(c.text, "bad.dbc");
      ADD_FAILURE() << "accepted: " << c.text;
    } catch (const DbcError& e) {
      const std::string what = e.what();
      EXPECT_EQ(e.line(), c.line) << what;
      EXPECT_EQ(what.rfind("bad.dbc:" + std::to_string(c.line) + ":", 0), 0U) << what;
      EXPECT_NE(what.find(c.problem), std::string::npos) << what;
    }
  }
}

TEST(SignalCodec, IntelAndMotorolaSignedUnsignedMatchHandComputedBytes) {
  const Dbc dbc = Dbc::from_string(R"(
BU_: A
BO_ 291 T: 8 A
 SG_ IntelU12 : 4|12@1+ (1,0) [0|4095] "" A
 SG_ IntelS8 : 16|8@1- (0.5,-1) [-65|62.5] "" A
 SG_ MotoU16 : 31|16@0+ (1,0) [0|65535] "" A
 SG_ MotoS10 : 45|10@0- (1,0) [-512|511] "" A
)",
                                   "codec.dbc");
  const MessageDef& m = dbc.message("T");
  std::array<std::uint8_t, 8> data{};
  ASSERT_EQ(m.signal("IntelU12").encode(0xABC, data), CodecStatus::kOk);
  EXPECT_EQ(data[0], 0xC0);
  EXPECT_EQ(data[1], 0xAB);
  ASSERT_EQ(m.signal("IntelS8").encode(-3.0, data), CodecStatus::kOk);  // raw -4 = 0xFC
  EXPECT_EQ(data[2], 0xFC);
  ASSERT_EQ(m.signal("MotoU16").encode(0x1234, data), CodecStatus::kOk);  // MSB in byte 3
  EXPECT_EQ(data[3], 0x12);
  EXPECT_EQ(data[4], 0x34);
  // Motorola start bit 45 = byte 5 bit 5: 10 bits span byte5 bits 5..0 and byte6 bits 7..4.
  ASSERT_EQ(m.signal("MotoS10").encode(-2, data), CodecStatus::kOk);  // raw 0x3FE
  EXPECT_EQ(data[5] & 0x3F, 0x3F);
  EXPECT_EQ(data[6] & 0xF0, 0xE0);
  EXPECT_DOUBLE_EQ(m.signal("IntelU12").decode(data), 0xABC);
  EXPECT_DOUBLE_EQ(m.signal("IntelS8").decode(data), -3.0);
  EXPECT_DOUBLE_EQ(m.signal("MotoU16").decode(data), 0x1234);
  EXPECT_DOUBLE_EQ(m.signal("MotoS10").decode(data), -2.0);
  // Encoding one signal leaves the neighbours' bits alone.
  EXPECT_EQ(data[0] & 0x0F, 0);
  EXPECT_EQ(data[7], 0);
}

TEST(SignalCodec, RefusesNonFiniteOutOfRangeAndOverflowingValues) {
  const Dbc& dbc = heap_dbc_for_tests();
  const SignalDef& opening = dbc.message("GRAPPLE_CMD").signal("TargetOpening");
  std::array<std::uint8_t, 8> data{};
  EXPECT_EQ(opening.encode(std::nan(""), data), CodecStatus::kNotFinite);
  EXPECT_EQ(opening.encode(1.6001, data), CodecStatus::kOutOfRange);
  EXPECT_EQ(opening.encode(-0.001, data), CodecStatus::kRawOverflow);
  EXPECT_EQ(data, (std::array<std::uint8_t, 8>{}));  // failures leave the frame untouched
  const SignalDef& setpoint = dbc.message("ARM_CMD_1").signal("BoomSetpoint");
  EXPECT_EQ(setpoint.encode(3.2768, data), CodecStatus::kRawOverflow);
}

// Every signal of every message at its minimum, then at its maximum, then at seeded random values
// in between: decode(encode(x)) == x within half a quantisation step.
TEST(SignalCodec, EveryHeapMessageRoundTripsAtItsRangeLimits) {
  const Dbc& dbc = heap_dbc_for_tests();
  std::mt19937_64 rng(42);
  for (const auto& m : dbc.messages()) {
    for (int trial = 0; trial < 12; ++trial) {
      std::array<std::uint8_t, 8> data{};
      std::vector<double> values;
      for (const auto& s : m.signals) {
        double v = trial == 0   ? s.minimum
                   : trial == 1 ? s.maximum
                                : std::uniform_real_distribution<double>(s.minimum, s.maximum)(rng);
        values.push_back(v);
        ASSERT_EQ(s.encode(v, data), CodecStatus::kOk) << m.name << "." << s.name << " = " << v;
      }
      for (std::size_t i = 0; i < m.signals.size(); ++i) {
        const auto& s = m.signals[i];
        EXPECT_NEAR(s.decode(data), values[i], std::abs(s.factor) * 0.5 + 1e-12)
            << m.name << "." << s.name;
        EXPECT_TRUE(s.in_range(s.decode(data))) << m.name << "." << s.name;
      }
    }
    for (const auto& s : m.signals) {
      std::array<std::uint8_t, 8> data{};
      EXPECT_NE(s.encode(s.maximum + 2 * std::abs(s.factor), data), CodecStatus::kOk)
          << m.name << "." << s.name;
      EXPECT_NE(s.encode(s.minimum - 2 * std::abs(s.factor), data), CodecStatus::kOk)
          << m.name << "." << s.name;
    }
  }
}

}  // namespace
}  // namespace drystone::hal
