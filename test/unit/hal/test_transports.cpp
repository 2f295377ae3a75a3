#include <gtest/gtest.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cstring>
#include <sstream>

#include "drystone/hal/can_uri.hpp"
#include "drystone/hal/candump_log.hpp"
#include "drystone/hal/cannelloni_bus.hpp"
#include "drystone/hal/inproc_bus.hpp"
#include "drystone/hal/socketcan_bus.hpp"

namespace drystone::hal {
namespace {

CanFrame make_frame(std::uint32_t id, std::initializer_list<std::uint8_t> bytes,
                    bool extended = false) {
  CanFrame f;
  f.id = id;
  f.extended = extended;
  f.length = static_cast<std::uint8_t>(bytes.size());
  std::copy(bytes.begin(), bytes.end(), f.data.begin());
  return f;
}

// Frames a transport returns after a send, polled a bounded number of times (no sleeps: loopback
// UDP delivery is immediate on Linux; the bound only protects against a hang).
std::vector<CanFrame> receive_n(CanBus& bus, std::size_t n) {
  std::vector<CanFrame> out;
  for (int attempt = 0; attempt < 1'000'000 && out.size() < n; ++attempt) {
    CanFrame f;
    const IoStatus status = bus.receive(f);
    if (status == IoStatus::Ok) out.push_back(f);
    if (status == IoStatus::Error) break;
  }
  return out;
}

TEST(InprocBus, DeliversToOtherEndpointsInOrderButNotToTheSender) {
  InprocNetwork network;
  auto a = network.open("heap");
  auto b = network.open("heap");
  auto c = network.open("heap");
  auto other = network.open("elsewhere");
  ASSERT_EQ(a->send(make_frame(0x100, {1, 2})), IoStatus::Ok);
  ASSERT_EQ(a->send(make_frame(0x101, {3})), IoStatus::Ok);
  for (CanBus* receiver : {static_cast<CanBus*>(b.get()), static_cast<CanBus*>(c.get())}) {
    const auto got = receive_n(*receiver, 2);
    ASSERT_EQ(got.size(), 2U);
    EXPECT_TRUE(got[0].same_content(make_frame(0x100, {1, 2})));
    EXPECT_TRUE(got[1].same_content(make_frame(0x101, {3})));
  }
  CanFrame f;
  EXPECT_EQ(a->receive(f), IoStatus::WouldBlock);
  EXPECT_EQ(other->receive(f), IoStatus::WouldBlock);
}

TEST(InprocBus, FullQueueIsWouldBlockAndMalformedFrameIsError) {
  InprocNetwork network(2);
  auto a = network.open("x");
  auto b = network.open("x");
  EXPECT_EQ(a->send(make_frame(1, {})), IoStatus::Ok);
  EXPECT_EQ(a->send(make_frame(2, {})), IoStatus::Ok);
  EXPECT_EQ(a->send(make_frame(3, {})), IoStatus::WouldBlock);
  CanFrame bad = make_frame(0x800, {});  // 12-bit id in a standard frame
  EXPECT_EQ(a->send(bad), IoStatus::Error);
  EXPECT_FALSE(a->last_error().empty());
}

TEST(SocketCanBus, OpenFailsWithAClearMessageOrRoundTrips) {
  try {
    SocketCanBus bus("vcan0");
    // A kernel with CAN and a vcan0: a frame we send is not echoed to us, but the open worked.
    CanFrame f;
    EXPECT_NE(bus.receive(f), IoStatus::Error);
    EXPECT_EQ(bus.send(make_frame(0x123, {0xDE, 0xAD})), IoStatus::Ok);
  } catch (const CanBusError& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("socketcan:vcan0"), std::string::npos) << what;
    EXPECT_NE(what.find("errno"), std::string::npos) << what;
    if (what.find("socket(AF_CAN") != std::string::npos) {
      EXPECT_NE(what.find(std::strerror(EAFNOSUPPORT)), std::string::npos) << what;
    }
  }
  EXPECT_THROW(open_can_bus("socketcan:can0"), CanBusError);
}

TEST(Cannelloni, DatagramEncodingIsTheV2WireFormat) {
  std::vector<CanFrame> frames = {make_frame(0x123, {0xDE, 0xAD, 0xBE, 0xEF}),
                                  make_frame(0x1ABCDEF0, {0x01}, true)};
  CanFrame rtr = make_frame(0x7FF, {});
  rtr.remote = true;
  rtr.length = 2;
  frames.push_back(rtr);
  std::vector<std::uint8_t> d;
  encode_cannelloni_datagram(7, frames, d);
  const std::vector<std::uint8_t> expected = {2, 0,    7,    0,    3,    0x00, 0x00, 0x01, 0x23,
                                              4, 0xDE, 0xAD, 0xBE, 0xEF, 0x9A, 0xBC, 0xDE, 0xF0,
                                              1, 0x01, 0x40, 0x00, 0x07, 0xFF, 2};
  EXPECT_EQ(d, expected);
  std::vector<CanFrame> decoded;
  const auto result = decode_cannelloni_datagram(d, decoded);
  ASSERT_TRUE(result.ok) << result.error;
  EXPECT_EQ(result.seq_no, 7);
  ASSERT_EQ(decoded.size(), 3U);
  for (std::size_t i = 0; i < 3; ++i) EXPECT_TRUE(decoded[i].same_content(frames[i])) << i;
}

TEST(Cannelloni, MalformedDatagramsAreRejectedWithoutReadingPastTheBuffer) {
  std::vector<std::uint8_t> good;
  encode_cannelloni_datagram(1, std::vector<CanFrame>{make_frame(0x10, {1, 2, 3})}, good);
  std::vector<std::vector<std::uint8_t>> bad = {
      {},
      {2, 0, 0, 0},                             // short header
      {1, 0, 0, 0, 0},                          // version 1
      {2, 1, 0, 0, 0},                          // ACK op code
      {2, 0, 0, 0, 1, 0, 0, 0},                 // truncated frame header
      {2, 0, 0, 0, 1, 0, 0, 0, 0x10, 9},        // len 9
      {2, 0, 0, 0, 1, 0, 0, 0, 0x10, 0x88, 0},  // CAN FD
      {2, 0, 0, 0, 1, 0x20, 0, 0, 0x10, 0},     // error frame
      {2, 0, 0, 0, 2, 0, 0, 0, 0x10, 0},        // count says 2, one present
      {2, 0, 0, 0, 1, 0, 0, 0x08, 0x00, 0},     // 12-bit standard id
  };
  std::vector<std::uint8_t> truncated_data(good.begin(), good.end() - 1);
  bad.push_back(truncated_data);
  std::vector<std::uint8_t> trailing = good;
  trailing.push_back(0);
  bad.push_back(trailing);
  for (const auto& d : bad) {
    std::vector<CanFrame> frames;
    // Exact-size heap copies let ASan catch any read past the end.
    auto copy = std::make_unique<std::uint8_t[]>(d.size() + 1);
    std::memcpy(copy.get(), d.data(), d.size());
    const auto result = decode_cannelloni_datagram(std::span(copy.get(), d.size()), frames);
    EXPECT_FALSE(result.ok) << d.size() << " bytes";
    EXPECT_FALSE(result.error.empty());
    EXPECT_TRUE(frames.empty());
  }
  // Every prefix of a valid two-frame datagram is rejected too.
  std::vector<std::uint8_t> two;
  encode_cannelloni_datagram(
      1, std::vector<CanFrame>{make_frame(0x10, {1, 2, 3}), make_frame(0x11, {4})}, two);
  for (std::size_t n = 0; n < two.size(); ++n) {
    std::vector<CanFrame> frames;
    EXPECT_FALSE(decode_cannelloni_datagram(std::span(two.data(), n), frames).ok) << n;
  }
}

std::uint16_t free_udp_port() {
  const int fd = ::socket(AF_INET, SOCK_DGRAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  ::bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof a);
  socklen_t len = sizeof a;
  ::getsockname(fd, reinterpret_cast<sockaddr*>(&a), &len);
  ::close(fd);
  return ntohs(a.sin_port);
}

TEST(CannelloniBus, TwoEndpointsOnLoopbackExchangeFramesBothWays) {
  const std::uint16_t port_a = free_udp_port();
  const std::uint16_t port_b = free_udp_port();
  auto a =
      open_can_bus("cannelloni:127.0.0.1:" + std::to_string(port_b) + ":" + std::to_string(port_a));
  auto b =
      open_can_bus("cannelloni:127.0.0.1:" + std::to_string(port_a) + ":" + std::to_string(port_b));
  ASSERT_EQ(a->send(make_frame(0x200, {1, 2, 3, 4, 5, 6, 7, 8})), IoStatus::Ok);
  ASSERT_EQ(a->send(make_frame(0x1FFFFFFF, {9}, true)), IoStatus::Ok);
  const auto at_b = receive_n(*b, 2);
  ASSERT_EQ(at_b.size(), 2U);
  EXPECT_TRUE(at_b[0].same_content(make_frame(0x200, {1, 2, 3, 4, 5, 6, 7, 8})));
  EXPECT_TRUE(at_b[1].same_content(make_frame(0x1FFFFFFF, {9}, true)));
  EXPECT_NE(at_b[0].timestamp, Time{0});
  ASSERT_EQ(b->send(make_frame(0x081, {0xAA})), IoStatus::Ok);
  const auto at_a = receive_n(*a, 1);
  ASSERT_EQ(at_a.size(), 1U);
  EXPECT_TRUE(at_a[0].same_content(make_frame(0x081, {0xAA})));
}

TEST(CannelloniBus, MalformedDatagramOnTheWireIsDroppedAndCounted) {
  const std::uint16_t port = free_udp_port();
  CannelloniBus bus("127.0.0.1", 9, port);
  const int raw = ::socket(AF_INET, SOCK_DGRAM, 0);
  sockaddr_in to{};
  to.sin_family = AF_INET;
  to.sin_port = htons(port);
  to.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  const std::uint8_t garbage[] = {2, 0, 0, 0, 5, 0, 0};
  ASSERT_EQ(::sendto(raw, garbage, sizeof garbage, 0, reinterpret_cast<sockaddr*>(&to), sizeof to),
            static_cast<ssize_t>(sizeof garbage));
  std::vector<std::uint8_t> good;
  encode_cannelloni_datagram(0, std::vector<CanFrame>{make_frame(0x42, {7})}, good);
  ASSERT_EQ(::sendto(raw, good.data(), good.size(), 0, reinterpret_cast<sockaddr*>(&to), sizeof to),
            static_cast<ssize_t>(good.size()));
  ::close(raw);
  const auto got = receive_n(bus, 1);
  ASSERT_EQ(got.size(), 1U);
  EXPECT_TRUE(got[0].same_content(make_frame(0x42, {7})));
  EXPECT_EQ(bus.malformed_datagrams(), 1U);
  EXPECT_NE(bus.last_error().find("malformed cannelloni datagram"), std::string::npos)
      << bus.last_error();
}

TEST(CandumpLog, ParsesAndFormatsTheCanUtilsFormat) {
  CandumpRecord r;
  std::string error;
  ASSERT_TRUE(parse_candump_line("(1436509052.249713) can0 123#DEADBEEF", r, error)) << error;
  EXPECT_EQ(r.interface_name, "can0");
  EXPECT_EQ(r.timestamp, std::chrono::seconds(1436509052) + std::chrono::microseconds(249713));
  EXPECT_TRUE(r.frame.same_content(make_frame(0x123, {0xDE, 0xAD, 0xBE, 0xEF})));
  EXPECT_EQ(format_candump_line(r), "(1436509052.249713) can0 123#DEADBEEF");
  ASSERT_TRUE(parse_candump_line("(0000000001.000000) vcan1 1ABCDEF0#", r, error)) << error;
  EXPECT_TRUE(r.frame.extended);
  EXPECT_EQ(r.frame.length, 0);
  ASSERT_TRUE(parse_candump_line("(1.5) can0 7FF#R", r, error)) << error;
  EXPECT_TRUE(r.frame.remote);
}

TEST(CandumpLog, MalformedLinesAreRejectedWithTheirLineNumber) {
  const char* bad_lines[] = {
      "1436509052.249713 can0 123#DE",
      "(1436509052.249713 can0 123#DE",
      "(14365.x) can0 123#DE",
      "(1.0) can0 123DE",
      "(1.0) can0 12#DE",
      "(1.0) can0 800#DE",
      "(1.0) can0 123#DEA",
      "(1.0) can0 123#DEADBEEFDEADBEEF00",
      "(1.0) can0 123#ZZ",
      "(1.0) can0 123##0DEAD",
      "(1.0)can0 123#DE",
  };
  for (const char* line : bad_lines) {
    std::istringstream in(std::string("(1.000000) can0 100#01\n\n") + line + "\n");
    try {
      (void)read_candump_log(in, "fixture.log");
      ADD_FAILURE() << "accepted: " << line;
    } catch (const CandumpParseError& e) {
      EXPECT_EQ(e.line(), 3) << e.what();
      EXPECT_EQ(std::string(e.what()).rfind("fixture.log:3:", 0), 0U) << e.what();
    }
  }
}

TEST(CandumpLog, RecordThenReplayGivesTheSameFramesAtTheRecordedPace) {
  InprocNetwork network;
  auto tx = network.open("rec");
  auto rx = network.open("rec");
  ManualClock clock(std::chrono::seconds(1000));
  std::ostringstream log;
  CandumpLogWriter writer(log, "can0", clock);
  RecordingBus recorder(*rx, writer);
  std::vector<CanFrame> sent = {make_frame(0x100, {1}), make_frame(0x200, {2, 3}),
                                make_frame(0x1234567, {4}, true)};
  for (const auto& f : sent) {
    ASSERT_EQ(tx->send(f), IoStatus::Ok);
    CanFrame got;
    ASSERT_EQ(recorder.receive(got), IoStatus::Ok);
    clock.advance(std::chrono::milliseconds(20));
  }
  std::istringstream in(log.str());
  auto records = read_candump_log(in, "recorded");
  ASSERT_EQ(records.size(), 3U);
  ManualClock replay_clock;
  CandumpReplayBus replay(records, &replay_clock);
  CanFrame f;
  ASSERT_EQ(replay.receive(f), IoStatus::Ok);
  EXPECT_TRUE(f.same_content(sent[0]));
  EXPECT_EQ(replay.receive(f), IoStatus::WouldBlock);  // the next one is 20 ms later
  replay_clock.advance(std::chrono::milliseconds(20));
  ASSERT_EQ(replay.receive(f), IoStatus::Ok);
  EXPECT_TRUE(f.same_content(sent[1]));
  replay_clock.advance(std::chrono::milliseconds(20));
  ASSERT_EQ(replay.receive(f), IoStatus::Ok);
  EXPECT_TRUE(f.same_content(sent[2]));
  EXPECT_TRUE(replay.finished());
}

TEST(CanUri, SelectsTheTransportAndRejectsBadUrisByName) {
  InprocNetwork network;
  auto bus = open_can_bus("inproc:heap", {&network});
  EXPECT_EQ(bus->name(), "inproc:heap");
  for (const char* uri : {"", "can0", "tcp:1.2.3.4", "inproc:", "cannelloni:127.0.0.1:20000",
                          "cannelloni:127.0.0.1:x:20001", "cannelloni:127.0.0.1:70000:1",
                          "cannelloni:127.0.0.1:0:1", "socketcan:a:b"}) {
    try {
      (void)open_can_bus(uri, {&network});
      ADD_FAILURE() << "accepted " << uri;
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find(std::string("'") + uri + "'"), std::string::npos)
          << e.what();
    }
  }
  EXPECT_THROW(open_can_bus("inproc:heap"), std::invalid_argument);  // no network given
}

}  // namespace
}  // namespace drystone::hal
