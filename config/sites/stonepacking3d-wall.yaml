# The paper-wall site built from the real irregular stones of the stonepacking3d data set
# (132 scanned stones, MIT; see ../shared/data/stones/stonepacking3d/README.md), scaled from
# their scan units to boulder size (about 1.4 x 1.1 x 0.45 m for stone_000). The data set is not in
# this repository: the site file refers to the shared data directory next to it.
# Site frame: ENU, metres; angles in degrees where the key ends in _deg.
name: stonepacking3d-wall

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
  centreline_m: [[5.0, -2.5], [5.0, 2.5]]   # 5 m long, in front of the machine
  height_m: 3.0
  base_width_m: 1.2           # near-vertical faces: 15 cm batter per side over 3 m (3 deg)
  top_width_m: 0.9            # mean 1.05 m: the paper's 40 stones fill 3 m at ~30% voids

machine:
  base_position_m: [0.0, 0.0, 0.0]
  base_yaw_deg: 0.0

inventory:
  kind: directory             # every .ply/.obj in the directory, sorted by name; the first count
  directory: ../../../shared/data/stones/stonepacking3d
  scale: 0.05                 # scan units to metres: 60-700 kg stones
  count: 40
  density_kg_m3: 2700

staging:                      # annular sector around the machine base, away from the wall
  radius_min_m: 3.5
  radius_max_m: 11.0
  angle_min_deg: 55
  angle_max_deg: 305
  min_spacing_m: 0.4          # the paper's stones lie loosely, >= 0.3 m apart
  seed: 3

sensors:
  lidar_range_noise_m: 0.01   # 1-sigma VLP-16 range noise
  pose_noise_position_m: 0.01
  pose_noise_yaw_deg: 0.1
  seed: 11
