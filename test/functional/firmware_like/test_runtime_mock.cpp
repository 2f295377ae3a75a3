// Narrated scenarios: the runtime's control cycle on the HAL mock, a fake clock stepped 20 ms at a
// time, fake world and grasp/motion services.
#include <gtest/gtest.h>

#include <cmath>
#include <nlohmann/json.hpp>
#include <optional>
#include <set>

#include "drystone/firmware_like/runtime_loop.hpp"
#include "drystone/hal/heap_protocol.hpp"
#include "drystone/model/errors.hpp"
#include "runtime_harness.hpp"

using namespace drystone::firmware_like;
using namespace drystone::firmware_like::testing;
using drystone::fsm::State;
namespace dh = drystone::hal;

TEST(RuntimeMock, AutonomousRunPlacesEveryStoneAndEndsWithInventoryUsed) {
  Rig rig(2);
  rig.command("start");
  ASSERT_TRUE(rig.run_until_state(State::kDone, 300s));
  EXPECT_EQ(rig.runtime->machine().done_reason(), "inventory used");
  EXPECT_EQ(rig.runtime->machine().stones_placed(), 2U);
  EXPECT_EQ(rig.count_log("\"type\":\"placement\""), 2U);
  EXPECT_EQ(rig.count_log("\"type\":\"done\""), 1U);
  // The arm really moved: the survey sweep slewed the cabin by 0.1 rad, then two place motions
  // by 0.3 rad each.
  EXPECT_NEAR(rig.machine.true_position()[0], 0.7, 0.05);
  EXPECT_EQ(rig.world.survey_sweeps, 1);
  EXPECT_EQ(rig.runtime->stats().commands_refused, 0U);
  // Each release was followed by a retreat (planned and run inside Place).
  EXPECT_EQ(rig.world.retreats, 2);
  // Every state of the build cycle appears in the event log as a transition target.
  for (const char* s :
       {"Survey", "Digitize", "Select", "Grasp", "Lift", "Place", "Relocalize", "Done"})
    EXPECT_GE(rig.count_log(std::string("\"to\":\"") + s + "\""), 1U) << s;
}

TEST(RuntimeMock, SelectTakesThePlannersFirstSolutionEvenWhenAnotherScoresBetter) {
  // The planner puts first the solution that passed its acceptance checks; a fragile one may
  // score better (session 12: re-sorted by score, the controller placed a fragile stone that
  // rolled off).
  Rig rig(2);
  rig.world.first_scores_worst = true;
  rig.command("start");
  ASSERT_TRUE(rig.run_until_state(State::kGrasp, 60s));
  const auto& m = rig.runtime->machine();
  ASSERT_EQ(m.solutions().size(), 2U);
  EXPECT_EQ(m.solutions()[0].stone_id, "s1");
  EXPECT_GT(m.solutions()[0].score, m.solutions()[1].score);
  EXPECT_EQ(m.solutions()[*m.selected()].stone_id, "s1");
}

TEST(RuntimeMock, DigitizePicksEachStoneUpSpinsItInFrontOfTheLidarsAndPutsItBack) {
  // Paper 3.2: every surveyed stone is grasped on what the survey saw of it, lifted to the scan
  // station, spun a full turn on the rotator (the runtime reports spin_scanning() meanwhile, so
  // that the LiDAR returns are recorded), reconstructed, set back down, released, retreated from
  // and found again; only then does the build start.
  Rig rig(2);
  rig.world.spin_scan = true;
  rig.command("start");
  ASSERT_TRUE(rig.run_until_state(State::kDigitize));
  // Narrated: the first stone is picked up (the jaws close on it) ...
  ASSERT_TRUE(rig.run_until([&] { return rig.machine.true_opening() < 0.7; }));
  EXPECT_EQ(rig.state(), State::kDigitize);
  // ... spun: the rotator turns a full turn while the runtime says it is spin-scanning ...
  ASSERT_TRUE(rig.run_until([&] { return rig.runtime->spin_scanning(); }));
  const double yaw0 = rig.machine.true_position()[6];
  double farthest = 0.0;  // the turn passes the opposite heading (the mock wraps the angle)
  ASSERT_TRUE(rig.run_until([&] {
    farthest = std::max(farthest, std::abs(dh::wrap_angle(rig.machine.true_position()[6] - yaw0)));
    return !rig.runtime->spin_scanning();
  }));
  EXPECT_GT(farthest, 3.0);
  EXPECT_NEAR(dh::wrap_angle(rig.machine.true_position()[6] - yaw0), 0.0, 0.3);
  // ... still gripped while it is reconstructed, then set down and let go of (retreat).
  EXPECT_LT(rig.machine.true_opening(), 0.7);
  ASSERT_TRUE(rig.run_until([&] { return rig.runtime->retreating(); }));
  EXPECT_GE(rig.machine.true_opening(), 0.98);
  ASSERT_TRUE(rig.run_until_state(State::kSelect, 300s));
  EXPECT_EQ(rig.world.spin_scans, 2);
  {
    std::lock_guard l(rig.world.m);
    const auto& c = rig.world.calls;
    const auto at = [&](const std::string& what) {
      return std::find(c.begin(), c.end(), what) - c.begin();
    };
    EXPECT_LT(at("reconstruct_held s1"), at("locate_digitized s1"));
    EXPECT_LT(at("locate_digitized s1"), at("reconstruct_held s2"));
    EXPECT_LT(at("locate_digitized s2"), static_cast<long>(c.size()));
  }
  EXPECT_EQ(rig.count_log("\"event\":\"digitize\""), 2U);
  // Both digitize pick-ups were let go of on purpose: no slip, no safe stop.
  EXPECT_EQ(rig.count_log("SafeStop"), 0U);
  ASSERT_TRUE(rig.run_until_state(State::kDone, 300s));
  EXPECT_EQ(rig.runtime->machine().stones_placed(), 2U);
}

TEST(RuntimeMock, AStoneWithNoClosedReconstructionIsPutBackAllTheSame) {
  Rig rig(1);
  rig.world.spin_scan = true;
  rig.world.reconstruct_status = drystone::tasks::ServiceStatus::kNotFound;
  rig.command("start");
  ASSERT_TRUE(rig.run_until([&] { return rig.runtime->retreating(); }, 300s));
  EXPECT_GE(rig.machine.true_opening(), 0.98);  // released, not carried on
  ASSERT_TRUE(rig.run_until_state(State::kSelect, 300s));
  EXPECT_EQ(rig.count_log("SafeStop"), 0U);
}

TEST(RuntimeMock, WithoutACollisionFreeSpinTheStoneIsPutBackUnscanned) {
  // The spin cannot be planned at the scan station (e.g. a big stone would hit the arm): the
  // reconstruction is asked for all the same (and finds nothing new), the stone is set back down
  // and the run goes on; no safe stop.
  Rig rig(1);
  rig.world.spin_scan = true;
  rig.world.reconstruct_status = drystone::tasks::ServiceStatus::kNotFound;
  rig.gm.no_spin_scan = true;
  rig.command("start");
  ASSERT_TRUE(rig.run_until([&] { return rig.runtime->retreating(); }, 300s));
  EXPECT_EQ(rig.world.spin_scans, 0);
  EXPECT_EQ(rig.count_log("\"event\":\"no_spin_scan\""), 1U);
  ASSERT_TRUE(rig.run_until_state(State::kSelect, 300s));
  EXPECT_EQ(rig.count_log("SafeStop"), 0U);
  std::lock_guard l(rig.world.m);
  EXPECT_NE(std::find(rig.world.calls.begin(), rig.world.calls.end(), "reconstruct_held s1"),
            rig.world.calls.end());
}

TEST(RuntimeMock, ASafeStopWhileDigitizeHoldsAStoneResetsIntoTheDigitizeAndPutsItBack) {
  // The machine falls silent mid-spin with a tonne in the jaws: safe stop, the grip is kept;
  // after the operator's reset the runtime carries on with that stone (back to the scan station,
  // a new spin, the reconstruction) and puts it back itself: no manual set-down.
  Rig rig(1);
  rig.world.spin_scan = true;
  rig.command("start");
  ASSERT_TRUE(rig.run_until([&] { return rig.runtime->spin_scanning(); }, 300s));
  rig.machine.faults().silent_from = rig.t;
  ASSERT_TRUE(rig.run_until_state(State::kSafeStop, 1s));
  for (int i = 0; i < 25; ++i) rig.cycle();
  rig.machine.faults().silent_from.reset();
  for (int i = 0; i < 10; ++i) rig.cycle();
  EXPECT_TRUE(rig.machine.grapple().grapple_state().holding) << "the grapple kept its grip";
  rig.ack_all();
  rig.command("reset");
  rig.cycle();
  EXPECT_EQ(rig.state(), State::kDigitize);
  EXPECT_EQ(rig.count_log("\"event\":\"digitize_resume\""), 1U);
  EXPECT_EQ(rig.count_log("\"next\":\"spin_scan\""), 1U);
  ASSERT_TRUE(rig.run_until([&] { return rig.runtime->spin_scanning(); }, 300s));
  ASSERT_TRUE(rig.run_until([&] { return rig.runtime->retreating(); }, 300s));
  EXPECT_GE(rig.machine.true_opening(), 0.98);  // set back down and let go of
  ASSERT_TRUE(rig.run_until_state(State::kSelect, 300s));
  EXPECT_EQ(rig.world.spin_scans, 2);  // the interrupted spin and the new one
  // Picked up once only: the reset did not choose a new stone to digitize.
  EXPECT_EQ(rig.count_log("\"event\":\"digitize\","), 1U);
  ASSERT_TRUE(rig.run_until_state(State::kDone, 300s));
  EXPECT_EQ(rig.runtime->machine().stones_placed(), 1U);
}

TEST(RuntimeMock, ASafeStopAfterTheReconstructionResetsStraightIntoThePutBack) {
  Rig rig(1);
  rig.world.spin_scan = true;
  rig.command("start");
  ASSERT_TRUE(rig.run_until(
      [&] {
        std::lock_guard l(rig.world.m);
        return std::find(rig.world.calls.begin(), rig.world.calls.end(), "reconstruct_held s1") !=
               rig.world.calls.end();
      },
      300s));
  // Reconstructed; the set-down is being planned or under way.
  ASSERT_TRUE(rig.run_until([&] { return rig.runtime->following(); }, 60s));
  rig.machine.faults().silent_from = rig.t;
  ASSERT_TRUE(rig.run_until_state(State::kSafeStop, 1s));
  rig.machine.faults().silent_from.reset();
  for (int i = 0; i < 10; ++i) rig.cycle();
  rig.ack_all();
  rig.command("reset");
  rig.cycle();
  EXPECT_EQ(rig.state(), State::kDigitize);
  EXPECT_EQ(rig.count_log("\"next\":\"put_back\""), 1U);
  ASSERT_TRUE(rig.run_until_state(State::kSelect, 300s));
  EXPECT_EQ(rig.world.spin_scans, 1);  // no second spin
  ASSERT_TRUE(rig.run_until_state(State::kDone, 300s));
}

TEST(RuntimeMock, TheJawsOpenToTheReleaseOpeningBeforeTheArmRetreats) {
  // The grasp plan opens the jaws 1.0 m for the pick and allows 1.4 m at the placement: the
  // retreat starts only once they are that wide (jaws left near the stone drag it along).
  Rig rig(1);
  rig.gm.release_open_m = 1.4;
  rig.command("start");
  ASSERT_TRUE(rig.run_until([&] { return rig.runtime->retreating(); }));
  EXPECT_GE(rig.machine.true_opening(), 1.38);
  ASSERT_TRUE(rig.run_until_state(State::kDone, 300s));
  EXPECT_EQ(rig.runtime->machine().stones_placed(), 1U);
  // Without a release opening the jaws release at the pick opening, as before.
  Rig plain(1);
  plain.command("start");
  ASSERT_TRUE(plain.run_until([&] { return plain.runtime->retreating(); }));
  EXPECT_LT(plain.machine.true_opening(), 1.1);
  EXPECT_GE(plain.machine.true_opening(), 0.98);
}

// Starts a one-stone run whose Place streams a 3 s motion with its last 1.5 s the guarded
// set-down (0.3 m of descent), and cycles until Place streams it, the wrist force sensor reading
// the 1 t stone in free air. Returns when the motion started (nullopt: it never did).
namespace {
std::optional<dh::Time> start_guarded_place(Rig& rig) {
  rig.gm.place_guarded_from_s = 1.5;
  rig.machine.set_grapple_load({0.0, 0.0, -9810.0});
  rig.command("start");
  if (!rig.run_until([&] { return rig.state() == State::kPlace && rig.runtime->following(); }))
    return std::nullopt;
  return rig.t;
}

bool called(Rig& rig, const std::string& call) {
  std::lock_guard l(rig.world.m);
  return std::find(rig.world.calls.begin(), rig.world.calls.end(), call) != rig.world.calls.end();
}
}  // namespace

TEST(RuntimeMock, TheSetDownEndsWhereTheStoneMeetsItsSupportAndReleasesThere) {
  // 2.8 s in, the support takes the stone's weight: the arm stops there, 4 cm above the release
  // pose, and the jaws open.
  Rig rig(1);
  const auto begun = start_guarded_place(rig);
  ASSERT_TRUE(begun.has_value());
  const dh::Time started = *begun;
  const double slew_start = rig.machine.true_position()[0];
  ASSERT_TRUE(rig.run_until([&] { return rig.t - started >= 2800ms; }));
  EXPECT_EQ(rig.count_log("set_down_contact"), 0U);  // the carry and the descent so far: no load
  rig.machine.set_grapple_load({0.0, 0.0, -300.0});  // resting on its support
  ASSERT_TRUE(rig.run_until([&] { return rig.count_log("set_down_contact") > 0; }, 200ms));
  EXPECT_FALSE(rig.runtime->following());  // stopped, not streamed on to the planned end
  EXPECT_EQ(rig.runtime->stats().set_down_contacts, 1U);
  ASSERT_TRUE(rig.run_until([&] { return rig.runtime->retreating(); }, 30s));
  EXPECT_LT(rig.machine.true_position()[0] - slew_start, 0.3 - 0.005);  // short of the end
  EXPECT_GE(rig.machine.true_opening(), 0.98);                          // released there
  ASSERT_TRUE(rig.run_until_state(State::kDone, 300s));
  EXPECT_EQ(rig.runtime->machine().stones_placed(), 1U);
}

TEST(RuntimeMock, AContactFarAboveTheReleasePoseIsAnObstacleAndSafeStopsWithTheStoneHeld) {
  // 1.8 s in, 0.24 m above the release pose (over set_down_contact_early_m): not the support.
  Rig rig(1);
  const auto begun = start_guarded_place(rig);
  ASSERT_TRUE(begun.has_value());
  const dh::Time started = *begun;
  ASSERT_TRUE(rig.run_until([&] { return rig.t - started >= 1800ms; }));
  rig.machine.set_grapple_load({2500.0, 0.0, -9810.0});  // pushed sideways by a wall stone
  ASSERT_TRUE(rig.run_until_state(State::kSafeStop, 200ms));
  EXPECT_NE(rig.runtime->machine().stop_reason().find("obstacle"), std::string::npos)
      << rig.runtime->machine().stop_reason();
  EXPECT_TRUE(rig.machine.grapple().grapple_state().holding) << "the grapple kept its grip";
  EXPECT_EQ(rig.runtime->stats().set_down_contacts, 0U);
  EXPECT_EQ(rig.runtime->stats().obstacle_contacts, 1U);
  EXPECT_EQ(rig.count_log("\"height_from\":\"time\""), 1U);  // no distances given
}

TEST(RuntimeMock, TheHeightAboveTheReleasePoseIsReadAtTheMeasuredJoints) {
  // The same contact as the obstacle's above, 1.8 s in: by the time into the set-down 0.24 m
  // above the release pose, but the motion service's distances at the measured joints say
  // about 1 cm (a descent that covers most of its height early): the support, released there.
  Rig rig(1);
  rig.gm.place_guarded_m_per_rad = 0.1;
  const auto begun = start_guarded_place(rig);
  ASSERT_TRUE(begun.has_value());
  const dh::Time started = *begun;
  ASSERT_TRUE(rig.run_until([&] { return rig.t - started >= 1800ms; }));
  rig.machine.set_grapple_load({0.0, 0.0, -300.0});
  ASSERT_TRUE(rig.run_until([&] { return rig.count_log("set_down_contact") > 0; }, 200ms));
  EXPECT_EQ(rig.count_log("\"height_from\":\"joints\""), 1U);
  ASSERT_TRUE(rig.run_until([&] { return rig.runtime->retreating(); }, 30s));
  EXPECT_EQ(rig.runtime->stats().set_down_contacts, 1U);
  EXPECT_EQ(rig.runtime->stats().obstacle_contacts, 0U);
  ASSERT_TRUE(rig.run_until_state(State::kDone, 300s));
}

// The carry tilts the grapple 4 rad per rad of slew (0.6 rad by the set-down): the wrist force
// sensor, in the grapple frame, sees the 1 t stone's weight turn by 34 deg (5.7 kN of change)
// although nothing touches it. Returns whether the place got to its retreat without a stop.
namespace {
bool carry_with_tilting_grapple(Rig& rig, bool orientations_given) {
  constexpr double kTiltPerRad = 4.0;
  rig.gm.place_tilt_per_rad = orientations_given ? kTiltPerRad : 0.0;
  if (!start_guarded_place(rig)) return false;
  const double slew_start = rig.machine.true_position()[0];
  return rig.run_until(
             [&] {
               const double tilt = kTiltPerRad * (rig.machine.true_position()[0] - slew_start);
               const Eigen::Matrix3d site_R_grapple =
                   Eigen::AngleAxisd(tilt, Eigen::Vector3d::UnitX()).toRotationMatrix();
               rig.machine.set_grapple_load(site_R_grapple.transpose() *
                                            Eigen::Vector3d(0.0, 0.0, -9810.0));
               return rig.runtime->retreating() || rig.state() == State::kSafeStop;
             },
             60s) &&
         rig.state() != State::kSafeStop;
}
}  // namespace

TEST(RuntimeMock, TheCarryGuardReadsTheWristForceInTheSiteFrameAsTheGrappleTilts) {
  Rig rig(1);
  EXPECT_TRUE(carry_with_tilting_grapple(rig, true)) << rig.runtime->machine().stop_reason();
  EXPECT_EQ(rig.count_log("carry_contact"), 0U);
  EXPECT_EQ(rig.count_log("set_down_contact"), 0U);  // nor the set-down (still tilting)
  // Without the orientations the turning weight reads as an obstacle.
  Rig blind(1);
  EXPECT_FALSE(carry_with_tilting_grapple(blind, false));
  EXPECT_EQ(blind.count_log("carry_contact"), 1U);
}

TEST(RuntimeMock, ACarryThatMeetsAnObstacleStopsAndTheResetPlacesTheHeldStoneElsewhere) {
  // 0.6 s into the carry (before the set-down), a wall stone pushes the held 1 t stone: the arm
  // stops at once with the stone held. After the operator's reset the stone is re-localised in
  // the grapple and planned a new placement that avoids the target that failed.
  Rig rig(1);
  const auto begun = start_guarded_place(rig);
  ASSERT_TRUE(begun.has_value());
  const dh::Time started = *begun;
  const double slew_start = rig.machine.true_position()[0];
  ASSERT_TRUE(rig.run_until([&] { return rig.t - started >= 600ms; }));
  EXPECT_EQ(rig.count_log("carry_contact"), 0U);  // a stone hanging still: no contact
  rig.machine.set_grapple_load({3000.0, 0.0, -9810.0});
  const dh::Time touched = rig.t;
  ASSERT_TRUE(rig.run_until_state(State::kSafeStop, 200ms));
  EXPECT_GE(rig.t - touched, 60ms);  // 3 cycles over the limit (3 kN: not a hard hit)
  EXPECT_NE(rig.runtime->machine().stop_reason().find("carry met an obstacle"), std::string::npos)
      << rig.runtime->machine().stop_reason();
  EXPECT_EQ(rig.count_log("carry_contact"), 1U);
  EXPECT_EQ(rig.runtime->stats().obstacle_contacts, 1U);
  EXPECT_TRUE(rig.machine.grapple().grapple_state().holding) << "the grapple kept its grip";
  EXPECT_FALSE(rig.runtime->following());
  for (int i = 0; i < 25; ++i) rig.cycle();
  EXPECT_LT(rig.machine.true_position()[0] - slew_start, 0.15);  // early in the 0.3 rad slew

  rig.machine.set_grapple_load({0.0, 0.0, -9810.0});  // free again (the stone was backed off)
  const std::size_t requests_before = rig.gm.motion_requests.size();
  rig.ack_all();
  rig.command("reset");
  ASSERT_TRUE(rig.run_until_state(State::kLift, 1s));
  ASSERT_TRUE(rig.run_until_state(State::kPlace, 60s));
  ASSERT_TRUE(rig.run_until([&] { return rig.runtime->following(); }, 60s));
  {
    // The reset's Lift backs out along the way the carry came (from where it stopped, back to
    // where the carry began); once the arm has followed that motion to its end, the Place
    // after it starts clear and has no way back.
    std::lock_guard l(rig.world.m);
    const auto& requests = rig.gm.motion_requests;
    ASSERT_GE(requests.size(), requests_before + 2);
    const auto& lift = requests[requests_before];
    EXPECT_EQ(lift.goal, dt::MotionGoal::kLift);
    ASSERT_GE(lift.back_out.size(), 2U);
    EXPECT_GT(lift.back_out.front()[0] - slew_start, 0.01);
    EXPECT_NEAR(lift.back_out.back()[0], slew_start, 1e-3);
    for (std::size_t k = 1; k < lift.back_out.size(); ++k)
      EXPECT_LE(lift.back_out[k][0], lift.back_out[k - 1][0] + 1e-9) << "backwards, point " << k;
    EXPECT_EQ(requests.back().goal, dt::MotionGoal::kPlace);
    EXPECT_TRUE(requests.back().back_out.empty());
  }
  EXPECT_TRUE(called(rig, "plan_for s1 avoid 1"));
  EXPECT_EQ(rig.count_log("\"event\":\"replanned\""), 1U);
  EXPECT_EQ(rig.runtime->stats().placements_replanned, 1U);
  ASSERT_TRUE(rig.run_until_state(State::kDone, 300s));
  EXPECT_EQ(rig.runtime->machine().stones_placed(), 1U);
}

TEST(RuntimeMock, AHardHitOnTheCarryStopsItAtTheFirstCycle) {
  Rig rig(1);
  const auto begun = start_guarded_place(rig);
  ASSERT_TRUE(begun.has_value());
  ASSERT_TRUE(rig.run_until([&] { return rig.t - *begun >= 600ms; }));
  rig.machine.set_grapple_load({20000.0, 0.0, -9810.0});  // 20 kN sideways: over the 5 kN
  const dh::Time hit = rig.t;
  ASSERT_TRUE(rig.run_until_state(State::kSafeStop, 200ms));
  EXPECT_LE(rig.t - hit, 40ms);  // the first cycle that reads it
  EXPECT_EQ(rig.count_log("carry_contact"), 1U);
}

// Starts the build with a 1 s grasp approach that is a transit for its first 0.8 s and runs
// until the grapple follows it; returns when it began.
std::optional<dh::Time> start_grasp_transit(Rig& rig) {
  rig.gm.approach_contact_free_until_s = 0.8;
  rig.command("start");
  if (!rig.run_until([&] { return rig.state() == State::kGrasp && rig.runtime->following(); }))
    return std::nullopt;
  return rig.t;
}

TEST(RuntimeMock, TheEmptyGrappleMeetingAStoneOnItsWayToTheGraspSafeStopsAndTheResetGraspsAgain) {
  // The 1 s approach is a transit for its first 0.8 s. 0.3 s in, the empty grapple runs into
  // something (2 kN on the wrist): the arm stops at once rather than shove it along. After the
  // operator's reset the grasp is planned again from where the arm stopped, and the run ends.
  Rig rig(1);
  const auto started = start_grasp_transit(rig);
  ASSERT_TRUE(started.has_value());
  ASSERT_TRUE(rig.run_until([&] { return rig.t - *started >= 300ms; }));
  rig.machine.set_grapple_load({2000.0, 0.0, 0.0});
  const dh::Time touched = rig.t;
  ASSERT_TRUE(rig.run_until_state(State::kSafeStop, 200ms));
  EXPECT_GE(rig.t - touched, 60ms);  // 3 cycles over the 1 kN (2 kN: not a hard hit)
  EXPECT_NE(rig.runtime->machine().stop_reason().find("the empty grapple met an obstacle"),
            std::string::npos)
      << rig.runtime->machine().stop_reason();
  EXPECT_EQ(rig.count_log("transit_contact"), 1U);
  EXPECT_EQ(rig.runtime->stats().transit_contacts, 1U);
  EXPECT_FALSE(rig.runtime->following());
  rig.machine.set_grapple_load({0.0, 0.0, 0.0});
  rig.ack_all();
  rig.command("reset");
  ASSERT_TRUE(rig.run_until_state(State::kDone, 300s));
  EXPECT_EQ(rig.runtime->machine().stones_placed(), 1U);
  EXPECT_EQ(rig.runtime->stats().transit_contacts, 1U);
}

TEST(RuntimeMock, AResetWhileTheJawsStillPressOnTheStoneIsNoObstacleWhenTheyComeOffIt) {
  // The safe stop holds the arm where the grapple met the stone, so the reset's motion begins
  // with 12 kN on the wrist. Coming off it (through 6 kN, then 5 kN turned by 50 deg, back to
  // zero, the free-air reading) is no obstacle; pressed harder, or hit from another side, it still
  // is. (A simulated 6-stone run safe-stopped again 0.2 s after such a reset, the change from the
  // first reading being the contact released; a 40-stone run's survey sweep at 10 kN on its way off
  // the stone.)
  Rig rig(1);
  const auto started = start_grasp_transit(rig);
  ASSERT_TRUE(started.has_value());
  ASSERT_TRUE(rig.run_until([&] { return rig.t - *started >= 300ms; }));
  rig.machine.set_grapple_load({12000.0, 0.0, 0.0});
  ASSERT_TRUE(rig.run_until_state(State::kSafeStop, 200ms));
  rig.ack_all();
  rig.command("reset");  // the jaws still press on it
  ASSERT_TRUE(
      rig.run_until([&] { return rig.state() == State::kGrasp && rig.runtime->following(); }));
  const dh::Time again = rig.t;
  ASSERT_TRUE(rig.run_until([&] { return rig.t - again >= 100ms; }));
  rig.machine.set_grapple_load({6000.0, 300.0, 0.0});  // coming off it
  ASSERT_TRUE(rig.run_until([&] { return rig.t - again >= 200ms; }));
  EXPECT_NE(rig.state(), State::kSafeStop);
  rig.machine.set_grapple_load({3000.0, 4000.0, 0.0});  // smaller, turned as the contact slides
  ASSERT_TRUE(rig.run_until([&] { return rig.t - again >= 300ms; }));
  EXPECT_NE(rig.state(), State::kSafeStop);
  rig.machine.set_grapple_load({0.0, 0.0, 0.0});  // off it
  ASSERT_TRUE(rig.run_until([&] { return rig.t - again >= 500ms; }));
  EXPECT_NE(rig.state(), State::kSafeStop);
  EXPECT_EQ(rig.runtime->stats().transit_contacts, 1U);
  rig.machine.set_grapple_load({0.0, 2000.0, 0.0});  // something else, still in the transit
  ASSERT_TRUE(rig.run_until_state(State::kSafeStop, 200ms));
  EXPECT_EQ(rig.runtime->stats().transit_contacts, 2U);
  rig.machine.set_grapple_load({0.0, 0.0, 0.0});
  rig.ack_all();
  rig.command("reset");
  ASSERT_TRUE(rig.run_until_state(State::kDone, 300s));
  EXPECT_EQ(rig.runtime->machine().stones_placed(), 1U);
}

TEST(RuntimeMock, TheJawsMeetingTheStoneOnAnUnguardedDescentAroundItDoNotStopTheGrasp) {
  // Past the transit (0.5 s of the 1 s approach), the jaws brush the stone as they come down
  // around it on a descent the motion service does not guard: no stop, the grasp goes on.
  Rig rig(1);
  rig.gm.approach_contact_free_until_s = 0.5;
  rig.command("start");
  ASSERT_TRUE(
      rig.run_until([&] { return rig.state() == State::kGrasp && rig.runtime->following(); }));
  const dh::Time started = rig.t;
  ASSERT_TRUE(rig.run_until([&] { return rig.t - started >= 600ms; }));
  rig.machine.set_grapple_load({2000.0, 0.0, 0.0});
  ASSERT_TRUE(rig.run_until([&] { return rig.state() == State::kLift; }, 30s));
  EXPECT_EQ(rig.count_log("transit_contact"), 0U);
  rig.machine.set_grapple_load({0.0, 0.0, -9810.0});
  ASSERT_TRUE(rig.run_until_state(State::kDone, 300s));
  EXPECT_EQ(rig.runtime->machine().stones_placed(), 1U);
}

TEST(RuntimeMock, AContactNearTheEndOfTheGuardedGraspDescentClosesTheJawsThere) {
  // The last 0.5 s of the 1 s approach is the guarded descent around the stone (0.3 m). 0.8 s
  // in, 0.12 m above the grasp pose, the jaws meet the stone's unseen side (3 kN): the arm stops
  // there and the jaws close on it, and the Lift is planned from where they closed.
  Rig rig(1);
  rig.gm.approach_contact_free_until_s = 0.5;
  rig.gm.approach_guarded_from_s = 0.5;
  rig.command("start");
  ASSERT_TRUE(
      rig.run_until([&] { return rig.state() == State::kGrasp && rig.runtime->following(); }));
  const dh::Time started = rig.t;
  const double boom_start = rig.machine.true_position()[1];
  ASSERT_TRUE(rig.run_until([&] { return rig.t - started >= 800ms; }));
  EXPECT_EQ(rig.count_log("grasp_contact"), 0U);
  rig.machine.set_grapple_load({3000.0, 0.0, 0.0});
  ASSERT_TRUE(rig.run_until([&] { return rig.count_log("grasp_contact") > 0; }, 200ms));
  EXPECT_FALSE(rig.runtime->following());  // stopped, not streamed on to the grasp pose
  EXPECT_EQ(rig.runtime->stats().grasp_contacts, 1U);
  EXPECT_EQ(rig.runtime->stats().transit_contacts, 0U);
  ASSERT_TRUE(rig.run_until([&] { return rig.state() == State::kLift; }, 30s));
  EXPECT_GT(rig.machine.true_position()[1] - boom_start, -0.05 + 0.005);  // short of the end
  rig.machine.set_grapple_load({0.0, 0.0, -9810.0});
  ASSERT_TRUE(rig.run_until_state(State::kDone, 300s));
  EXPECT_EQ(rig.runtime->machine().stones_placed(), 1U);
  std::lock_guard l(rig.world.m);
  const auto lift = std::find_if(rig.gm.motion_requests.begin(), rig.gm.motion_requests.end(),
                                 [](const auto& r) { return r.goal == dt::MotionGoal::kLift; });
  ASSERT_NE(lift, rig.gm.motion_requests.end());
  ASSERT_TRUE(lift->grasp_closed_at.has_value());
  EXPECT_NEAR((*lift->grasp_closed_at)[1], lift->start[1], 0.01);  // where the jaws closed
  for (const auto& r : rig.gm.motion_requests)
    if (r.goal != dt::MotionGoal::kLift) {
      EXPECT_FALSE(r.grasp_closed_at.has_value());
    }
}

TEST(RuntimeMock, AContactHighOnTheGuardedGraspDescentIsAnObstacleAndSafeStops) {
  // 0.55 s in, 0.27 m above the grasp pose (over grasp_contact_early_m): the jaws' tips landed
  // on something, not around the stone. The arm stops, the work fails, the jaws stay open.
  Rig rig(1);
  rig.gm.approach_guarded_from_s = 0.5;
  rig.command("start");
  ASSERT_TRUE(
      rig.run_until([&] { return rig.state() == State::kGrasp && rig.runtime->following(); }));
  const dh::Time started = rig.t;
  ASSERT_TRUE(rig.run_until([&] { return rig.t - started >= 550ms; }));
  rig.machine.set_grapple_load({0.0, 0.0, 6000.0});  // pushed up: a hard hit, the first cycle
  ASSERT_TRUE(rig.run_until_state(State::kSafeStop, 100ms));
  EXPECT_NE(rig.runtime->machine().stop_reason().find("the pick-up descent met an obstacle"),
            std::string::npos)
      << rig.runtime->machine().stop_reason();
  EXPECT_EQ(rig.count_log("grasp_contact"), 1U);
  EXPECT_EQ(rig.runtime->stats().grasp_contacts, 0U);
  EXPECT_FALSE(rig.machine.grapple().grapple_state().holding);
}

TEST(RuntimeMock, ASurveyBackingTheEmptyJawsOffAStoneOpensThemWiderFirst) {
  // A Digitize pick-up descent meets its stone 0.27 m above the grasp pose: the jaws' tips,
  // opened to the grasp's 1.0 m, stand on its shoulders. After the reset the survey backs out
  // the way the descent came; it first opens the jaws to contact_back_out_opening_m (1.2 m),
  // plans its motion with them that wide and streams it only once they are open. (Backed out
  // as they stood, a 40-stone run's survey lifted on the stone and was stopped 38 times.)
  Rig rig(1);
  rig.world.spin_scan = true;
  rig.gm.approach_guarded_from_s = 0.5;
  rig.command("start");
  ASSERT_TRUE(rig.run_until([&] {
    return rig.state() == State::kDigitize && rig.runtime->following() &&
           rig.machine.true_opening() > 0.98;
  }));
  const dh::Time started = rig.t;
  ASSERT_TRUE(rig.run_until([&] { return rig.t - started >= 550ms; }));
  rig.machine.set_grapple_load({0.0, 0.0, 6000.0});  // the tips land on the stone
  ASSERT_TRUE(rig.run_until_state(State::kSafeStop, 100ms));
  ASSERT_NE(rig.runtime->machine().stop_reason().find("the pick-up descent met an obstacle"),
            std::string::npos)
      << rig.runtime->machine().stop_reason();
  EXPECT_LT(rig.machine.true_opening(), 1.1);
  rig.machine.set_grapple_load({0.0, 0.0, 0.0});
  const std::size_t requests_before = rig.gm.motion_requests.size();
  rig.ack_all();
  rig.command("reset");
  ASSERT_TRUE(rig.run_until([&] { return rig.state() != State::kSafeStop; }, 1s));
  if (rig.state() == State::kIdle) rig.command("start");
  ASSERT_TRUE(rig.run_until([&] { return rig.count_log("\"event\":\"back_out_open\"") > 0; }, 2s));
  EXPECT_EQ(rig.state(), State::kSurvey);
  // Not streamed before the jaws are open: the first cycle it follows, they are.
  double opening_when_moving = 0.0;
  ASSERT_TRUE(rig.run_until(
      [&] {
        opening_when_moving = rig.machine.true_opening();
        return rig.runtime->following();
      },
      30s));
  EXPECT_GE(opening_when_moving, 1.18);
  {
    std::lock_guard l(rig.world.m);
    const auto& requests = rig.gm.motion_requests;
    ASSERT_GT(requests.size(), requests_before);
    const auto& survey = requests[requests_before];
    EXPECT_EQ(survey.goal, dt::MotionGoal::kSurveySweep);
    EXPECT_GE(survey.back_out.size(), 2U);
    ASSERT_TRUE(survey.start_opening_m.has_value());
    EXPECT_NEAR(*survey.start_opening_m, 1.2, 1e-9);  // planned with the jaws as wide
  }
  ASSERT_TRUE(rig.run_until_state(State::kDone, 300s));
  EXPECT_EQ(rig.runtime->machine().stones_placed(), 1U);
  EXPECT_EQ(rig.count_log("\"event\":\"back_out_open\""), 1U);  // once: the way back is done
}

TEST(RuntimeMock, APlaceWithNoMotionToItsTargetTriesTheSameTargetAfterTheReset) {
  // No set-down motion the first time (a blocked carry from where the arm stands): not an
  // obstacle at the target, so the reset plans the motion there again instead of a new place.
  Rig rig(1);
  rig.gm.place_unreachable = 1;
  rig.command("start");
  ASSERT_TRUE(rig.run_until_state(State::kSafeStop, 120s));
  EXPECT_TRUE(rig.machine.grapple().grapple_state().holding);
  for (int i = 0; i < 10; ++i) rig.cycle();
  rig.ack_all();
  rig.command("reset");
  ASSERT_TRUE(rig.run_until_state(State::kDone, 300s));
  EXPECT_EQ(rig.runtime->machine().stones_placed(), 1U);
  EXPECT_FALSE(called(rig, "plan_for s1 avoid 1"));
  EXPECT_EQ(rig.runtime->stats().placements_replanned, 0U);
}

TEST(RuntimeMock, APlaceWhoseSetDownIsBlockedAtItsTargetIsPlannedElsewhereAfterTheReset) {
  // The set-down itself is blocked for the stone as measured in the jaws (goal_blocked): the
  // target is what fails, so the reset plans another placement, away from it. That one is
  // blocked too: the next reset plans a third, away from both (not back to the first).
  Rig rig(1);
  rig.gm.place_unreachable = 2;
  rig.gm.place_goal_blocked = true;
  rig.command("start");
  for (int stop = 0; stop < 2; ++stop) {
    ASSERT_TRUE(rig.run_until_state(State::kSafeStop, 120s)) << stop;
    EXPECT_TRUE(rig.machine.grapple().grapple_state().holding);
    for (int i = 0; i < 10; ++i) rig.cycle();
    rig.ack_all();
    rig.command("reset");
    ASSERT_TRUE(rig.run_until([&] { return rig.state() != State::kSafeStop; }, 1s));
  }
  ASSERT_TRUE(rig.run_until_state(State::kDone, 300s));
  EXPECT_EQ(rig.runtime->machine().stones_placed(), 1U);
  EXPECT_TRUE(called(rig, "plan_for s1 avoid 1"));
  EXPECT_TRUE(called(rig, "plan_for s1 avoid 2"));
  EXPECT_EQ(rig.runtime->stats().placements_replanned, 1U);
}

TEST(RuntimeMock, AGraspBlockedAtItsPlacementPlansAgainWithoutItAndDoesNotStop) {
  // No grasp of s1 works at its chosen placement (GraspPlan::goal_blocked): Select plans again,
  // asked to avoid that placement for s1, and the build goes on with no safe stop.
  Rig rig(1);
  rig.gm.grasp_goal_blocked = 1;
  rig.command("start");
  ASSERT_TRUE(rig.run_until_state(State::kDone, 300s));
  EXPECT_EQ(rig.runtime->machine().stones_placed(), 1U);
  EXPECT_EQ(rig.count_log("grasp_blocked_at_placement"), 1U);
  EXPECT_EQ(rig.runtime->stats().alerts, 0U) << "no safe stop, no alert";
  std::lock_guard l(rig.world.m);
  ASSERT_EQ(rig.world.last_plan_avoid.count("s1"), 1U);
  EXPECT_EQ(rig.world.last_plan_avoid.at("s1").size(), 1U);
  // The blocked one, the one placed, and the last (nothing left).
  EXPECT_EQ(std::count(rig.world.calls.begin(), rig.world.calls.end(), "plan"), 3);
}

TEST(RuntimeMock, AStoneWhoseGraspIsBlockedAtThreePlacementsIsLeftOut) {
  // Blocked at three placements in a row: s1 is left out, and with nothing else to place the
  // build ends ("inventory used").
  Rig rig(1);
  rig.gm.grasp_goal_blocked = 3;
  rig.command("start");
  ASSERT_TRUE(rig.run_until_state(State::kDone, 300s));
  EXPECT_EQ(rig.runtime->machine().stones_placed(), 0U);
  EXPECT_EQ(rig.count_log("grasp_blocked_at_placement"), 3U);
  EXPECT_EQ(rig.runtime->stats().alerts, 0U);
  std::lock_guard l(rig.world.m);
  EXPECT_EQ(rig.world.excluded.count("s1"), 1U);
}

TEST(RuntimeMock, AHeldStoneWithNoOtherPlacementIsSetAsideWhereItWasPickedUpAndLeftOut) {
  // The set-down meets an obstacle 0.24 m above the release pose; after the reset the planner
  // finds no other placement for the held stone. No second safe stop: SetAside carries it back
  // to where it was picked up, sets it down with the place's guards, lets go, and the build goes
  // on without it (here: nothing left, "inventory used").
  Rig rig(1);
  rig.world.no_replacement = true;
  const auto begun = start_guarded_place(rig);
  ASSERT_TRUE(begun.has_value());
  const dh::Time started = *begun;
  ASSERT_TRUE(rig.run_until([&] { return rig.t - started >= 1800ms; }));
  rig.machine.set_grapple_load({2500.0, 0.0, -9810.0});
  ASSERT_TRUE(rig.run_until_state(State::kSafeStop, 200ms));
  rig.machine.set_grapple_load({0.0, 0.0, -9810.0});
  for (int i = 0; i < 10; ++i) rig.cycle();
  rig.ack_all();
  rig.command("reset");
  ASSERT_TRUE(rig.run_until_state(State::kPlace, 60s));
  // The re-plan finds nothing: SetAside, the stone still in the jaws and left out of planning.
  ASSERT_TRUE(rig.run_until_state(State::kSetAside, 60s));
  EXPECT_TRUE(called(rig, "plan_for s1 avoid 1"));
  EXPECT_TRUE(rig.machine.grapple().grapple_state().holding);
  EXPECT_EQ(rig.count_log("\"exclude\""), 1U);
  {
    std::lock_guard l(rig.world.m);
    EXPECT_TRUE(rig.world.excluded.count("s1"));
  }
  // Carried back (the cabin turns back towards the pick), released at the end of the descent,
  // the jaws retreat, and only then is the next stone planned.
  const double slew_at_start = rig.machine.true_position()[0];
  ASSERT_TRUE(rig.run_until([&] { return rig.runtime->retreating(); }, 60s));
  EXPECT_LT(rig.machine.true_position()[0], slew_at_start - 0.25);
  EXPECT_FALSE(rig.machine.grapple().grapple_state().holding);
  ASSERT_TRUE(rig.run_until_state(State::kDone, 300s));
  EXPECT_EQ(rig.runtime->machine().done_reason(), "inventory used");
  EXPECT_EQ(rig.world.set_asides, 1);
  EXPECT_EQ(rig.runtime->stats().stones_set_aside, 1U);
  EXPECT_EQ(rig.count_log("\"type\":\"set_aside\""), 1U);
  EXPECT_EQ(rig.runtime->machine().stones_placed(), 0U);
  EXPECT_EQ(rig.runtime->stats().placements_replanned, 0U);
  // One safe stop (the obstacle), not a loop of them.
  EXPECT_EQ(rig.count_log("\"type\":\"transition\",\"from\":\"Place\",\"to\":\"SafeStop\""), 1U);
  EXPECT_EQ(rig.count_log("\"from\":\"SetAside\",\"to\":\"SafeStop\""), 0U);
}

TEST(RuntimeMock, TheOperatorSkipsTheHeldStoneAndItIsSetAside) {
  // In Lift, with the stone in the jaws, the operator skips it: set aside, build goes on.
  Rig rig(2);
  rig.command("start");
  ASSERT_TRUE(rig.run_until_state(State::kLift, 60s));
  rig.command("skip");
  ASSERT_TRUE(rig.run_until_state(State::kSetAside, 1s));
  ASSERT_TRUE(rig.run_until_state(State::kSelect, 60s));
  EXPECT_FALSE(rig.machine.grapple().grapple_state().holding);
  EXPECT_EQ(rig.world.set_asides, 1);
  ASSERT_TRUE(rig.run_until_state(State::kDone, 300s));
  EXPECT_EQ(rig.runtime->machine().stones_placed(), 1U);  // the other one
  std::lock_guard l(rig.world.m);
  EXPECT_TRUE(rig.world.excluded.count("s1"));
}

TEST(RuntimeMock, SurveyStreamsItsSweepAcrossTheSiteBeforeTheStonesAreDetected) {
  Rig rig(1);
  rig.command("start");
  // Survey first plans and streams the sweep (the LiDARs record meanwhile) ...
  ASSERT_TRUE(
      rig.run_until([&] { return rig.state() == State::kSurvey && rig.runtime->scan_sweeping(); }));
  EXPECT_EQ(rig.world.survey_sweeps, 1);
  EXPECT_TRUE(rig.world.calls.empty());  // detection waits for the sweep's returns
  // ... and detects once the cabin has arrived.
  ASSERT_TRUE(rig.run_until_state(State::kDigitize, 5s));
  EXPECT_FALSE(rig.runtime->scan_sweeping());
  ASSERT_FALSE(rig.world.calls.empty());
  EXPECT_EQ(rig.world.calls.front(), "survey");
  EXPECT_NEAR(rig.machine.true_position()[0], 0.1, 0.04);  // arrived (within the tolerance)
}

TEST(RuntimeMock, WithoutASurveySweepTheSiteIsScannedFromWhereTheMachineStands) {
  Rig rig(1);
  rig.gm.no_survey_sweep = true;
  rig.command("start");
  ASSERT_TRUE(rig.run_until_state(State::kDigitize, 5s));
  EXPECT_EQ(rig.count_log("\"no_survey_sweep\""), 1U);
  EXPECT_NEAR(rig.machine.true_position()[0], 0.0, 0.02);
  ASSERT_TRUE(rig.run_until_state(State::kDone, 300s));
  EXPECT_EQ(rig.runtime->machine().stones_placed(), 1U);
}

TEST(RuntimeMock, PlanWrittenATurnAwayOnTheSlewIsStreamedWithoutAJump) {
  // The Place plan's slew angles are the right ones written 2 pi lower (as a planner that wraps
  // to (-pi, pi] may hand them over): streamed from the held setpoint they must not be
  // interpolated the long way round (a refused setpoint; after one refusal while moving every
  // later one is refused too).
  Rig rig(1);
  rig.gm.place_slew_offset = -2.0 * M_PI;
  rig.command("start");
  ASSERT_TRUE(rig.run_until_state(State::kDone, 300s));
  EXPECT_EQ(rig.runtime->machine().stones_placed(), 1U);
  EXPECT_EQ(rig.runtime->stats().commands_refused, 0U);
  // The survey sweep's 0.1 rad and the place motion's 0.3 rad.
  EXPECT_NEAR(dh::wrap_angle(rig.machine.true_position()[0]), 0.4, 0.05);
}

TEST(RuntimeMock, HeartbeatLostDuringLiftSafeStopsWithinTheDeadmanGrappleKeepsGripResetByOperator) {
  Rig rig(1);
  rig.command("start");
  ASSERT_TRUE(
      rig.run_until([&] { return rig.state() == State::kLift && rig.runtime->following(); }));
  rig.cycle();
  const dh::Time t0 = rig.t;
  rig.machine.faults().silent_from = t0;  // the machine falls silent mid-lift
  ASSERT_TRUE(rig.run_until_state(State::kSafeStop, 1s));
  const dh::Duration latency = rig.t - t0;
  EXPECT_LE(latency, 100ms + 2 * 20ms) << "deadman 100 ms + sample period + one cycle";
  ASSERT_TRUE(rig.runtime->stats().first_stop_command.has_value());
  EXPECT_LE(*rig.runtime->stats().first_stop_command - t0, 100ms + 2 * 20ms);
  EXPECT_NE(rig.runtime->machine().stop_reason().find("communication_lost"), std::string::npos);
  // Alert on the operator channel (OPERATOR_ALERT on CAN) and in the event log.
  ASSERT_FALSE(rig.machine.operator_channel().raised().empty());
  EXPECT_EQ(rig.machine.operator_channel().raised().back().severity, dh::AlertSeverity::kSafeStop);
  EXPECT_EQ(rig.count_log("\"type\":\"alert\""), 1U);

  for (int i = 0; i < 50; ++i) rig.cycle();  // 1 s silent
  rig.machine.faults().silent_from.reset();  // link back
  for (int i = 0; i < 10; ++i) rig.cycle();
  EXPECT_EQ(rig.state(), State::kSafeStop);  // latched
  const dh::GrappleState g = rig.machine.grapple().grapple_state();
  EXPECT_TRUE(g.valid);
  EXPECT_TRUE(g.holding) << "the grapple kept its grip";
  EXPECT_NE(g.active_mode, dh::GrappleMode::kOpen);

  rig.command("reset");  // not acknowledged yet: refused
  rig.cycle();
  EXPECT_EQ(rig.state(), State::kSafeStop);
  rig.ack_all();
  rig.command("reset");
  rig.cycle();
  EXPECT_EQ(rig.state(), State::kLift);  // still holding the selected stone: lift again
  ASSERT_TRUE(rig.run_until_state(State::kDone, 120s));
  EXPECT_EQ(rig.runtime->machine().stones_placed(), 1U);
}

TEST(RuntimeMock, EStopIsLatchedUntilReleasedAndResetTwice) {
  Rig rig(1);
  rig.command("start");
  ASSERT_TRUE(rig.run_until_state(State::kPlace));
  rig.machine.faults().estop = true;  // someone hits the E-stop
  rig.cycle();
  EXPECT_EQ(rig.state(), State::kEStop);
  rig.ack_all();
  rig.command("reset");
  rig.cycle();
  EXPECT_EQ(rig.state(), State::kEStop);  // still pressed
  rig.machine.faults().estop = false;
  for (int i = 0; i < 25; ++i) rig.cycle();
  EXPECT_EQ(rig.state(), State::kEStop);  // released, still latched
  rig.command("reset");
  rig.cycle();
  EXPECT_EQ(rig.state(), State::kSafeStop);
  rig.ack_all();
  rig.command("reset");
  rig.cycle();
  EXPECT_EQ(rig.state(), State::kLift);  // holding the stone: re-localise it, then place
  ASSERT_TRUE(rig.run_until_state(State::kDone));
}

TEST(RuntimeMock, FlipRequiredRaisesAlertWaitsForFlippedThenRelocalizesAndContinues) {
  Rig rig(1);
  rig.world.flip_needed.insert("s1");
  rig.command("start");
  ASSERT_TRUE(rig.run_until_state(State::kAwaitFlip));
  const auto& raised = rig.machine.operator_channel().raised();
  ASSERT_FALSE(raised.empty());
  EXPECT_EQ(raised.back().code, 1U);  // AlertCode::kFlipRequired on OPERATOR_ALERT
  EXPECT_NE(raised.back().text.find("face 2 down"), std::string::npos);
  for (int i = 0; i < 100; ++i) rig.cycle();  // it waits
  EXPECT_EQ(rig.state(), State::kAwaitFlip);
  // The operator acknowledges on the CAN operator channel, then answers "flipped" on the console.
  rig.machine.operator_channel().acknowledge(raised.back().id, dh::AckKind::kAcknowledge, rig.t);
  rig.cycle();
  EXPECT_TRUE(rig.runtime->machine().open_alerts().empty());
  rig.command("flipped");
  ASSERT_TRUE(rig.run_until_state(State::kRelocalizeFlipped, 1s));
  ASSERT_TRUE(rig.run_until_state(State::kGrasp, 1s));
  ASSERT_TRUE(rig.run_until_state(State::kDone));
  EXPECT_EQ(rig.runtime->machine().stones_placed(), 1U);
  EXPECT_NE(std::find(rig.world.calls.begin(), rig.world.calls.end(), "relocalize_stone s1"),
            rig.world.calls.end());     // multi-start ICP ran on that stone
  EXPECT_EQ(rig.world.scan_sweeps, 1);  // after a sweep of the LiDARs towards it
}

TEST(RuntimeMock, StoneSlipsDuringTransportSafeStopThenRescanAndReplan) {
  Rig rig(2);
  rig.command("start");
  ASSERT_TRUE(
      rig.run_until([&] { return rig.state() == State::kPlace && rig.runtime->following(); }));
  for (int i = 0; i < 20; ++i) rig.cycle();
  rig.machine.faults().slip_stone_at = rig.t;  // the stone slides out of the jaws
  ASSERT_TRUE(rig.run_until_state(State::kSafeStop, 200ms));
  EXPECT_NE(rig.runtime->machine().stop_reason().find("stone_slipped"), std::string::npos);
  rig.machine.faults().slip_stone_at.reset();
  rig.machine.set_object_between_jaws(0.6);  // the stone lies where it fell; it can be gripped
  const int plans_before = rig.world.plans;
  rig.ack_all();
  rig.command("reset");
  rig.cycle();
  EXPECT_EQ(rig.state(), State::kRelocalize);  // rescan first
  ASSERT_TRUE(rig.run_until_state(State::kSelect, 1s));
  ASSERT_TRUE(rig.run_until_state(State::kGrasp, 1s));
  EXPECT_EQ(rig.world.plans, plans_before + 1);  // re-planned
  ASSERT_TRUE(rig.run_until_state(State::kDone, 300s));
  EXPECT_EQ(rig.runtime->machine().stones_placed(), 2U);
}

TEST(RuntimeMock, NoSolutionEndsTheRunWithThePlannersReason) {
  Rig rig(3);
  rig.world.no_solution = true;
  rig.command("start");
  ASSERT_TRUE(rig.run_until_state(State::kDone));
  EXPECT_EQ(rig.runtime->machine().done_reason(), "nothing fits: all_unstable: 12 candidates slid");
  EXPECT_EQ(rig.count_log("\"reason\":\"nothing fits: all_unstable: 12 candidates slid\""), 2U);
}

TEST(RuntimeMock, SupervisedRunWhereTheOperatorPicksTheSecondBestSolution) {
  Rig rig(2, drystone::fsm::Mode::kSupervised);
  rig.command("start");
  bool picked = false;
  ASSERT_TRUE(rig.run_until(
      [&] {
        const auto& m = rig.runtime->machine();
        if (m.pending()) {
          if (m.state() == State::kSelect && !picked) {
            rig.command("pick 1");  // the operator prefers the second-best placement
            picked = true;
          }
          rig.command("step");
        }
        return m.state() == State::kGrasp;
      },
      60s));
  EXPECT_EQ(rig.runtime->machine().solutions()[*rig.runtime->machine().selected()].stone_id, "s2");
  EXPECT_GE(rig.count_log("\"type\":\"pending\""), 4U);
  const auto shown = std::find_if(rig.console.begin(), rig.console.end(), [](const std::string& l) {
    return l.find("NEXT Select -> Grasp") != std::string::npos;
  });
  ASSERT_NE(shown, rig.console.end());
  EXPECT_NE(shown->find("[1] s2 score 0.2"), std::string::npos) << *shown;
  // Step the rest of the run.
  ASSERT_TRUE(rig.run_until(
      [&] {
        if (rig.runtime->machine().pending()) rig.command("step");
        return rig.state() == State::kDone;
      },
      300s));
  EXPECT_EQ(rig.runtime->machine().stones_placed(), 2U);
}

TEST(RuntimeMock, TrackingErrorFromAStuckEncoderSafeStops) {
  Rig rig(1);
  rig.command("start");
  ASSERT_TRUE(
      rig.run_until([&] { return rig.state() == State::kPlace && rig.runtime->following(); }));
  rig.machine.faults().stuck_encoder = 0;  // the slew encoder freezes while the cabin turns
  ASSERT_TRUE(rig.run_until_state(State::kSafeStop, 5s));
  EXPECT_NE(rig.runtime->machine().stop_reason().find("tracking_error"), std::string::npos);
}

TEST(RuntimeMock, SafeStopCancelsInFlightPlanningAtOnce) {
  Rig rig(2);
  rig.world.block_planning = true;  // the planner is deep in a long stage
  rig.command("start");
  ASSERT_TRUE(rig.run_until_state(State::kSelect));
  while (rig.world.plans == 0) std::this_thread::yield();  // the planner is inside its stage
  for (int i = 0; i < 10; ++i) rig.cycle();  // the control cycle keeps running meanwhile
  EXPECT_EQ(rig.state(), State::kSelect);
  rig.machine.faults().silent_from = rig.t;
  ASSERT_TRUE(rig.run_until_state(State::kSafeStop, 1s));
  // The planning task returns at its next check of the token (a deadlock would time the test out).
  while (rig.executor.active_runs() > 0) std::this_thread::yield();
  EXPECT_EQ(rig.world.granules_after_cancel, 0);
  EXPECT_EQ(rig.count_log("\"event\":\"cancel\",\"work\":\"plan\""), 1U);
  rig.world.block_planning = false;
  rig.cycle();  // the cancelled run's report is dropped; still latched
  EXPECT_EQ(rig.state(), State::kSafeStop);
}

TEST(RuntimeMock, PauseStopsTheArmAndResumeRestartsTheMotion) {
  Rig rig(1);
  rig.command("start");
  ASSERT_TRUE(
      rig.run_until([&] { return rig.state() == State::kPlace && rig.runtime->following(); }));
  for (int i = 0; i < 30; ++i) rig.cycle();
  rig.command("pause");
  rig.cycle();
  EXPECT_EQ(rig.state(), State::kPaused);
  for (int i = 0; i < 50; ++i) rig.cycle();
  for (double v : rig.machine.true_velocity()) EXPECT_NEAR(v, 0.0, 1e-3);  // stopped and holding
  EXPECT_TRUE(rig.machine.grapple().grapple_state().holding);
  rig.command("resume");
  rig.cycle();
  EXPECT_EQ(rig.state(), State::kPlace);
  ASSERT_TRUE(rig.run_until_state(State::kDone));
}

TEST(RuntimeMock, UnknownConsoleCommandIsAnsweredAndLogged) {
  Rig rig(1);
  rig.command("fly");
  rig.command("status");
  rig.cycle();
  EXPECT_NE(
      std::find(rig.console.begin(), rig.console.end(), "unknown command 'fly' (help lists them)"),
      rig.console.end());
  EXPECT_EQ(rig.count_log("\"type\":\"operator\""), 2U);
}

TEST(RuntimeMock, ScriptedOperatorAnswersTheFlipAlertAndStepsASupervisedRun) {
  Rig rig(1, drystone::fsm::Mode::kSupervised);
  rig.world.flip_needed.insert("s1");
  OperatorScript script = OperatorScript::parse(
      "start\n"
      "when pending step   # survey -> digitize\n"
      "when pending step   # digitize -> build\n"
      "when pending pick 0\n"
      "when pending step   # select -> grasp\n"
      "when AwaitFlip ack 1\n"
      "when AwaitFlip flipped\n"
      "mode autonomous     # the rest without a person\n",
      "flip.script");
  ASSERT_TRUE(rig.run_until(
      [&] {
        if (auto c = script.next(rig.runtime->machine())) rig.command(*c);
        return rig.state() == State::kDone;
      },
      300s));
  EXPECT_TRUE(script.finished());
  EXPECT_EQ(rig.runtime->machine().stones_placed(), 1U);
  EXPECT_THROW(OperatorScript::parse("when Flying step\n", "bad.script"), drystone::InputError);
}

TEST(RuntimeMock, ScriptWithStandingRulesStepsEveryTransitionAndPicksInSelectOnly) {
  Rig rig(2, drystone::fsm::Mode::kSupervised);
  rig.world.flip_needed.insert("s2");
  OperatorScript script = OperatorScript::parse(
      "start\n"
      "on pending step            # every transition\n"
      "on AwaitFlip flipped       # whenever a stone must be turned over\n"
      "when pending Select pick 1 # only in Select, not at the first pending (Survey)\n",
      "rules.script");
  ASSERT_TRUE(rig.run_until(
      [&] {
        if (auto c = script.next(rig.runtime->machine())) rig.command(*c);
        return rig.state() == State::kDone;
      },
      300s));
  EXPECT_TRUE(script.finished());
  EXPECT_EQ(rig.runtime->machine().stones_placed(), 2U);
  EXPECT_EQ(rig.count_log("\"command\":\"pick 1\",\"accepted\":true"), 1U);
  EXPECT_EQ(rig.count_log("\"command\":\"flipped\",\"accepted\":true"), 1U);
  // Each gated transition got exactly one step: no step was refused or lost.
  EXPECT_EQ(rig.count_log("\"command\":\"step\",\"accepted\":false"), 0U);
  EXPECT_GE(script.rules_fired(), 3U + 5U * 2U + 1U);
  EXPECT_THROW(OperatorScript::parse("on Flying step\n", "bad.script"), drystone::InputError);
}

TEST(RuntimeMock, CleanShutdownCancelsWorkRampsTheArmToRestAndKeepsTheGrip) {
  Rig rig(1);
  rig.command("start");
  ASSERT_TRUE(
      rig.run_until([&] { return rig.state() == State::kPlace && rig.runtime->following(); }));
  for (int i = 0; i < 25; ++i) rig.cycle();  // slewing with the stone
  EXPECT_GT(std::abs(rig.machine.true_velocity()[0]), 0.05);
  rig.runtime->begin_shutdown(rig.t);  // SIGINT
  EXPECT_FALSE(rig.runtime->following());
  ASSERT_TRUE(rig.run_until([&] { return rig.runtime->arm_at_rest(); }, 3s));
  for (int i = 0; i < 25; ++i) rig.cycle();
  for (double v : rig.machine.true_velocity()) EXPECT_NEAR(v, 0.0, 0.01);
  EXPECT_TRUE(rig.machine.grapple().grapple_state().holding);
  EXPECT_EQ(rig.runtime->stats().commands_refused, 0U);  // the ramp respects the rate limits
  EXPECT_EQ(rig.count_log("\"event\":\"shutdown\""), 1U);
}

TEST(RuntimeMockDeathTest, ProgrammerBugCommandsTheSafeStopThenAborts) {
  Rig rig(1);
  // Entering Grasp with the arm still (no survey sweep before it, whose motion would still be
  // dying away): an instant stop is within the joints' deceleration limits, accepted at once.
  rig.gm.no_survey_sweep = true;
  rig.command("start");
  ASSERT_TRUE(rig.run_until([&] { return rig.state() == State::kGrasp; }));
  dh::ManualClock clock(rig.t);
  EXPECT_DEATH(
      {
        install_safe_stop_assertion_handler(*rig.link, clock);
        DRYSTONE_DEMAND(1 + 1 == 3, "arithmetic broke");
      },
      "1 \\+ 1 == 3 \\(arithmetic broke\\); safe stop commanded \\(arm: accepted\\)");
}

TEST(RuntimeMock, EventLogIsOneValidJsonObjectPerLine) {
  Rig rig(2);
  rig.world.flip_needed.insert("s2");
  rig.command("start");
  ASSERT_TRUE(rig.run_until_state(State::kAwaitFlip, 300s));
  rig.command("skip");
  ASSERT_TRUE(rig.run_until_state(State::kDone, 300s));
  ASSERT_GT(rig.log.kept.size(), 20U);
  std::set<std::string> types;
  double last_t = 0.0;
  for (const std::string& line : rig.log.kept) {
    const nlohmann::json j = nlohmann::json::parse(line);  // throws on a malformed line
    ASSERT_TRUE(j.is_object());
    ASSERT_TRUE(j.contains("t") && j.contains("type")) << line;
    EXPECT_GE(j["t"].get<double>(), last_t) << "time never goes back: " << line;
    last_t = j["t"].get<double>();
    types.insert(j["type"].get<std::string>());
  }
  for (const char* t :
       {"runtime", "transition", "work", "alert", "operator", "placement", "exclude", "done"})
    EXPECT_TRUE(types.count(t)) << t;
}
