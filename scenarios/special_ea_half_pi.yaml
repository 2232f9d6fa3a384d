name: special_ea_half_pi
description: >
  The seed's special case e_a = ±π/2: a robot starts inside an obstacle's APF area with its
  convergence vector h (the pull to its set-point, 2.2 m to the right, bent down by the
  obstacle's repulsion) at right angles to its heading: θ_a = -46.8°, θ = 43.2°, e_a = -90°, so
  u_v = |h| cos e_a would be 0.  Inside the ±8° band the seed's perturbation turns θ_a towards
  the heading (up to 15°): the robot moves off at once, forward, while it turns, instead of
  turning on the spot.
duration: 15
seed: 1
camera: ideal
plant: kinematic
robots:
  - {id: 1, pose: [-1.0, 0.0, 0.7536], controller: vfo_apf}
reference:
  kind: setpoint
  targets: {1: [1.2, 0.0]}
obstacles:
  - {center: [-1.0, 0.46], radius: 0.1}
