#pragma once
/// @file fault_injecting_bus.hpp
/// A CanBus wrapper that injects the IEC 61784-3 communication errors into the frames it
/// receives from (and optionally sends to) the wrapped bus, for tests of the E2E checks:
/// corruption, repetition, wrong order, loss, delay, insertion and masquerade.
///
/// Each fault has a probability per frame, an optional id filter and an optional budget
/// (max_events) so a test can inject exactly one event. Randomness comes from a seeded
/// std::mt19937_64: the same seed and frame sequence give the same faults.
/// Delay needs the injected Clock: delayed frames are released once clock.now() >= release time.
/// Not thread-safe.

#include <cstdint>
#include <deque>
#include <optional>
#include <random>
#include <string>

#include "drystone/hal/can_bus.hpp"
#include "drystone/hal/time.hpp"

namespace drystone::hal {

struct FaultSpec {
  double probability{0.0};                  ///< per matching frame, 0..1
  std::optional<std::uint32_t> only_id;     ///< apply only to this CAN id
  std::optional<std::uint64_t> max_events;  ///< stop after this many injections
};

struct FaultInjectionConfig {
  FaultSpec corrupt;  ///< flip one random data bit
  FaultSpec repeat;   ///< deliver the frame twice
  FaultSpec reorder;  ///< hold the frame back and deliver it after the next frame of its id
  FaultSpec drop;     ///< lose the frame
  FaultSpec delay;    ///< deliver the frame `delay_by` later
  Duration delay_by{0};
  FaultSpec insert;  ///< insert an extra frame with id `insert_id` and random payload
  std::uint32_t insert_id{0};
  FaultSpec masquerade;  ///< re-label the frame with id `masquerade_id` (payload unchanged)
  std::uint32_t masquerade_id{0};
  bool apply_to_send{false};  ///< also inject into frames sent through the wrapper
  std::uint64_t seed{1};
};

struct FaultInjectionCounts {
  std::uint64_t corrupted{0}, repeated{0}, reordered{0}, dropped{0}, delayed{0}, inserted{0},
      masqueraded{0};
};

class FaultInjectingBus final : public CanBus {
 public:
  /// inner and clock must outlive the wrapper.
  FaultInjectingBus(CanBus& inner, const Clock& clock, FaultInjectionConfig config);

  [[nodiscard]] IoStatus send(const CanFrame& frame) override;
  [[nodiscard]] IoStatus receive(CanFrame& frame) override;
  std::string last_error() const override { return inner_.last_error(); }
  std::string name() const override { return "faulty:" + inner_.name(); }

  /// Replaces the fault configuration (counts and queued frames are kept; the RNG is not reseeded).
  void set_config(const FaultInjectionConfig& config) { config_ = config; }
  const FaultInjectionCounts& counts() const { return counts_; }

 private:
  struct Queued {
    CanFrame frame;
    Time release{0};
  };
  bool fires(FaultSpec& spec, const CanFrame& frame, std::uint64_t& used);
  // Runs one frame through the fault pipeline, appending what survives to `out`.
  void inject(const CanFrame& frame, std::deque<Queued>& out);

  CanBus& inner_;
  const Clock& clock_;
  FaultInjectionConfig config_;
  std::mt19937_64 rng_;
  FaultInjectionCounts counts_;
  FaultInjectionCounts budget_used_;
  std::deque<Queued> rx_queue_;
  std::deque<Queued> tx_queue_;
  std::optional<CanFrame> held_for_reorder_;
};

}  // namespace drystone::hal
