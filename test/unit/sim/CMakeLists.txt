drystone_add_test(test_unit_sim
  SOURCES test_vlp16.cpp test_hydraulic_arm.cpp test_heap_simulator.cpp
  LIBS drystone::sim
  LABELS "unit;sim")
# The in-grapple spin recording on the simulated machine, reconstructed by perception (long: a
# minute of simulated time with both LiDARs).
drystone_add_test(test_unit_sim_spin
  SOURCES test_spin_recorder.cpp
  LIBS drystone::sim_recording drystone::perception_testing
  LABELS "unit;sim;long")
