name: saddle_no_perturbation
description: >
  The saddle point without the seed's perturbation: the head-on swap of crossing.yaml with
  sigma = 0.  On the exact line the repulsion points straight back along each robot's error: an
  equilibrium, but an unstable one (the seed: "saddle point - unstable equilibrium point").  The
  emulated robots' sensor noise (gyro bias and noise, encoder quantisation) breaks the symmetry
  long before they stop: they pass each other anyway, on a side the noise picks (over seeds 0-9:
  robot 1 on its right twice, on its left eight times), where the perturbation of crossing.yaml
  makes both pass on their right every time.
duration: 30
seed: 1
camera: ideal
plant: kinematic
robots:
  - {id: 1, pose: [-1.4, 0.0, 0.0], controller: vfo_apf, gains: {sigma: 0.0}}
  - {id: 2, pose: [1.4, 0.0, 3.141592653589793], controller: vfo_apf, gains: {sigma: 0.0}}
reference:
  kind: setpoint
  targets: {1: [1.4, 0.0], 2: [-1.4, 0.0]}
