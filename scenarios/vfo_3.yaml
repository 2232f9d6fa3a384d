name: vfo_3
description: >
  The task of do_3.yaml (three robots, triangle formation on a 0.8 m circle, the same starts)
  under VFO with dynamics instead of Do's algorithm: the slides' Do vs VFO comparison.
duration: 60
seed: 5
camera: ideal
robots:
  - {id: 1, pose: [1.2, 0.2, 1.57], controller: vfo_dyn}
  - {id: 2, pose: [0.0, 0.6, 3.14], controller: vfo_dyn}
  - {id: 3, pose: [0.0, -0.6, 0.0], controller: vfo_dyn}
reference:
  kind: circle
  center: [0.0, 0.0]
  radius: 0.8
  period: 25.0
  offsets: {1: [0.35, 0.0], 2: [-0.2, 0.35], 3: [-0.2, -0.35]}
