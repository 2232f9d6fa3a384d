name: kinematic_8
description: >
  Eight robots (kinematic VFO + APF) gather from two staggered rows into a 2 x 4 formation
  that circles the arena centre (seed 000: kinematic simulation with 8 robots).
duration: 75
seed: 8
camera: ideal
robots:
  - {id: 1, pose: [-1.600, 1.080, -1.717], controller: vfo_apf}
  - {id: 2, pose: [-1.150, -1.080, 2.905], controller: vfo_apf}
  - {id: 3, pose: [-0.700, 1.080, -2.348], controller: vfo_apf}
  - {id: 4, pose: [-0.250, -1.080, 1.287], controller: vfo_apf}
  - {id: 5, pose: [0.200, 1.080, -2.606], controller: vfo_apf}
  - {id: 6, pose: [0.650, -1.080, -1.587], controller: vfo_apf}
  - {id: 7, pose: [1.100, 1.080, 3.136], controller: vfo_apf}
  - {id: 8, pose: [1.550, -1.080, -1.826], controller: vfo_apf}
reference:
  kind: circle
  center: [0.0, 0.0]
  radius: 0.4
  period: 50.0
  offsets:
    1: [-0.930, -0.310]
    2: [-0.310, -0.310]
    3: [0.310, -0.310]
    4: [0.930, -0.310]
    5: [-0.930, 0.310]
    6: [-0.310, 0.310]
    7: [0.310, 0.310]
    8: [0.930, 0.310]
