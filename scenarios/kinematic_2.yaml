name: kinematic_2
description: >
  Two robots (kinematic model, VFO + APF) in a side-by-side formation (0.7 m apart) on a
  lemniscate; each starts on the other's side of the formation, so their paths to their slots
  cross (seed 000: kinematic simulation with 2 robots).
duration: 60
seed: 2
camera: ideal
plant: kinematic
robots:
  - {id: 1, pose: [0.3, -0.9, 1.57], controller: vfo_apf}
  - {id: 2, pose: [-0.3, 0.9, -1.57], controller: vfo_apf}
reference:
  kind: lemniscate
  center: [0.0, 0.0]
  a: 1.2
  b: 0.5
  period: 40.0
  offsets: {1: [0.0, 0.35], 2: [0.0, -0.35]}
