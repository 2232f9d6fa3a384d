name: dynamic_3_simple
description: >
  Three robots with the dynamic model (VFO with dynamics: linearizing torque control) in a
  triangle formation on a circle, starting near their slots (seed 000: dynamic model, 3 robots,
  simple case).
duration: 60
seed: 3
camera: ideal
robots:
  - {id: 1, pose: [0.9, 0.0, 1.57], controller: vfo_dyn}
  - {id: 2, pose: [0.2, 0.3, 1.57], controller: vfo_dyn}
  - {id: 3, pose: [0.2, -0.5, 1.57], controller: vfo_dyn}
reference:
  kind: circle
  center: [-0.2, 0.0]
  radius: 0.7
  period: 40.0
  offsets: {1: [0.4, 0.0], 2: [-0.3, 0.35], 3: [-0.3, -0.35]}
