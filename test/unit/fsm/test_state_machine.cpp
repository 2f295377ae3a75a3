// Narrated scenarios for every row and guard of fsm/transition_table.hpp, on a fake clock.
#include <gtest/gtest.h>

#include <algorithm>

#include "drystone/fsm/state_machine.hpp"
#include "fsm_harness.hpp"

using namespace drystone::fsm;
using drystone::fsm::testing::Harness;
using namespace std::chrono_literals;

namespace {
std::size_t count(const std::vector<Action>& v, ActionKind k) {
  return static_cast<std::size_t>(
      std::count_if(v.begin(), v.end(), [&](const Action& a) { return a.kind == k; }));
}
bool any_grapple_release(const std::vector<Action>& v) {
  // The machine has no "open grapple" action at all outside Place's own work: a fault can only
  // stop the arm; check no work that would release is started.
  return std::any_of(v.begin(), v.end(), [](const Action& a) {
    return a.kind == ActionKind::kStartWork && a.work == WorkKind::kPlace;
  });
}
}  // namespace

TEST(StateMachine, StartsIdleAndStartEntersSurvey) {
  Harness h;
  EXPECT_EQ(h.m.state(), State::kIdle);
  EXPECT_TRUE(h.op(EventKind::kStart));  // operator: start
  EXPECT_EQ(h.m.state(), State::kSurvey);
  ASSERT_NE(h.recent_of(ActionKind::kStartWork), nullptr);
  EXPECT_EQ(h.recent_of(ActionKind::kStartWork)->work, WorkKind::kSurvey);
  EXPECT_EQ(h.last_log().kind, RecordKind::kTransition);
  EXPECT_EQ(h.last_log().from, State::kIdle);
  EXPECT_EQ(h.last_log().to, State::kSurvey);
  EXPECT_EQ(h.last_log().reason, "operator start");
}

TEST(StateMachine, AutonomousBuildCycleGoesRoundSelectGraspLiftPlaceRelocalize) {
  Harness h;
  h.op(EventKind::kStart);
  h.done(EventKind::kSurveyDone, 2);  // two stones detected
  EXPECT_EQ(h.m.state(), State::kDigitize);
  h.done(EventKind::kDigitizeDone, 1);  // one more to digitize: Digitize again, new work
  EXPECT_EQ(h.m.state(), State::kDigitize);
  EXPECT_EQ(h.last_log().guard, "more_to_digitize");
  const auto digitize_work = h.m.current_work_id();
  h.done(EventKind::kDigitizeDone, 0);  // all digitized -> Build/Select
  EXPECT_EQ(h.m.state(), State::kSelect);
  EXPECT_EQ(h.last_log().guard, "all_digitized");
  EXPECT_NE(h.m.current_work_id(), digitize_work);
  EXPECT_EQ(h.recent_of(ActionKind::kStartWork)->work, WorkKind::kPlan);

  for (int round = 0; round < 2; ++round) {
    h.done(EventKind::kPlanReady, 0, {}, Harness::three_solutions());
    EXPECT_EQ(h.m.state(), State::kGrasp);
    EXPECT_EQ(h.recent_of(ActionKind::kStartWork)->stone_id, "s07");  // the best one
    h.done(EventKind::kGraspDone);
    EXPECT_EQ(h.m.state(), State::kLift);
    h.in.grapple_holding = true;
    h.tick();
    h.done(EventKind::kLiftDone);
    EXPECT_EQ(h.m.state(), State::kPlace);
    h.done(EventKind::kPlaceDone);
    h.in.grapple_holding = false;
    EXPECT_EQ(h.m.state(), State::kRelocalize);
    h.done(EventKind::kRelocalizeDone);
    EXPECT_EQ(h.m.state(), State::kSelect);
  }
  EXPECT_EQ(h.m.stones_placed(), 2U);
  // No work was ever cancelled in a clean run.
  EXPECT_EQ(count(h.actions, ActionKind::kCancelWork), 0U);
}

TEST(StateMachine, NoStonesFoundEndsInDoneWithTheReason) {
  Harness h;
  h.op(EventKind::kStart);
  h.done(EventKind::kSurveyDone, 0);
  EXPECT_EQ(h.m.state(), State::kDone);
  EXPECT_EQ(h.m.done_reason(), "no stones found on the site");
  ASSERT_NE(h.recent_of(ActionKind::kFinish), nullptr);
  EXPECT_EQ(h.recent_of(ActionKind::kFinish)->text, "no stones found on the site");
}

TEST(StateMachine, NoSolutionEndsInDoneWithThePlannersReason) {
  Harness h;
  h.to(State::kSelect);
  h.done(EventKind::kNoSolution, 0, "all_unstable: 12 candidates slid in ODE");
  EXPECT_EQ(h.m.state(), State::kDone);
  EXPECT_EQ(h.m.done_reason(), "nothing fits: all_unstable: 12 candidates slid in ODE");
  EXPECT_NE(h.recent_of(ActionKind::kStopArm), nullptr);
}

TEST(StateMachine, InventoryUsedEndsInDone) {
  Harness h;
  h.to(State::kSelect);
  h.done(EventKind::kInventoryEmpty);
  EXPECT_EQ(h.m.state(), State::kDone);
  EXPECT_EQ(h.m.done_reason(), "inventory used");
}

TEST(StateMachine, StaleCompletionOfCancelledWorkIsDropped) {
  Harness h;
  h.to(State::kSelect);
  Event late;
  late.kind = EventKind::kPlanReady;
  late.work_id = h.m.current_work_id() + 7;  // not the current work
  late.solutions = Harness::three_solutions();
  EXPECT_FALSE(h.m.handle(h.t, late));
  h.drain();
  EXPECT_EQ(h.m.state(), State::kSelect);
  EXPECT_EQ(h.last_log().kind, RecordKind::kStale);
}

TEST(StateMachine, FlipNeededRaisesAlertAndWaitsForOperatorThenRelocalizesAndContinues) {
  Harness h;
  h.to(State::kGrasp);
  h.done(EventKind::kFlipRequired, 0, "face 3 down");  // grasp planner: not graspable as it lies
  EXPECT_EQ(h.m.state(), State::kAwaitFlip);
  const Action* alert = h.recent_of(ActionKind::kRaiseAlert);
  ASSERT_NE(alert, nullptr);
  EXPECT_EQ(alert->code, AlertCode::kFlipRequired);
  EXPECT_NE(alert->text.find("s07"), std::string::npos);
  EXPECT_NE(alert->text.find("face 3 down"), std::string::npos);
  EXPECT_EQ(h.m.open_alerts().size(), 1U);
  EXPECT_EQ(h.recent_of(ActionKind::kCancelWork), nullptr);  // grasp work already complete

  h.tick(10s);  // the machine waits as long as it takes; nothing happens on its own
  EXPECT_EQ(h.m.state(), State::kAwaitFlip);

  h.op(EventKind::kFlipped);  // operator: "flipped" (answers the alert)
  EXPECT_EQ(h.m.state(), State::kRelocalizeFlipped);
  EXPECT_TRUE(h.m.open_alerts().empty());
  EXPECT_EQ(h.recent_of(ActionKind::kStartWork)->work, WorkKind::kRelocalizeFlipped);
  EXPECT_EQ(h.recent_of(ActionKind::kStartWork)->stone_id, "s07");

  h.done(EventKind::kStoneFound);  // multi-start ICP found it
  EXPECT_EQ(h.m.state(), State::kGrasp);
  EXPECT_EQ(h.recent_of(ActionKind::kStartWork)->work, WorkKind::kGrasp);
  h.done(EventKind::kGraspDone);
  EXPECT_EQ(h.m.state(), State::kLift);
}

TEST(StateMachine, SkipStoneAnswersTheFlipAlertAndReplansWithoutThatStone) {
  Harness h;
  h.to(State::kGrasp);
  h.done(EventKind::kFlipRequired, 0, "face 1 down");
  h.op(EventKind::kSkip);  // operator: "skip stone"
  EXPECT_EQ(h.m.state(), State::kSelect);
  EXPECT_TRUE(h.m.open_alerts().empty());
  const Action* ex = h.last(ActionKind::kExcludeStone);
  ASSERT_NE(ex, nullptr);
  EXPECT_EQ(ex->stone_id, "s07");
  EXPECT_EQ(h.recent_of(ActionKind::kStartWork)->work, WorkKind::kPlan);
}

TEST(StateMachine, SkipWhileTheGrappleHoldsTheStoneSetsItAsideThenReplansWithoutIt) {
  Harness h;
  h.to(State::kPlace);
  const auto place_work = h.m.current_work_id();
  EXPECT_TRUE(h.op(EventKind::kSkip));  // operator: skip the held stone
  EXPECT_EQ(h.m.state(), State::kSetAside);
  EXPECT_EQ(h.last_log().guard, "holding");
  // Left out of the planning at once, set down by the SetAside work, the Place work cancelled.
  ASSERT_NE(h.recent_of(ActionKind::kExcludeStone), nullptr);
  EXPECT_EQ(h.recent_of(ActionKind::kExcludeStone)->stone_id, "s07");
  ASSERT_NE(h.recent_of(ActionKind::kStartWork), nullptr);
  EXPECT_EQ(h.recent_of(ActionKind::kStartWork)->work, WorkKind::kSetAside);
  EXPECT_EQ(h.recent_of(ActionKind::kStartWork)->stone_id, "s07");
  ASSERT_NE(h.recent_of(ActionKind::kCancelWork), nullptr);
  EXPECT_EQ(h.recent_of(ActionKind::kCancelWork)->work_id, place_work);
  EXPECT_TRUE(h.m.setting_aside());
  // A second skip while it is being set down changes nothing.
  EXPECT_TRUE(h.op(EventKind::kSkip));
  EXPECT_EQ(h.m.state(), State::kSetAside);
  EXPECT_EQ(h.last_log().kind, RecordKind::kInternal);
  // Set down where it was picked up, the jaws clear: the next stone is planned.
  h.in.grapple_holding = false;
  h.tick();
  h.done(EventKind::kSetAsideDone);
  EXPECT_EQ(h.m.state(), State::kSelect);
  EXPECT_EQ(h.recent_of(ActionKind::kStartWork)->work, WorkKind::kPlan);
  EXPECT_FALSE(h.m.setting_aside());
  EXPECT_EQ(h.m.stones_placed(), 0U);
}

TEST(StateMachine, NoOtherPlacementForTheHeldStoneSetsItAsideAndAResetGoesBackToSettingItAside) {
  Harness h;
  h.to(State::kPlace);
  // The place met an obstacle and the re-plan for the held stone found nothing.
  h.done(EventKind::kNoSolution, 0, "no other placement for the held s07: all_unstable");
  EXPECT_EQ(h.m.state(), State::kSetAside);
  EXPECT_EQ(h.last_log().reason,
            "no other placement for the held stone: set it aside: no other placement for the held "
            "s07: all_unstable");
  EXPECT_EQ(h.recent_of(ActionKind::kExcludeStone)->stone_id, "s07");
  // Its carry meets something: safe stop, the grip kept; the reset resumes the set-aside, not
  // the place (which would meet the same obstacle again).
  EXPECT_TRUE(h.safe_stop_then_reset(&FaultFlags::tracking_error));
  EXPECT_EQ(h.last_log().guard, "reset_ok_setting_aside");
  EXPECT_EQ(h.m.state(), State::kSetAside);
  EXPECT_EQ(h.recent_of(ActionKind::kStartWork)->work, WorkKind::kSetAside);
  h.in.grapple_holding = false;
  h.tick();
  h.done(EventKind::kSetAsideDone);
  EXPECT_EQ(h.m.state(), State::kSelect);
}

TEST(StateMachine, InSelectNoSolutionStillEndsTheRun) {
  // Only in Place does "no solution" mean the held stone: in Select it ends the build.
  Harness h;
  h.to(State::kSelect);
  h.done(EventKind::kNoSolution, 0, "no_candidate");
  EXPECT_EQ(h.m.state(), State::kDone);
}

TEST(StateMachine, SkipIsRefusedWhileDigitizeHoldsAStone) {
  Harness h;
  h.op(EventKind::kStart);
  h.done(EventKind::kSurveyDone, 1);
  ASSERT_EQ(h.m.state(), State::kDigitize);
  h.in.grapple_holding = true;
  h.tick();
  EXPECT_FALSE(h.op(EventKind::kSkip));
  EXPECT_EQ(h.m.state(), State::kDigitize);
  EXPECT_EQ(h.last_log().kind, RecordKind::kRefused);
  EXPECT_EQ(h.last_log().reason, "skip refused: the grapple holds the stone");
}

TEST(StateMachine, SkipDuringGraspCancelsTheGraspAndReplans) {
  Harness h;
  h.to(State::kGrasp);
  const auto grasp_work = h.m.current_work_id();
  EXPECT_TRUE(h.op(EventKind::kSkip));
  EXPECT_EQ(h.m.state(), State::kSelect);
  const Action* cancel = h.recent_of(ActionKind::kCancelWork);
  ASSERT_NE(cancel, nullptr);
  EXPECT_EQ(cancel->work_id, grasp_work);
  // The new state's work was started before the old one's was cancelled.
  const auto start_pos = std::find_if(h.recent.begin(), h.recent.end(), [](const Action& a) {
    return a.kind == ActionKind::kStartWork;
  });
  const auto cancel_pos = std::find_if(h.recent.begin(), h.recent.end(), [](const Action& a) {
    return a.kind == ActionKind::kCancelWork;
  });
  EXPECT_LT(start_pos, cancel_pos);
}

TEST(StateMachine, HeartbeatLostDuringLiftSafeStopsAtOnceGrappleKeepsGripResetOnlyByOperator) {
  Harness h;
  h.to(State::kLift);
  const auto lift_work = h.m.current_work_id();
  h.in.flags.communication_lost = true;  // runtime: machine heartbeat older than the deadman
  h.tick();
  EXPECT_EQ(h.m.state(), State::kSafeStop);
  EXPECT_NE(h.recent_of(ActionKind::kStopArm), nullptr);
  ASSERT_NE(h.recent_of(ActionKind::kCancelWork), nullptr);
  EXPECT_EQ(h.recent_of(ActionKind::kCancelWork)->work_id, lift_work);
  EXPECT_FALSE(any_grapple_release(h.recent));
  const Action* alert = h.recent_of(ActionKind::kRaiseAlert);
  ASSERT_NE(alert, nullptr);
  EXPECT_EQ(alert->severity, Severity::kSafeStop);
  EXPECT_EQ(h.m.stop_reason(), "failsafe: safe stop: communication_lost");

  h.in.flags.communication_lost = false;  // link back: still latched
  h.tick(1s);
  EXPECT_EQ(h.m.state(), State::kSafeStop);
  EXPECT_FALSE(h.op(EventKind::kResume));  // not a way out
  EXPECT_FALSE(h.op(EventKind::kReset));   // alert not acknowledged yet
  EXPECT_NE(h.last_log().reason.find("unacknowledged alerts"), std::string::npos);
  h.ack_all();
  EXPECT_TRUE(h.op(EventKind::kReset));  // operator reset, still holding the selected stone
  EXPECT_EQ(h.last_log().guard, "reset_ok_holding_stone");
  EXPECT_EQ(h.m.state(), State::kLift);
  EXPECT_EQ(h.recent_of(ActionKind::kStartWork)->work, WorkKind::kLift);
}

TEST(StateMachine, ResetIsRefusedWhileTheFaultPersists) {
  Harness h;
  h.to(State::kLift);
  h.in.flags.tracking_error = true;
  h.tick();
  EXPECT_EQ(h.m.state(), State::kSafeStop);
  h.ack_all();
  EXPECT_FALSE(h.op(EventKind::kReset));
  EXPECT_EQ(h.last_log().reason, "reset refused: tracking_error still set");
}

TEST(StateMachine, StoneSlipsDuringTransportSafeStopThenRescanAndReplan) {
  Harness h;
  h.to(State::kPlace);
  h.in.flags.stone_slipped = true;  // runtime: grapple lost the stone while carrying it
  h.in.grapple_holding = false;
  h.tick();
  EXPECT_EQ(h.m.state(), State::kSafeStop);
  h.tick();
  h.in.flags.stone_slipped = false;
  h.tick();
  h.ack_all();
  EXPECT_TRUE(h.op(EventKind::kReset));
  EXPECT_EQ(h.last_log().guard, "reset_ok_in_build");
  EXPECT_EQ(h.m.state(), State::kRelocalize);  // rescan the scene first
  h.done(EventKind::kRelocalizeDone);
  EXPECT_EQ(h.m.state(), State::kSelect);  // then re-plan
  EXPECT_EQ(h.recent_of(ActionKind::kStartWork)->work, WorkKind::kPlan);
  EXPECT_EQ(h.m.stones_placed(), 0U);
}

TEST(StateMachine, ResetWhileDigitizeHoldsAStoneCarriesOnWithTheDigitize) {
  Harness h;
  h.op(EventKind::kStart);
  h.done(EventKind::kSurveyDone, 1);  // Digitize: the stone is held for its spin-scan
  ASSERT_EQ(h.m.state(), State::kDigitize);
  h.in.grapple_holding = true;
  // No manual set-down: the reset goes back to Digitize, whose work (the runtime's) finishes the
  // held stone's scan and puts it back before the next stone.
  EXPECT_TRUE(h.safe_stop_then_reset(&FaultFlags::communication_lost));
  EXPECT_EQ(h.last_log().guard, "reset_ok_digitize_holding");
  EXPECT_EQ(h.m.state(), State::kDigitize);
  ASSERT_NE(h.recent_of(ActionKind::kStartWork), nullptr);
  EXPECT_EQ(h.recent_of(ActionKind::kStartWork)->work, WorkKind::kDigitize);
  h.in.grapple_holding = false;  // put back
  h.done(EventKind::kDigitizeDone, 0);
  EXPECT_EQ(h.m.state(), State::kSelect);
}

TEST(StateMachine, ResetBeforeTheBuildWithEmptyJawsWaitsForStartAgain) {
  Harness h;
  h.op(EventKind::kStart);
  ASSERT_EQ(h.m.state(), State::kSurvey);
  h.in.flags.communication_lost = true;
  h.tick();
  h.in.flags.communication_lost = false;
  h.tick();
  h.ack_all();
  EXPECT_TRUE(h.op(EventKind::kReset));
  EXPECT_EQ(h.last_log().guard, "reset_ok_before_build");
  EXPECT_EQ(h.m.state(), State::kIdle);
  h.op(EventKind::kStart);
  EXPECT_EQ(h.m.state(), State::kSurvey);
}

TEST(StateMachine, HoldingAStoneThatIsNotSelectedBlocksTheReset) {
  Harness h;
  h.to(State::kSelect);  // the build has started, nothing is selected yet
  h.in.grapple_holding = true;
  h.in.flags.communication_lost = true;
  h.tick();
  h.in.flags.communication_lost = false;
  h.tick();
  h.ack_all();
  EXPECT_FALSE(h.op(EventKind::kReset));
  EXPECT_NE(h.last_log().reason.find("set it down manually"), std::string::npos);
  h.in.grapple_holding = false;  // operator set it down
  h.tick();
  EXPECT_TRUE(h.op(EventKind::kReset));
  EXPECT_EQ(h.last_log().guard, "reset_ok_in_build");
  EXPECT_EQ(h.m.state(), State::kRelocalize);
}

TEST(StateMachine, EStopIsLatchedUntilReleasedAndResetThenStillSafeStopped) {
  Harness h;
  h.to(State::kSelect);
  h.in.flags.estop_active = true;
  h.tick();
  EXPECT_EQ(h.m.state(), State::kEStop);
  EXPECT_EQ(h.recent_of(ActionKind::kRaiseAlert)->severity, Severity::kEStop);
  EXPECT_NE(h.recent_of(ActionKind::kCancelWork), nullptr);  // planning cancelled

  h.in.flags.communication_lost = true;  // a further fault while E-stopped: internal
  h.tick();
  EXPECT_EQ(h.m.state(), State::kEStop);
  EXPECT_EQ(h.last_log().kind, RecordKind::kInternal);
  EXPECT_EQ(h.last_log().reason, "E-stop still active: estop_active");

  h.ack_all();
  EXPECT_FALSE(h.op(EventKind::kReset));  // E-stop still pressed
  EXPECT_EQ(h.m.state(), State::kEStop);
  h.in.flags.estop_active = false;  // released
  h.tick(5s);
  EXPECT_EQ(h.m.state(), State::kEStop);  // latched: releasing alone does nothing
  EXPECT_TRUE(h.op(EventKind::kReset));
  EXPECT_EQ(h.m.state(), State::kSafeStop);  // second stage
  h.tick();  // communication_lost is still set: one internal record in SafeStop
  EXPECT_EQ(h.last_log().kind, RecordKind::kInternal);
  EXPECT_EQ(h.last_log().reason, "further fault while stopped: communication_lost");
  h.tick();
  EXPECT_EQ(h.last_log().kind, RecordKind::kInternal);  // not repeated every cycle
  h.ack_all();
  EXPECT_FALSE(h.op(EventKind::kReset));
  h.in.flags.communication_lost = false;
  h.tick();
  EXPECT_TRUE(h.op(EventKind::kReset));
  EXPECT_EQ(h.m.state(), State::kRelocalize);
}

TEST(StateMachine, PauseAndResumeReturnToTheSameStateAndRestartItsWork) {
  Harness h;
  h.to(State::kLift);
  const auto lift_work = h.m.current_work_id();
  h.op(EventKind::kPause);
  EXPECT_EQ(h.m.state(), State::kPaused);
  EXPECT_NE(h.recent_of(ActionKind::kStopArm), nullptr);
  EXPECT_EQ(h.recent_of(ActionKind::kCancelWork)->work_id, lift_work);
  EXPECT_EQ(h.recent_of(ActionKind::kRaiseAlert), nullptr);  // operator pause: no alert
  h.op(EventKind::kResume);
  EXPECT_EQ(h.m.state(), State::kLift);
  EXPECT_EQ(h.last_log().guard, "pause_cleared");
  EXPECT_NE(h.m.current_work_id(), lift_work);
  Event stale;
  stale.kind = EventKind::kLiftDone;
  stale.work_id = lift_work;
  EXPECT_FALSE(h.m.handle(h.t, stale));  // the cancelled lift's late completion
}

TEST(StateMachine, PauseLevelFaultIsDebouncedAndBlocksResumeUntilClear) {
  Harness h;
  h.to(State::kSelect);
  h.in.flags.localisation_invalid = true;
  h.tick(20ms);
  h.tick(400ms);  // 420 ms < 500 ms debounce
  EXPECT_EQ(h.m.state(), State::kSelect);
  h.tick(100ms);  // 520 ms
  EXPECT_EQ(h.m.state(), State::kPaused);
  EXPECT_EQ(h.recent_of(ActionKind::kRaiseAlert)->code, AlertCode::kFaultPause);
  EXPECT_FALSE(h.op(EventKind::kResume));
  EXPECT_EQ(h.last_log().reason, "resume refused: a pause-level failsafe is still active");
  h.in.flags.localisation_invalid = false;
  h.tick();
  EXPECT_TRUE(h.op(EventKind::kResume));
  EXPECT_EQ(h.m.state(), State::kSelect);
}

TEST(StateMachine, PauseLevelFaultInIdleIsRefusedOnceNotEveryCycle) {
  Harness h;
  h.in.flags.lidar_unavailable = true;
  for (int i = 0; i < 200; ++i) h.tick();  // 4 s
  const auto refused = std::count_if(h.log.begin(), h.log.end(), [](const LogRecord& r) {
    return r.kind == RecordKind::kRefused;
  });
  EXPECT_EQ(refused, 1);
  EXPECT_EQ(h.m.state(), State::kIdle);
}

TEST(StateMachine, WarnLevelRuleOnlyRaisesAnAlert) {
  Harness h;
  h.to(State::kSelect);
  h.in.flags.task_over_budget = true;
  h.tick();
  EXPECT_EQ(h.m.state(), State::kSelect);
  ASSERT_NE(h.recent_of(ActionKind::kRaiseAlert), nullptr);
  EXPECT_EQ(h.recent_of(ActionKind::kRaiseAlert)->severity, Severity::kWarn);
  h.tick();
  EXPECT_EQ(h.recent_of(ActionKind::kRaiseAlert), nullptr);  // once, not every cycle
}

TEST(StateMachine, WorkFailureSafeStops) {
  Harness h;
  h.to(State::kSelect);
  h.done(EventKind::kWorkFailed, 0, "planner threw: bad mesh");
  EXPECT_EQ(h.m.state(), State::kSafeStop);
  EXPECT_EQ(h.m.stop_reason(), "work failed: planner threw: bad mesh");
}

TEST(StateMachine, AbortEndsTheRunFromIdleOperationalAndPaused) {
  for (int from = 0; from < 3; ++from) {
    Harness h;
    if (from >= 1) h.to(State::kSelect);
    if (from == 2) h.op(EventKind::kPause);
    EXPECT_TRUE(h.op(EventKind::kAbort));
    EXPECT_EQ(h.m.state(), State::kDone);
    EXPECT_EQ(h.m.done_reason(), "operator abort");
  }
}

TEST(StateMachine, DoneIgnoresSafeStopFaultsButEStopStillLatches) {
  Harness h;
  h.to(State::kSelect);
  h.done(EventKind::kInventoryEmpty);
  h.in.flags.communication_lost = true;
  h.tick();
  EXPECT_EQ(h.m.state(), State::kDone);
  EXPECT_EQ(h.last_log().kind, RecordKind::kInternal);
  h.in.flags.estop_active = true;
  h.tick();
  EXPECT_EQ(h.m.state(), State::kEStop);
}

TEST(StateMachine, PlanReadyWithoutSolutionsIsRefusedAtEntryAndSafeStops) {
  Harness h;
  h.to(State::kSelect);
  h.done(EventKind::kPlanReady, 0, {}, {});  // a runtime bug: no solutions
  EXPECT_EQ(h.m.state(), State::kSafeStop);
  const auto refused = std::find_if(h.log.begin(), h.log.end(), [](const LogRecord& r) {
    return r.kind == RecordKind::kRefused;
  });
  ASSERT_NE(refused, h.log.end());
  EXPECT_EQ(refused->from, State::kSelect);  // the old state was still active when refused
  EXPECT_NE(refused->reason.find("entry of Grasp refused: no solution selected"),
            std::string::npos);
}

TEST(StateMachine, AcknowledgingAnUnknownAlertIsRefused) {
  Harness h;
  EXPECT_FALSE(h.ack(42));
  EXPECT_EQ(h.last_log().reason, "no open alert 42");
}

TEST(StateMachine, UnhandledEventIsRefusedWithTheStateNamed) {
  Harness h;
  EXPECT_FALSE(h.op(EventKind::kFlipped));
  EXPECT_EQ(h.last_log().reason, "no transition for flipped in Idle");
}

// ---- supervised step-through ----

TEST(StateMachineSupervised, EveryGatedTransitionWaitsForStep) {
  Harness h(Mode::kSupervised);
  h.op(EventKind::kStart);  // operator commands are not gated
  EXPECT_EQ(h.m.state(), State::kSurvey);
  h.done(EventKind::kSurveyDone, 1);
  EXPECT_EQ(h.m.state(), State::kSurvey);  // waiting
  ASSERT_TRUE(h.m.pending().has_value());
  EXPECT_EQ(h.recent_of(ActionKind::kAwaitOperator)->text,
            "Survey -> Digitize: site scanned, stones detected");
  EXPECT_EQ(h.last_log().kind, RecordKind::kPending);
  h.op(EventKind::kStep);
  EXPECT_EQ(h.m.state(), State::kDigitize);
  EXPECT_FALSE(h.m.pending().has_value());
  EXPECT_FALSE(h.op(EventKind::kStep));  // nothing pending
  EXPECT_EQ(h.last_log().reason, "step refused: nothing pending");
}

TEST(StateMachineSupervised, SettingTheHeldStoneAsideWaitsForStepAndSoDoesTheReplanAfter) {
  Harness h(Mode::kSupervised);
  h.op(EventKind::kStart);
  h.done(EventKind::kSurveyDone, 1);
  h.op(EventKind::kStep);
  h.done(EventKind::kDigitizeDone, 0);
  h.op(EventKind::kStep);
  h.done(EventKind::kPlanReady, 0, {}, Harness::three_solutions());
  h.op(EventKind::kStep);
  h.done(EventKind::kGraspDone);
  h.op(EventKind::kStep);
  h.in.grapple_holding = true;
  h.tick();
  h.done(EventKind::kLiftDone);
  h.op(EventKind::kStep);
  ASSERT_EQ(h.m.state(), State::kPlace);
  h.done(EventKind::kNoSolution, 0, "no other placement for the held s07");
  EXPECT_EQ(h.m.state(), State::kPlace);  // shown, waiting
  EXPECT_EQ(h.recent_of(ActionKind::kAwaitOperator)->text,
            "Place -> SetAside: no other placement for the held stone: set it aside (no other "
            "placement for the held s07)");
  h.op(EventKind::kStep);
  EXPECT_EQ(h.m.state(), State::kSetAside);
  h.in.grapple_holding = false;
  h.tick();
  h.done(EventKind::kSetAsideDone);
  EXPECT_EQ(h.m.state(), State::kSetAside);
  h.op(EventKind::kStep);
  EXPECT_EQ(h.m.state(), State::kSelect);
}

TEST(StateMachineSupervised, OperatorPicksTheSecondBestSolution) {
  Harness h(Mode::kSupervised);
  h.op(EventKind::kStart);
  h.done(EventKind::kSurveyDone, 1);
  h.op(EventKind::kStep);
  h.done(EventKind::kDigitizeDone, 0);
  h.op(EventKind::kStep);
  ASSERT_EQ(h.m.state(), State::kSelect);

  h.done(EventKind::kPlanReady, 0, {}, Harness::three_solutions());
  EXPECT_EQ(h.m.state(), State::kSelect);
  const std::string shown = h.recent_of(ActionKind::kAwaitOperator)->text;
  EXPECT_NE(shown.find("* [0] s07 score 0.12"), std::string::npos) << shown;
  EXPECT_NE(shown.find("  [1] s03 score 0.18"), std::string::npos) << shown;

  EXPECT_FALSE(h.op(EventKind::kPick, 5));  // out of range
  EXPECT_EQ(h.last_log().reason, "pick 5 refused: 3 solutions");
  EXPECT_TRUE(h.op(EventKind::kPick, 1));  // operator: pick 1
  EXPECT_EQ(h.last_log().kind, RecordKind::kInternal);
  const std::string reshown = h.recent_of(ActionKind::kAwaitOperator)->text;
  EXPECT_NE(reshown.find("* [1] s03"), std::string::npos) << reshown;
  EXPECT_EQ(h.m.state(), State::kSelect);

  h.op(EventKind::kStep);
  EXPECT_EQ(h.m.state(), State::kGrasp);
  const Action* start = h.recent_of(ActionKind::kStartWork);
  ASSERT_NE(start, nullptr);
  EXPECT_EQ(start->stone_id, "s03");
  EXPECT_EQ(start->index, 1U);
}

TEST(StateMachineSupervised, PauseWhilePendingDropsThePendingStepAndResumeRedoesTheWork) {
  Harness h(Mode::kSupervised);
  h.op(EventKind::kStart);
  h.done(EventKind::kSurveyDone, 1);
  ASSERT_TRUE(h.m.pending().has_value());
  h.op(EventKind::kPause);
  EXPECT_EQ(h.m.state(), State::kPaused);
  EXPECT_FALSE(h.m.pending().has_value());
  h.op(EventKind::kResume);
  EXPECT_EQ(h.m.state(), State::kSurvey);
  EXPECT_EQ(h.recent_of(ActionKind::kStartWork)->work, WorkKind::kSurvey);
}

TEST(StateMachineSupervised, SkipWhilePendingInSelectExcludesTheShownStone) {
  Harness h(Mode::kSupervised);
  h.to_select(0);  // survey found none: Done is pending instead
  EXPECT_EQ(h.m.state(), State::kSurvey);
  h.op(EventKind::kStep);
  EXPECT_EQ(h.m.state(), State::kDone);

  Harness s(Mode::kSupervised);
  s.m.set_mode(Mode::kAutonomous);
  s.to(State::kSelect);
  s.m.set_mode(Mode::kSupervised);
  s.done(EventKind::kPlanReady, 0, {}, Harness::three_solutions());
  s.op(EventKind::kSkip);
  EXPECT_EQ(s.m.state(), State::kSelect);
  EXPECT_EQ(s.last(ActionKind::kExcludeStone)->stone_id, "s07");
  EXPECT_FALSE(s.m.pending().has_value());
}

TEST(StateMachineSupervised, FaultsNeverWaitForTheOperator) {
  Harness h(Mode::kSupervised);
  h.op(EventKind::kStart);
  h.done(EventKind::kSurveyDone, 1);
  ASSERT_TRUE(h.m.pending().has_value());
  h.in.flags.communication_lost = true;
  h.tick();
  EXPECT_EQ(h.m.state(), State::kSafeStop);
  EXPECT_FALSE(h.m.pending().has_value());
}

TEST(StateMachineSupervised, AbortWhilePendingEndsTheRun) {
  Harness h(Mode::kSupervised);
  h.op(EventKind::kStart);
  h.done(EventKind::kSurveyDone, 1);
  h.op(EventKind::kAbort);
  EXPECT_EQ(h.m.state(), State::kDone);
}

// ---- the arbitration layer ----

TEST(Arbiter, HighestActionWinsAndNamesItsCauses) {
  Arbiter a;
  FaultFlags f;
  f.localisation_invalid = true;
  f.tracking_error = true;
  f.stone_slipped = true;
  FailsafeDecision d = a.update(Time{0}, f);
  EXPECT_EQ(d.action, FailsafeAction::kSafeStop);
  EXPECT_EQ(d.causes, "tracking_error,stone_slipped");
  f.estop_active = true;
  d = a.update(Time{1}, f);
  EXPECT_EQ(d.action, FailsafeAction::kEStop);
  EXPECT_EQ(d.causes, "estop_active");
}

TEST(Arbiter, LatchedRulesNeedAResetWithTheFlagClear) {
  Arbiter a;
  FaultFlags f;
  f.communication_lost = true;
  a.update(Time{0}, f);
  EXPECT_FALSE(a.can_reset(f));
  EXPECT_FALSE(a.reset(f));
  f.communication_lost = false;
  EXPECT_EQ(a.update(Time{1}, f).action, FailsafeAction::kSafeStop);  // latched
  EXPECT_TRUE(a.reset(f));
  EXPECT_EQ(a.update(Time{2}, f).action, FailsafeAction::kNone);
}

TEST(Arbiter, UnlatchedRulesFollowTheirFlagAfterTheDebounce) {
  Arbiter a;
  FaultFlags f;
  f.lidar_unavailable = true;
  EXPECT_EQ(a.update(Time{0}, f).action, FailsafeAction::kNone);
  EXPECT_EQ(a.update(Time{1999ms}, f).action, FailsafeAction::kNone);
  const FailsafeDecision d = a.update(Time{2s}, f);
  EXPECT_EQ(d.action, FailsafeAction::kPause);
  EXPECT_NE(d.newly_active, 0U);
  f.lidar_unavailable = false;
  EXPECT_EQ(a.update(Time{3s}, f).action, FailsafeAction::kNone);
  f.lidar_unavailable = true;  // debounce restarts
  EXPECT_EQ(a.update(Time{4s}, f).action, FailsafeAction::kNone);
}
