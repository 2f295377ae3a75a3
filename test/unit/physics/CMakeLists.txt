drystone_add_test(test_unit_physics
  SOURCES test_world.cpp test_settle.cpp test_contact_manifold.cpp test_terrain_contact.cpp
  LIBS drystone::physics
  LABELS "unit;physics")
# The manifold test reaches into the library's internal header.
target_include_directories(test_unit_physics PRIVATE ${PROJECT_SOURCE_DIR}/physics/src)
