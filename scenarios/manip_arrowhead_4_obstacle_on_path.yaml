kind: manipulator
name: manip_arrowhead_4_obstacle_on_path
description: >-
  Seed 001 Scenario 1 (Tables 1-2) with the obstacle moved from (11, 17) onto the leader's straight path (15, 14), across the middle of the arrowhead. M_03 = 5.5 m as in manip_arrowhead_4.
duration: 100
dt: 0.01
robot: {l1: 1.2, b1: 0.7, l2: 0.8, l3: 0.8, eps: [0.2, 0.1, 0.3]}   # Table 2's ℓ0, b0, ℓ1, ℓ2
workspace: [28.0, 28.0]
limits: {v_max: 10.0, phi_max: 1.2217305, w2_max: 1.0, w3_max: 1.0}   # phi_max = 7π/18
robots:   # state: x, y, θ1, θ2, θ3, v, ω1, ω2, ω3 — angles (0, π/3, −2π/3); the first is the leader A_0
  - {id: 0, state: [7, 14, 0.0, 1.0471976, -2.0943951, 3, 0.3, 0.1, 0.1], target: [27.0, 14.0]}
  - {id: 1, state: [3, 17, 0.0, 1.0471976, -2.0943951, 3, 0.3, 0.1, 0.1], ghost: [2.5, -3.0], target: [23.0, 17.0]}
  - {id: 2, state: [3, 14, 0.0, 1.0471976, -2.0943951, 3, 0.3, 0.1, 0.1], ghost: [2.5, 0.0], target: [23.0, 14.0]}
  - {id: 3, state: [3, 11, 0.0, 1.0471976, -2.0943951, 3, 0.3, 0.1, 0.1], ghost: [2.5, 3.0], target: [23.0, 11.0]}
final_orientation: [0.0, 0.7853982, -1.5707963]   # (0, π/4, −π/2)
max_distance:   # M_ij, Table 2/4
  "0-1": 5.5
  "0-2": 4.5
  "0-3": 5.5
  "1-0": 5.5
  "1-2": 3.5
  "1-3": 6.5
  "2-0": 4.5
  "2-1": 3.5
  "2-3": 4.5
  "3-0": 5.5
  "3-1": 6.5
  "3-2": 4.5
heading_error: 0.2
obstacles: [{center: [15.0, 14.0], radius: 2.0}]   # moved from (11, 17) onto the leader's path
ghost_walls: {front: 1.0, side: 1.5, back: 0.5}   # the seed gives no coordinates: three walls per target (front, left, right)
target_radius: 0.25   # the seed gives none
params: {alpha: 0.01, gamma: 0.5, zeta: 1.2, xi: 0.5, beta: 0.1, psi: 0.01, phi: 0.5, sigma: 0.1, delta: 15.0, rho: 1.0}
