# A curved double-faced wall: the paper-wall's section (3 m high, 1.2 m base, 0.9 m top) along a
# polyline arc of about 5.2 m (radius 5 m around the machine, 60 degrees), for checking that
# the planner follows a non-straight target.
# Site frame: ENU, metres; angles in degrees where the key ends in _deg.
name: curved-wall

terrain:
  kind: flat                  # flat (with roughness) | mesh (file: a surface mesh, PLY/OBJ)
  center_m: [0.0, 0.0]
  size_m: [26.0, 26.0]
  cell_size_m: 0.1
  roughness_m: 0.015          # std. dev. of the ground heights (a graded site)
  roughness_wavelength_m: 2.0
  seed: 7

wall:
  kind: parametric            # parametric | mesh (face_files: [left.ply, right.ply], height_m)
  centreline_m: [[4.901, -2.497], [5.231, -1.7], [5.432, -0.86], [5.5, 0.0], [5.432, 0.86], [5.231, 1.7], [4.901, 2.497]]   # arc, radius 5.5 m, -27..27 deg
  height_m: 3.0
  base_width_m: 1.2           # near-vertical faces: 15 cm batter per side over 3 m (3 deg)
  top_width_m: 0.9            # mean 1.05 m: the paper's 40 stones fill 3 m at ~30% voids

machine:
  base_position_m: [0.0, 0.0, 0.0]
  base_yaw_deg: 0.0

inventory:
  kind: generated             # generated | directory (directory: DIR, scale: S, count: N)
  count: 40
  seed: 1
  mass_min_kg: 230
  mass_max_kg: 1548
  density_kg_m3: 2700         # gneiss

staging:                      # annular sector around the machine base, away from the wall
  radius_min_m: 3.5
  radius_max_m: 11.0
  angle_min_deg: 60
  angle_max_deg: 300
  min_spacing_m: 0.4          # the paper's stones lie loosely, >= 0.3 m apart
  seed: 3

sensors:
  lidar_range_noise_m: 0.01   # 1-sigma VLP-16 range noise
  pose_noise_position_m: 0.01
  pose_noise_yaw_deg: 0.1
  seed: 11
