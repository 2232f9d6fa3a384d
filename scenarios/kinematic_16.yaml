name: kinematic_16
description: >
  Sixteen robots (kinematic model, VFO + APF) start on an ellipse round the arena and gather into a
  4 x 4 formation (0.7 m spacing) whose slots are across the arena from them (each robot's slot is
  the one nearest to its antipode), so every path runs through the centre, past the obstacle there
  and through the other robots; the formation then circles slowly (seed 000: kinematic simulation
  with 16 robots).  The obstacle's APF margin Ro is 0.2 m so that the slots, 0.5 m from the
  centre, are outside its interaction area.
duration: 120
seed: 8
camera: ideal
plant: kinematic
robots:
  - {id: 1, pose: [1.716, 0.263, -2.989], controller: vfo_apf, gains: {Ro: 0.2}}
  - {id: 2, pose: [1.455, 0.750, -2.666], controller: vfo_apf, gains: {Ro: 0.2}}
  - {id: 3, pose: [0.972, 1.122, -2.285], controller: vfo_apf, gains: {Ro: 0.2}}
  - {id: 4, pose: [0.341, 1.324, -1.823], controller: vfo_apf, gains: {Ro: 0.2}}
  - {id: 5, pose: [-0.341, 1.324, -1.318], controller: vfo_apf, gains: {Ro: 0.2}}
  - {id: 6, pose: [-0.972, 1.122, -0.857], controller: vfo_apf, gains: {Ro: 0.2}}
  - {id: 7, pose: [-1.455, 0.750, -0.476], controller: vfo_apf, gains: {Ro: 0.2}}
  - {id: 8, pose: [-1.716, 0.263, -0.152], controller: vfo_apf, gains: {Ro: 0.2}}
  - {id: 9, pose: [-1.716, -0.263, 0.152], controller: vfo_apf, gains: {Ro: 0.2}}
  - {id: 10, pose: [-1.455, -0.750, 0.476], controller: vfo_apf, gains: {Ro: 0.2}}
  - {id: 11, pose: [-0.972, -1.122, 0.857], controller: vfo_apf, gains: {Ro: 0.2}}
  - {id: 12, pose: [-0.341, -1.324, 1.318], controller: vfo_apf, gains: {Ro: 0.2}}
  - {id: 13, pose: [0.341, -1.324, 1.823], controller: vfo_apf, gains: {Ro: 0.2}}
  - {id: 14, pose: [0.972, -1.122, 2.285], controller: vfo_apf, gains: {Ro: 0.2}}
  - {id: 15, pose: [1.455, -0.750, 2.666], controller: vfo_apf, gains: {Ro: 0.2}}
  - {id: 16, pose: [1.716, -0.263, 2.989], controller: vfo_apf, gains: {Ro: 0.2}}
reference:
  kind: circle
  center: [0.0, 0.0]
  radius: 0.1
  period: 60.0
  offsets:
    1: [-1.050, -0.350]
    2: [-0.350, -0.350]
    3: [-1.050, -1.050]
    4: [-0.350, -1.050]
    5: [0.350, -1.050]
    6: [1.050, -1.050]
    7: [0.350, -0.350]
    8: [1.050, -0.350]
    9: [1.050, 0.350]
    10: [0.350, 0.350]
    11: [1.050, 1.050]
    12: [0.350, 1.050]
    13: [-0.350, 1.050]
    14: [-1.050, 1.050]
    15: [-0.350, 0.350]
    16: [-1.050, 0.350]
obstacles:
  - {center: [0.0, 0.0], radius: 0.08}
