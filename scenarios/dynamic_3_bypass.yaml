name: dynamic_3_bypass
description: >
  Three robots with the dynamic model (VFO with dynamics) must bypass each other: a column
  formation (0.6 m apart) moves along a line, and the first and last robots start in each other's
  slots, facing each other, with the middle robot at its own slot between them, so the outer two
  must pass the middle one and each other head-on (seed 000: dynamic model, 3 robots, bypassing).
duration: 60
seed: 4
camera: ideal
robots:
  - {id: 1, pose: [-1.6, 0.03, 0.0], controller: vfo_dyn}
  - {id: 2, pose: [-1.0, 0.0, 0.0], controller: vfo_dyn}
  - {id: 3, pose: [-0.4, -0.03, 3.1416], controller: vfo_dyn}
reference:
  kind: line
  start: [-1.0, 0.0]
  heading: 0.0
  speed: 0.03
  offsets: {1: [0.6, 0.0], 2: [0.0, 0.0], 3: [-0.6, 0.0]}
