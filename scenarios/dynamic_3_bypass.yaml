name: dynamic_3_bypass
description: >
  Three robots with the dynamic model must bypass each other: each starts on the far side of the
  arena from its slot of a column formation moving along a line, so robots 1 and 3 cross paths
  head-on and robot 2 crosses both (seed 000: dynamic model, 3 robots, bypassing).
duration: 50
seed: 4
camera: ideal
robots:
  - {id: 1, pose: [-1.2, -0.8, 1.57], controller: vfo_dyn}
  - {id: 2, pose: [-1.5, 0.0, 0.0], controller: vfo_dyn}
  - {id: 3, pose: [-1.2, 0.8, -1.57], controller: vfo_dyn}
reference:
  kind: line
  start: [-1.2, 0.0]
  heading: 0.0
  speed: 0.05
  offsets: {1: [0.0, 0.7], 2: [0.6, 0.0], 3: [0.0, -0.7]}
