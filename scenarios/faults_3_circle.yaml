name: faults_3_circle
description: >
  The fault-injection scenario: three robots in a line formation (0.5 m apart) on a circle of
  0.7 m radius, each starting 8 cm off its slot, so every run shows convergence, then tracking.
  VFO with APF; the camera (ideal in CI: ground truth through the localizer's pipeline) is the
  only position source.
duration: 40
seed: 3
camera: ideal
robots:
  - {id: 1, pose: [0.2, -0.08, 1.57], controller: vfo_apf}
  - {id: 2, pose: [0.7, -0.08, 1.57], controller: vfo_apf}
  - {id: 3, pose: [1.2, -0.08, 1.57], controller: vfo_apf}
reference:
  kind: circle
  center: [0.0, 0.0]
  radius: 0.7
  period: 30.0
  offsets: {1: [-0.5, 0.0], 2: [0.0, 0.0], 3: [0.5, 0.0]}
