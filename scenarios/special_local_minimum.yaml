name: special_local_minimum
description: >
  The seed's special case of overlapping potential fields: three obstacles in a U open towards
  the robot, its set-point straight behind the U's bottom.  The robot drives in between the arms
  (their fields cancel sideways on the centre line) until the three overlapping fields balance the
  attraction: a local minimum of the combined potential, short of the target.  The saddle-point
  perturbation acts there (the repulsion is straight back along e) but the rotated field still
  points into the fields, and the robot stays - the seed's first assumption, collision-free
  planned paths, is what keeps a robot out of such a trap.
duration: 40
seed: 1
camera: ideal
plant: kinematic
robots:
  - {id: 1, pose: [-1.4, 0.05, 0.0], controller: vfo_apf}
reference:
  kind: setpoint
  targets: {1: [1.4, 0.0]}
obstacles:
  - {center: [0.35, 0.0], radius: 0.1}
  - {center: [-0.2, 0.45], radius: 0.1}
  - {center: [-0.2, -0.45], radius: 0.1}
