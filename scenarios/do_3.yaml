name: do_3
description: >
  Three robots under Do's formation tracking with dynamics (pair potential between robots,
  smooth bounded ψ) in a triangle formation on a circle (seed 000, "Do algorithm").
duration: 60
seed: 5
camera: ideal
robots:
  - {id: 1, pose: [1.2, 0.2, 1.57], controller: do}
  - {id: 2, pose: [0.0, 0.6, 3.14], controller: do}
  - {id: 3, pose: [0.0, -0.6, 0.0], controller: do}
reference:
  kind: circle
  center: [0.0, 0.0]
  radius: 0.8
  period: 25.0
  offsets: {1: [0.35, 0.0], 2: [-0.2, 0.35], 3: [-0.2, -0.35]}
