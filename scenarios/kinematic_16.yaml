name: kinematic_16
description: >
  Sixteen robots (kinematic VFO + APF) scattered around their slots (up to 0.25 m away, any
  heading) gather into a 4 x 4 formation (0.7 m spacing) that then circles the arena centre
  (seed 000: kinematic simulation with 16 robots).
duration: 60
seed: 16
camera: ideal
robots:
  - {id: 1, pose: [-0.894, -0.938, -0.522], controller: vfo_apf}
  - {id: 2, pose: [-0.225, -1.007, 0.991], controller: vfo_apf}
  - {id: 3, pose: [0.590, -0.873, -3.078], controller: vfo_apf}
  - {id: 4, pose: [1.262, -0.939, -2.250], controller: vfo_apf}
  - {id: 5, pose: [-0.805, -0.462, 1.817], controller: vfo_apf}
  - {id: 6, pose: [-0.003, -0.377, 2.473], controller: vfo_apf}
  - {id: 7, pose: [0.665, -0.522, -2.970], controller: vfo_apf}
  - {id: 8, pose: [1.131, -0.303, -1.280], controller: vfo_apf}
  - {id: 9, pose: [-0.782, 0.461, -1.519], controller: vfo_apf}
  - {id: 10, pose: [-0.072, 0.234, -0.483], controller: vfo_apf}
  - {id: 11, pose: [0.451, 0.162, -1.300], controller: vfo_apf}
  - {id: 12, pose: [1.535, 0.417, 2.090], controller: vfo_apf}
  - {id: 13, pose: [-0.761, 0.900, -1.666], controller: vfo_apf}
  - {id: 14, pose: [-0.037, 1.141, -0.246], controller: vfo_apf}
  - {id: 15, pose: [0.774, 1.126, 1.432], controller: vfo_apf}
  - {id: 16, pose: [1.518, 1.068, -0.053], controller: vfo_apf}
reference:
  kind: circle
  center: [0.0, 0.0]
  radius: 0.25
  period: 40.0
  offsets:
    1: [-1.050, -1.050]
    2: [-0.350, -1.050]
    3: [0.350, -1.050]
    4: [1.050, -1.050]
    5: [-1.050, -0.350]
    6: [-0.350, -0.350]
    7: [0.350, -0.350]
    8: [1.050, -0.350]
    9: [-1.050, 0.350]
    10: [-0.350, 0.350]
    11: [0.350, 0.350]
    12: [1.050, 0.350]
    13: [-1.050, 1.050]
    14: [-0.350, 1.050]
    15: [0.350, 1.050]
    16: [1.050, 1.050]
