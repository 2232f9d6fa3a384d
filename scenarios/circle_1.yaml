name: circle_1
description: One MTV3 tracking a 1 m circle with the kinematic VFO (ideal camera).
duration: 60
seed: 1
camera: ideal
robots:
  - {id: 1, pose: [0.5, -0.3, 1.0], controller: vfo, gains: {kp: 1.0, ka: 5.0}}
reference: {kind: circle, center: [0.0, 0.0], radius: 1.0, period: 25.0}
