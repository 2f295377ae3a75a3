# `drystone simulate` end to end. The 2-stone run takes about 20 s on 2 cores (fast set); the
# 6-stone run is labelled long.
drystone_add_test(test_scenario_simulate
  SOURCES test_simulate.cpp
  LIBS drystone::firmware_like nlohmann_json::nlohmann_json
  LABELS "scenario;firmware_like")
target_compile_definitions(test_scenario_simulate PRIVATE DRYSTONE_SIMULATE_STONES="2")
