name: kinematic_2
description: Two robots (kinematic VFO + APF) in a side-by-side formation on a lemniscate (seed 000, 2 robots).
duration: 60
seed: 2
camera: ideal
robots:
  - {id: 1, pose: [-0.6, -0.8, 0.0], controller: vfo_apf}
  - {id: 2, pose: [0.6, -0.9, 1.57], controller: vfo_apf}
reference:
  kind: lemniscate
  center: [0.0, 0.0]
  a: 1.2
  b: 0.5
  period: 40.0
  offsets: {1: [0.0, 0.35], 2: [0.0, -0.35]}
