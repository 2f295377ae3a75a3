# Planner unit tests. Each executable is self-contained (its own sources and helpers).

# Wall metrics (measure_wall, check_stability), the face-capacity bound and the build-directory
# writers.
drystone_add_test(test_unit_planner_metrics
  SOURCES test_wall_metrics.cpp test_face_capacity.cpp test_build_outputs.cpp
  LIBS drystone::planner nlohmann_json::nlohmann_json
  LABELS "unit;planner")

# The geometric planner: VSA, stone edges, search space and rim path, heuristics, scoring.
drystone_add_test(test_unit_planner_geometric
  SOURCES test_vsa_and_attributes.cpp test_search_space.cpp test_placement_planner.cpp
    test_build_search.cpp
    test_planner_settings_yaml.cpp
  LIBS drystone::planner
  LABELS "unit;planner")

# Grasp and motion planning (issue 6): IK, grasps, OMPL motions; the 100-scene and paper-wall
# runs are in the long set.
drystone_add_test(test_unit_planner_grasp_motion
  SOURCES test_kinematics.cpp test_grasp_planner.cpp test_motion_planner.cpp
  LIBS drystone::planner Threads::Threads
  LABELS "unit;planner")

drystone_add_test(test_unit_planner_grasp_motion_long
  SOURCES test_grasp_motion_long.cpp
  LIBS drystone::planner
  LABELS "unit;planner;long")
