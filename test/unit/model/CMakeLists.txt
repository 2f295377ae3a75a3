drystone_add_test(test_unit_model
  SOURCES test_mesh_io.cpp test_mesh_checks.cpp test_mass_properties.cpp test_stone_generator.cpp
          test_site.cpp test_point_cloud.cpp test_geometry.cpp test_raycast.cpp
          test_shared_meshes.cpp
  LIBS drystone::model drystone::model_pcl drystone::raycast
  LABELS "unit;model")
