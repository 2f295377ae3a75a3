drystone_add_test(test_scenario_sim
  SOURCES test_sim_deadman.cpp
  LIBS drystone::sim
  LABELS "scenario;sim")
target_include_directories(test_scenario_sim PRIVATE ${PROJECT_SOURCE_DIR}/test/unit/sim)
