# Monte Carlo over the IDSS initial contact conditions (IDSS IDD, Table 3.3.1.1-2, all limits at
# once, at first contact) on the paper's mechanism and masses, with the IDSS soft-capture load
# limits as pass/fail criteria. Radial limits are split over the two axes so that no sample
# exceeds them: lateral misalignment 0.10 m -> +-0.0707 m per axis, lateral velocity
# 0.04 m/s -> +-0.0283 m/s, pitch/yaw misalignment 4 deg -> +-2.83 deg, pitch/yaw rate
# 0.2 deg/s -> +-0.141 deg/s. `edges: true` draws the uniform keys from the arcsine law, which
# puts the most cases at the range ends (docking-device practice).
name: idss
description: IDSS initial contact conditions, Monte Carlo with edge weighting, paper mechanism; IDSS soft-capture loads as criteria.
base: paper
set:
  run.duration: 12.0
  run.require_capture: false
method: monte_carlo
monte_carlo: {n: 200, seed: 1, edges: true}
keys:
  initial.relative.approach_velocity[0]: {dist: uniform, low: 0.05, high: 0.10}        # axial closing (m/s)
  initial.relative.approach_velocity[1]: {dist: uniform, low: -0.0283, high: 0.0283}   # lateral (m/s)
  initial.relative.approach_velocity[2]: {dist: uniform, low: -0.0283, high: 0.0283}
  initial.relative.angular_velocity[0]: {dist: uniform, low: -0.00349, high: 0.00349}  # roll rate (rad/s)
  initial.relative.angular_velocity[1]: {dist: uniform, low: -0.00247, high: 0.00247}  # pitch/yaw rate (rad/s)
  initial.relative.angular_velocity[2]: {dist: uniform, low: -0.00247, high: 0.00247}
  initial.relative.lateral_offset[0]: {dist: uniform, low: -0.0707, high: 0.0707}      # lateral misalignment (m)
  initial.relative.lateral_offset[1]: {dist: uniform, low: -0.0707, high: 0.0707}
  initial.relative.cardan[0]: {dist: uniform, low: -0.0698, high: 0.0698}              # roll misalignment (rad)
  initial.relative.cardan[1]: {dist: uniform, low: -0.0494, high: 0.0494}              # pitch/yaw misalignment (rad)
  initial.relative.cardan[2]: {dist: uniform, low: -0.0494, high: 0.0494}
criteria:
  compression: {quantity: compression_N, max: 6500, above: 3500, for_s: 0.1}
  tension: {quantity: tension_N, max: 3900}
  shear: {quantity: shear_N, max: 3200}
  bending: {quantity: bending_Nm, max: 2800}
  torsion: {quantity: torsion_Nm, max: 1500}
