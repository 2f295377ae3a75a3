#pragma once
// A narrated driver for the pure state machine: a fake clock, the cycle's inputs, and helpers that
// answer the machine's StartWork actions with completions carrying the right work id.
#include <gtest/gtest.h>

#include <algorithm>
#include <chrono>
#include <string>
#include <vector>

#include "drystone/fsm/state_machine.hpp"

namespace drystone::fsm::testing {

using namespace std::chrono_literals;

struct Harness {
  explicit Harness(Mode mode = Mode::kAutonomous) : m(mode) {}

  StateMachine m;
  Time t{0};
  Inputs in;
  std::vector<Action> actions;  // everything emitted so far
  std::vector<Action> recent;   // emitted by the last call
  std::vector<LogRecord> log;

  void drain() {
    recent = m.take_actions();
    actions.insert(actions.end(), recent.begin(), recent.end());
    for (LogRecord& r : m.take_log()) {
      EXPECT_FALSE(r.reason.empty()) << "every record carries a reason";
      log.push_back(std::move(r));
    }
  }
  /// One control cycle: time advances, inputs are evaluated.
  void tick(Duration dt = 20ms) {
    t += dt;
    m.update(t, in);
    drain();
  }
  bool op(EventKind k, std::size_t index = 0) {
    Event e;
    e.kind = k;
    e.index = index;
    const bool r = m.handle(t, e);
    drain();
    return r;
  }
  bool ack(std::uint16_t id) {
    Event e;
    e.kind = EventKind::kAcknowledge;
    e.alert_id = id;
    const bool r = m.handle(t, e);
    drain();
    return r;
  }
  void ack_all() {
    const auto open = m.open_alerts();
    for (std::uint16_t id : open) EXPECT_TRUE(ack(id));
  }
  /// Completes the current work.
  bool done(EventKind k, std::size_t index = 0, std::string detail = {},
            std::vector<Solution> solutions = {}) {
    Event e;
    e.kind = k;
    e.work_id = m.current_work_id();
    e.index = index;
    e.detail = std::move(detail);
    e.solutions = std::move(solutions);
    const bool r = m.handle(t, e);
    drain();
    return r;
  }
  static std::vector<Solution> three_solutions() {
    return {{"s07", 0.12, "best"}, {"s03", 0.18, "second"}, {"s11", 0.31, "third"}};
  }
  const Action* last(ActionKind k) const {
    for (auto it = actions.rbegin(); it != actions.rend(); ++it)
      if (it->kind == k) return &*it;
    return nullptr;
  }
  const Action* recent_of(ActionKind k) const {
    for (const Action& a : recent)
      if (a.kind == k) return &a;
    return nullptr;
  }
  const LogRecord& last_log() const { return log.back(); }
  /// A latched fault (`flag` set for one cycle): SafeStop with the grapple as it is and no
  /// release started; then the flag clears, the alerts are acknowledged and the operator resets.
  /// Returns whether the reset was accepted.
  bool safe_stop_then_reset(bool FaultFlags::*flag) {
    in.flags.*flag = true;
    tick();
    EXPECT_EQ(m.state(), State::kSafeStop);
    EXPECT_FALSE(std::any_of(recent.begin(), recent.end(), [](const Action& a) {
      return a.kind == ActionKind::kStartWork && a.work == WorkKind::kPlace;
    })) << "no work that would release the stone";
    in.flags.*flag = false;
    tick();
    ack_all();
    return op(EventKind::kReset);
  }
  /// Drives Idle -> ... -> Select (after a survey of n stones and digitizing them).
  void to_select(std::size_t stones = 2) {
    op(EventKind::kStart);
    done(EventKind::kSurveyDone, stones);
    for (std::size_t left = stones; left-- > 0;) done(EventKind::kDigitizeDone, left);
  }
  void to(State target) {
    to_select();
    if (target == State::kSelect) return;
    done(EventKind::kPlanReady, 0, {}, three_solutions());
    if (target == State::kGrasp) return;
    done(EventKind::kGraspDone);
    in.grapple_holding = true;
    tick();
    if (target == State::kLift) return;
    done(EventKind::kLiftDone);
    if (target == State::kPlace) return;
    ADD_FAILURE() << "unsupported target";
  }
};

}  // namespace drystone::fsm::testing
