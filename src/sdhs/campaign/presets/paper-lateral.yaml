# A grid of lateral misalignment x closing velocity around the paper's case (0.028 m, 0.1 m/s),
# out past the cone's mouth (radius 0.25 m), to see where capture stops.
name: paper-lateral
description: Lateral misalignment (along y_G) x closing velocity around the paper's docking.
base: paper
set:
  run.duration: 4.0
  run.require_capture: false
method: grid
keys:
  initial.relative.lateral_offset[0]: {linspace: [0.0, 0.3, 7]}
  initial.relative.approach_velocity[0]: {values: [0.05, 0.075, 0.1]}
