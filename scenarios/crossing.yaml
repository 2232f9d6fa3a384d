name: crossing
description: >
  Two robots swap places head-on (set-point regulation with VFO + APF): on the exact line the
  repulsion points straight back along the error, a saddle point; the seed's perturbation makes
  them pass each other on their right.
duration: 40
seed: 1
camera: ideal
plant: kinematic
robots:
  - {id: 1, pose: [-1.4, 0.0, 0.0], controller: vfo_apf}
  - {id: 2, pose: [1.4, 0.0, 3.141592653589793], controller: vfo_apf}
reference:
  kind: setpoint
  targets: {1: [1.4, 0.0], 2: [-1.4, 0.0]}
