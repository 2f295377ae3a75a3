drystone_add_test(test_functional_firmware_like
  SOURCES test_runtime_mock.cpp test_self_test.cpp test_runtime_can.cpp
  LIBS drystone::firmware_like_runtime nlohmann_json::nlohmann_json
  LABELS "functional;firmware_like")

# relocalize_stone on the simulated VLP-16s: a stone turned over sim-side is found again by
# multi-start ICP on a cabin sweep's returns (the simulator stepped and the cabin commanded over
# CAN by the test, no runtime, no planner); ~10-20 s. Also SimGroundTruth's model frames and
# PlannerGraspMotionService's lift out of a start within a stone's collision margin.
drystone_add_test(test_functional_relocalize_flipped
  SOURCES test_relocalize_flipped.cpp test_sim_ground_truth.cpp
  LIBS drystone::firmware_like drystone::sim drystone::hal
  LABELS "functional;firmware_like")

# `drystone heap-sim` as a lockstep child process against the in-process simulator: the same
# commands give the same states and LiDAR bytes, bit for bit (~10 s). Spawns build/bin/drystone.
drystone_add_test(test_functional_simulated_heap
  SOURCES test_simulated_heap.cpp
  LIBS drystone::firmware_like drystone::sim drystone::hal
  LABELS "functional;firmware_like")
add_dependencies(test_functional_simulated_heap drystone)
