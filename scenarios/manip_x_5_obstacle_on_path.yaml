kind: manipulator
name: manip_x_5_obstacle_on_path
description: >-
  Seed 001 Scenario 2 (Tables 3-4) with the obstacle moved onto the leader's straight path (y = 30, halfway to the target): the formation must split round it or stall.
duration: 150
dt: 0.01
robot: {l1: 2.0, b1: 1.0, l2: 1.2, l3: 1.2, eps: [0.2, 0.1, 0.3]}   # Table 4's ℓ0, b0, ℓ1, ℓ2; clearances as Table 2
workspace: [60.0, 50.0]
limits: {v_max: 10.0, phi_max: 1.2217305, w2_max: 1.0, w3_max: 1.0}   # phi_max = 7π/18
robots:   # state: x, y, θ1, θ2, θ3, v, ω1, ω2, ω3 — angles (0, π/3, −2π/3); the first is the leader A_0
  - {id: 0, state: [10, 30, 0.0, 1.0471976, -2.0943951, 2, 0.3, 0.1, 0.1], target: [54.0, 30.0]}
  - {id: 1, state: [15, 35, 0.0, 1.0471976, -2.0943951, 2, 0.3, 0.1, 0.1], ghost: [-7.5, -5.0], target: [59.0, 35.0]}
  - {id: 2, state: [15, 25, 0.0, 1.0471976, -2.0943951, 2, 0.3, 0.1, 0.1], ghost: [-7.5, 5.0], target: [59.0, 25.0]}
  - {id: 3, state: [5, 25, 0.0, 1.0471976, -2.0943951, 2, 0.3, 0.1, 0.1], ghost: [1.5, 5.0], target: [49.0, 25.0]}
  - {id: 4, state: [5, 35, 0.0, 1.0471976, -2.0943951, 2, 0.3, 0.1, 0.1], ghost: [1.5, -5.0], target: [49.0, 35.0]}
final_orientation: [0.0, 0.7853982, -1.5707963]   # (0, π/4, −π/2)
max_distance:   # M_ij, Table 2/4
  "0-1": 8.0
  "0-2": 8.0
  "0-3": 8.0
  "0-4": 8.0
  "1-0": 8.0
  "1-2": 11.0
  "1-3": 15.0
  "1-4": 11.0
  "2-0": 8.0
  "2-1": 11.0
  "2-3": 11.0
  "2-4": 15.0
  "3-0": 8.0
  "3-1": 15.0
  "3-2": 11.0
  "3-4": 11.0
  "4-0": 8.0
  "4-1": 11.0
  "4-2": 15.0
  "4-3": 11.0
heading_error: 0.2
obstacles: [{center: [32.0, 30.0], radius: 2.5}]   # moved from (25, 32) onto the leader's path
ghost_walls: {front: 1.3, side: 2.0, back: 0.7}   # the seed gives no coordinates: three walls per target (front, left, right)
target_radius: 0.25   # the seed gives none
params: {alpha: 0.01, gamma: 0.5, zeta: 1.2, xi: 0.5, beta: 0.1, psi: 0.01, phi: 0.5, sigma: 0.1, delta: 15.0, rho: 1.0}
