# `drystone plan` on 4 paper-wall stones (about 1-2 min on 2 cores): the README's main job, small.
drystone_add_test(test_scenario_plan
  SOURCES test_plan.cpp
  LIBS drystone::firmware_like nlohmann_json::nlohmann_json
  LABELS "scenario;planner")
