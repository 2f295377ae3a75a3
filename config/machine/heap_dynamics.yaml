# Joint dynamics of the HEAP-like machine that URDF cannot express, read together with heap.urdf
# by drystone::model::load_machine_model (model/src/machine_model.cpp). Every joint of joints.hpp
# must appear; unknown keys are rejected.
#
#   max_acceleration  rad/s^2 or m/s^2 (telescope): the planner's and the command checks' rate
#                     limit; the simulator's hydraulic model saturates at it. Chosen so that each
#                     joint reaches its URDF velocity limit in about 0.5-1 s, as valve-controlled
#                     cylinders with a pressure-compensated pump do.
#   time_constant_s   first-order lag from commanded to actual joint velocity (valve + oil
#                     compliance), used by the simulator.
joints:
  cabin_slew:    {max_acceleration: 0.8, time_constant_s: 0.15}
  boom:          {max_acceleration: 0.6, time_constant_s: 0.12}
  dipper:        {max_acceleration: 1.0, time_constant_s: 0.12}
  telescope:     {max_acceleration: 1.2, time_constant_s: 0.10}
  grapple_pitch: {max_acceleration: 2.0, time_constant_s: 0.08}
  grapple_roll:  {max_acceleration: 1.0, time_constant_s: 0.08}
  grapple_yaw:   {max_acceleration: 1.5, time_constant_s: 0.10}
grapple:
  # closing force per jaw = pressure x cylinder area: 35 MPa x 1.7e-3 m^2 ~= 60 kN
  cylinder_area_m2: 0.0017
  max_closing_pressure_pa: 35.0e6
