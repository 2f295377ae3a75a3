# The paper's experiment (Johns et al. 2020, section 4): a straight double-faced dry stone wall,
# 5 m long and 3 m tall with near-vertical faces, built from 40 gneiss boulders of 230-1548 kg
# (mean about 760 kg) that lie loosely spaced around the machine at the start (paper Fig. 3).
# Site frame: ENU, metres; angles in degrees where the key ends in _deg.
name: paper-wall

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
  kind: generated             # generated | directory (directory: DIR, scale: S, count: N)
  count: 40
  seed: 1
  mass_min_kg: 230
  mass_max_kg: 1548
  density_kg_m3: 2700         # gneiss
  # Shape: middle_axis_ratio [0.55, 0.95] and short_axis_ratio [0.38, 0.78] (the defaults, chunky
  # blocks); [0.30, 0.95] and [0.17, 0.40] give the proportions of the 132 real stonepacking3d
  # stones, on which plan places fewer stones (docs/status.md, session 19).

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
