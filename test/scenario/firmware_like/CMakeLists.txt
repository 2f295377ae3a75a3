# `drystone simulate` end to end (Digitize's spin scans and reconstructions, in-grapple ICP, the
# wall rescan and the turned stones' multi-start ICP on the simulated VLP-16s). The 6-stone run
# takes about 6 min on 2 cores (fast set, the CI's small variant; 1468 s of machine time in
# session 21, 6 of 6 placed; session 23: 5 of 6 in 1308 s, one stone turned three times and
# left out; session 24, flips asked for the facet a stone rests on: 6 of 6 in 1361 s; session
# 29, the simulator on the planner's rigid ground: 5 of 6 in 1414 s, 223 s of wall clock, one
# stone with no grasp at its pick pose left out; session 33, with plan's wall-building settings
# and a 6 cm transit margin: 5 of 6, 377 s of wall clock sharing the cores, one stone whose
# set-down met an obstacle left out); the 12-stone run is labelled long. Both
# check that no stone in the wall shifts by 5 cm or more, that no motion moved a stone nobody
# handled and that every turned stone was found again within 5 cm / 5 deg.
drystone_add_test(test_scenario_simulate
  SOURCES test_simulate.cpp
  LIBS drystone::firmware_like nlohmann_json::nlohmann_json
  LABELS "scenario;firmware_like")
target_compile_definitions(test_scenario_simulate PRIVATE DRYSTONE_SIMULATE_STONES="6"
  DRYSTONE_SIMULATE_MIN_PLACED=5 DRYSTONE_SIMULATE_CHECK_WALL_SHIFT=1)

# 12 stones, 7 required: 8 placed with the simulator's meshes (session 7); with the spin-scan
# reconstructions 6 (session 8, then the placement planner found nothing stable), 9 since the
# planner reconciles the as-built model in physics (session 9), 10 in session 10 (reconstruction
# volumes now within -4.6 to +0.7 %), 11 in session 12, 10 in session 13, 9 in session 14. It
# failed all the same until session 23: session 14's run shifted two wall stones by 8.7 and 10 cm
# (a carry that hit one before its guard stopped it, and a grasp approach), dragged a released
# stone 26 cm on the retreat and reconstructed one stone 13 % short (see docs/status.md). Session 20: 11 placed, one
# held 2.6 cm off its target rolled 1.17 m off the wall; session 21, with the controller's
# robustness shift at 3 cm: 7 placed, none moved after its release, wall shift 3.2 cm, but a
# carry that met an obstacle pushed a wall stone 2.9 cm (machine_pushes not empty). Session 23
# (put-backs raised clear of the ground, the sweep after a turn aimed at the flip request): PASSES,
# 9 placed, no push, wall shift 1.1 cm, 8 of 8 turned stones found, 2604 s simulated, 13 min.
# Session 24 (flips onto resting facets, the wall rescan gated by the rays): 10 placed, no push,
# wall shift 0.7 cm, release error at most 4.3 cm, 5 of 5 turned stones found, 2775 s.
# Session 25 (the reconciliation settles the wall again against the stones it holds): PASSES,
# 11 placed, inventory used, no push, wall shift 1.8 cm, 2733 s simulated, 11 min. Session 29
# (the simulator on the planner's rigid ground): first 11 placed but one put-back located 9 deg
# off and later let go 6 cm high on a neighbour (it fell off the wall, 0.73 m); with the
# blocked set-down re-planned and the put-back's set-down pose kept over a poor fit: PASSES,
# 10 placed, one set aside, no push, wall shift 2.4 cm, 2646 s simulated, 495 s wall clock.
# Session 33 (plan's wall-building settings): 10 placed, but a grasp's transit passed 2-5 cm
# from a turned loose stone and pushed it 2.8 cm; with the transit 6 cm clear where it can be:
# PASSES, 11 placed, no push, wall shift 1.0 cm, 2673 s simulated, 748 s wall clock.
drystone_add_test(test_scenario_simulate_long
  SOURCES test_simulate.cpp
  LIBS drystone::firmware_like nlohmann_json::nlohmann_json
  LABELS "scenario;firmware_like;long")
target_compile_definitions(test_scenario_simulate_long PRIVATE DRYSTONE_SIMULATE_STONES="12"
  DRYSTONE_SIMULATE_MIN_PLACED=7 DRYSTONE_SIMULATE_CHECK_WALL_SHIFT=1)

# The paper's whole site, 40 stones: issue 7's end-to-end target (at least 36 placed, no
# collision, no wall stone shifted). It FAILS today: with the simulator's meshes (session 7,
# 80a489a, 25 min on 2 cores) 17 placed before the placement planner found nothing stable; with
# Digitize's spin scans and reconstructions (session 8, d6dce34, 31 min) 39 of 40 reconstructed
# and 4 placed; session 9 (as-built reconciliation) 7 placed, then every grasp was refused at its
# start (the jaws within the margin of the 7th stone); session 10 (lift before the rescan sweep)
# 20 placed, then "limits: grapple_pitch" refused every grasp (fixed since); final wall not
# stable; session 21: 0 placed, Digitize stuck at the 11th stone's put-back (the held stone met
# the ground outside the guarded set-down, 22 safe stops); session 23 (e1539ac, put-backs
# raised): 28 placed in 7879 s simulated, then nothing stable; 5 turned stones lost, 14 machine
# pushes, stones released up to 0.84 m off rolled up to 3.2 m; session 24 (the rescan gated by
# the rays, flips onto resting facets; stones that left their place no longer counted): 19
# placed, 12 in place, 17 of 17 turned stones found, then a release the opening jaws pushed
# brought three stones down; with the rest of session 24: 14 placed, all in place, stable, then
# all_unstable in the planner's physics; see docs/status.md.
drystone_add_test(test_scenario_simulate_40
  SOURCES test_simulate.cpp
  LIBS drystone::firmware_like nlohmann_json::nlohmann_json
  LABELS "scenario;firmware_like;long")
target_compile_definitions(test_scenario_simulate_40 PRIVATE DRYSTONE_SIMULATE_STONES="40"
  DRYSTONE_SIMULATE_MIN_PLACED=36 DRYSTONE_SIMULATE_CHECK_WALL_SHIFT=1)

# Supervised: a scripted operator steps through every transition of a 2-stone build and picks
# the second-best solution once.
drystone_add_test(test_scenario_simulate_supervised
  SOURCES test_simulate_supervised.cpp
  LIBS drystone::firmware_like nlohmann_json::nlohmann_json
  LABELS "scenario;firmware_like")

# The simulate runs (except the supervised one, --can inproc) start build/bin/drystone heap-sim.
add_dependencies(test_scenario_simulate drystone)
add_dependencies(test_scenario_simulate_long drystone)
add_dependencies(test_scenario_simulate_40 drystone)
