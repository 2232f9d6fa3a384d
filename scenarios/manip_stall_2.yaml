kind: manipulator
name: manip_stall_2
description: >-
  The smallest stall: Scenario 1's robots and parameters, two of them, with an obstacle on the follower's ghost target. The swarm comes to rest with L > 0 and the follower short of its target, held by the obstacle's barrier: lab sim and lab status report it as a stall, with the terms of (14) that hold it.
duration: 40
dt: 0.01
robot: {l1: 1.2, b1: 0.7, l2: 0.8, l3: 0.8, eps: [0.2, 0.1, 0.3]}   # Table 2's ℓ0, b0, ℓ1, ℓ2
workspace: [28.0, 28.0]
limits: {v_max: 10.0, phi_max: 1.2217305, w2_max: 1.0, w3_max: 1.0}   # phi_max = 7π/18
robots:   # state: x, y, θ1, θ2, θ3, v, ω1, ω2, ω3; the first is the leader A_0
  - {id: 0, state: [18, 14, 0.0, 1.0471976, -2.0943951, 0.5, 0.0, 0.0, 0.0], target: [27.0, 14.0]}
  - {id: 1, state: [14, 17, 0.0, 1.0471976, -2.0943951, 0.5, 0.0, 0.0, 0.0], ghost: [2.5, -3.0], target: [23.0, 17.0]}
final_orientation: [0.0, 0.7853982, -1.5707963]   # (0, π/4, −π/2)
max_distance: {"0-1": 6.5, "1-0": 6.5}
heading_error: 0.2
obstacles: [{center: [22.77, 17.0], radius: 0.8}]   # on the follower's final ghost target
ghost_walls: {front: 1.0, side: 1.5, back: 0.5}
target_radius: 0.25
params: {alpha: 0.01, gamma: 0.5, zeta: 1.2, xi: 0.5, beta: 0.1, psi: 0.01, phi: 0.5, sigma: 0.1, delta: 15.0, rho: 1.0}
