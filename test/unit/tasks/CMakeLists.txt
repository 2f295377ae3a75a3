drystone_add_test(test_unit_tasks
  SOURCES test_task_graph.cpp
  LIBS drystone::tasks
  LABELS "unit;tasks")
