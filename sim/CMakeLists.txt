# drystone_sim: the simulated HEAP (ODE machine, hydraulic-like arm, gripping grapple, two
# simulated VLP-16s) speaking the real CAN (hal/dbc/heap.dbc) and VLP-16 packet bytes, plus the
# `drystone heap-sim` subcommand (add_heap_sim_command). Also holds the VLP-16 packet codec the
# controller side decodes with (it moves to hal/ once hal is settled).
drystone_add_library(sim
  SOURCES
    src/heap_sim_command.cpp
    src/heap_simulator.cpp
    src/hydraulic_arm.cpp
    src/simulated_vlp16.cpp
    src/vlp16.cpp
  PUBLIC_DEPS drystone::model drystone::physics drystone::hal drystone::raycast CLI11::CLI11
  PRIVATE_DEPS spdlog::spdlog nlohmann_json::nlohmann_json)

# drystone_sim_recording: drives the simulated HEAP to record the in-grapple scan sequence of a
# held stone for perception::reconstruct_held_stone (spin_recorder.hpp). A separate library so
# that drystone_sim (and heap-sim) does not link PCL through perception.
drystone_add_library(sim_recording
  SOURCES src/spin_recorder.cpp
  PUBLIC_DEPS drystone::sim drystone::perception)
