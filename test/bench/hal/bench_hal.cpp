// Encode + decode time per CAN frame for the HEAP protocol: the generic DBC codec per signal, a
// whole protocol cycle (machine encodes, controller validates and decodes), and the cannelloni
// datagram codec.
#include <benchmark/benchmark.h>

#include <vector>

#include "drystone/hal/cannelloni_bus.hpp"
#include "drystone/hal/dbc.hpp"
#include "drystone/hal/heap_protocol.hpp"

namespace {

using namespace drystone::hal;

const Dbc& dbc() {
  static const Dbc d = Dbc::from_file(default_heap_dbc_path());
  return d;
}

// One JOINT_POS_1 frame: three 16-bit signals encoded, then decoded.
void BM_SignalCodecOneFrame(benchmark::State& state) {
  const MessageDef& m = dbc().message("JOINT_POS_1");
  const SignalDef* s[3] = {&m.signal("SlewPosition"), &m.signal("BoomPosition"),
                           &m.signal("DipperPosition")};
  CanFrame f = E2eEndpoint::blank_frame(m);
  double x = 0.1;
  for (auto _ : state) {
    for (const SignalDef* sig : s) benchmark::DoNotOptimize(sig->encode(x, f.bytes()));
    double sum = 0;
    for (const SignalDef* sig : s) sum += sig->decode(f.bytes());
    benchmark::DoNotOptimize(sum);
    x = x > 0.5 ? 0.1 : x + 1e-4;
  }
  state.SetItemsProcessed(state.iterations());
  state.SetLabel("frames (encode+decode)");
}
BENCHMARK(BM_SignalCodecOneFrame);

// A full machine state cycle: 10 frames encoded by MachineSideProtocol (with counter + CRC), then
// checked (DLC, CRC, counter, range) and decoded by ControllerSideProtocol.
void BM_ProtocolCycleEncodeCheckDecode(benchmark::State& state) {
  MachineSideProtocol machine(dbc());
  ControllerSideProtocol controller(dbc());
  MachineSnapshot snap;
  snap.joints.position = {0.3, -0.5, 1.5, 0.9, 0.8, 0.1, -1.2};
  snap.pose.valid = true;
  std::vector<CanFrame> frames;
  Time now{0};
  controller.start(now);
  std::int64_t frame_count = 0;
  for (auto _ : state) {
    now += std::chrono::milliseconds(20);
    frames.clear();
    machine.append_due_frames(now, snap, frames);
    for (const auto& f : frames) benchmark::DoNotOptimize(controller.handle(f, now));
    frame_count += static_cast<std::int64_t>(frames.size());
  }
  state.SetItemsProcessed(frame_count);
  state.SetLabel("frames (encode+check+decode)");
}
BENCHMARK(BM_ProtocolCycleEncodeCheckDecode);

void BM_CannelloniDatagramCodec(benchmark::State& state) {
  std::vector<CanFrame> frames(10);
  for (std::size_t i = 0; i < frames.size(); ++i) {
    frames[i].id = 0x200 + static_cast<std::uint32_t>(i);
    frames[i].length = 8;
  }
  std::vector<std::uint8_t> datagram;
  std::vector<CanFrame> decoded;
  for (auto _ : state) {
    datagram.clear();
    decoded.clear();
    encode_cannelloni_datagram(1, frames, datagram);
    benchmark::DoNotOptimize(decode_cannelloni_datagram(datagram, decoded));
  }
  state.SetItemsProcessed(state.iterations() * static_cast<std::int64_t>(frames.size()));
  state.SetLabel("frames (encode+decode)");
}
BENCHMARK(BM_CannelloniDatagramCodec);

}  // namespace
