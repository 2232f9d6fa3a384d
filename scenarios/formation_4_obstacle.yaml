name: formation_4_obstacle
description: >
  The demo: four robots in a square formation (0.7 m side) track a lemniscate whose right lobe
  loops around a static obstacle (VFO + APF).  The planned paths keep 0.34 m from the obstacle's
  centre (outside its collision radius, inside its interaction radius, the seed's assumption), so
  the robots are deflected round it and rejoin their slots.
duration: 80
seed: 6
camera: ideal
robots:
  - {id: 1, pose: [-0.35, -0.35, 0.86], controller: vfo_apf}
  - {id: 2, pose: [0.35, -0.35, 0.86], controller: vfo_apf}
  - {id: 3, pose: [-0.35, 0.35, 0.86], controller: vfo_apf}
  - {id: 4, pose: [0.35, 0.35, 0.86], controller: vfo_apf}
reference:
  kind: lemniscate
  center: [0.0, 0.0]
  a: 1.3
  b: 0.75
  period: 70.0
  offsets: {1: [-0.35, -0.35], 2: [0.35, -0.35], 3: [-0.35, 0.35], 4: [0.35, 0.35]}
obstacles:
  - {center: [1.26, 0.0], radius: 0.1}
