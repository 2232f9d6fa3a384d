name: kinematic_8
description: >
  Eight robots (kinematic model, VFO + APF) start in two rows at the top and bottom of the arena
  and gather into a 2 x 4 formation (0.7 m spacing) whose slots are diagonally across from them:
  the top row's robots take the bottom row's slots, mirrored left to right, and the bottom row's
  the top's, so all eight paths cross the centre, where an obstacle stands, and each other; the
  formation then circles slowly (seed 000: kinematic simulation with 8 robots).  The obstacle's
  APF margin Ro is 0.2 m so that the slots, 0.5 m from the centre, are outside its interaction area.
duration: 120
seed: 8
camera: ideal
plant: kinematic
robots:
  - {id: 1, pose: [-1.500, 1.300, -0.714], controller: vfo_apf, gains: {Ro: 0.2}}
  - {id: 2, pose: [-0.500, 1.300, -1.204], controller: vfo_apf, gains: {Ro: 0.2}}
  - {id: 3, pose: [0.500, 1.300, -1.938], controller: vfo_apf, gains: {Ro: 0.2}}
  - {id: 4, pose: [1.500, 1.300, -2.428], controller: vfo_apf, gains: {Ro: 0.2}}
  - {id: 5, pose: [-1.500, -1.300, 0.714], controller: vfo_apf, gains: {Ro: 0.2}}
  - {id: 6, pose: [-0.500, -1.300, 1.204], controller: vfo_apf, gains: {Ro: 0.2}}
  - {id: 7, pose: [0.500, -1.300, 1.938], controller: vfo_apf, gains: {Ro: 0.2}}
  - {id: 8, pose: [1.500, -1.300, 2.428], controller: vfo_apf, gains: {Ro: 0.2}}
reference:
  kind: circle
  center: [0.0, 0.0]
  radius: 0.1
  period: 50.0
  offsets:
    1: [1.050, -0.350]
    2: [0.350, -0.350]
    3: [-0.350, -0.350]
    4: [-1.050, -0.350]
    5: [1.050, 0.350]
    6: [0.350, 0.350]
    7: [-0.350, 0.350]
    8: [-1.050, 0.350]
obstacles:
  - {center: [0.0, 0.0], radius: 0.08}
