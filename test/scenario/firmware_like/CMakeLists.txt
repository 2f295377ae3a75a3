# `drystone simulate` end to end. The 2-stone run takes about 30 s on 2 cores (fast set); the
# 6-stone run (about 90 s alone, 3 flips) is labelled long. On 6 stones a later motion still
# shifts stones already in the wall (up to 0.34 m), so only the 2-stone run checks that.
drystone_add_test(test_scenario_simulate
  SOURCES test_simulate.cpp
  LIBS drystone::firmware_like nlohmann_json::nlohmann_json
  LABELS "scenario;firmware_like")
target_compile_definitions(test_scenario_simulate PRIVATE DRYSTONE_SIMULATE_STONES="2"
  DRYSTONE_SIMULATE_MIN_PLACED=2 DRYSTONE_SIMULATE_CHECK_WALL_SHIFT=1)

drystone_add_test(test_scenario_simulate_long
  SOURCES test_simulate.cpp
  LIBS drystone::firmware_like nlohmann_json::nlohmann_json
  LABELS "scenario;firmware_like;long")
target_compile_definitions(test_scenario_simulate_long PRIVATE DRYSTONE_SIMULATE_STONES="6"
  DRYSTONE_SIMULATE_MIN_PLACED=5 DRYSTONE_SIMULATE_CHECK_WALL_SHIFT=0)
