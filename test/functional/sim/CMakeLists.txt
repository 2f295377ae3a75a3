drystone_add_test(test_functional_sim
  SOURCES test_heap_sim_process.cpp
  LIBS drystone::sim nlohmann_json::nlohmann_json
  LABELS "functional;sim")
target_include_directories(test_functional_sim PRIVATE ${PROJECT_SOURCE_DIR}/test/unit/sim)
# The test spawns build/bin/drystone heap-sim: build it first.
add_dependencies(test_functional_sim drystone)
