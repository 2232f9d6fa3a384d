name: do_3_payload
description: >
  Do's adaptation at work: three robots each carry a 0.8 kg payload (the true body is 0.8 kg, 59 %, heavier
  than the model Do's estimates start from) in a triangle formation on a lemniscate with a 25 s
  period (accelerations that excite the mass).  The mass estimate leaves the model's value at
  once, overshoots the true one in the first seconds and ends 12 % below it; tracking with
  adaptation against do_3_payload_fixed.yaml (the same run with the adaptation gain k3 = 0)
  shows what adaptation buys.
duration: 90
seed: 5
camera: ideal
robots:
  - {id: 1, pose: [0.35, 0.0, 0.8], controller: do, payload: 0.8, gains: {k1: 2.0, k3: 50}}
  - {id: 2, pose: [-0.2, 0.5, 0.8], controller: do, payload: 0.8, gains: {k1: 2.0, k3: 50}}
  - {id: 3, pose: [-0.3, -0.45, 0.8], controller: do, payload: 0.8, gains: {k1: 2.0, k3: 50}}
reference:
  kind: lemniscate
  center: [0.0, 0.0]
  a: 1.1
  b: 0.6
  period: 25.0
  offsets: {1: [0.35, 0.0], 2: [-0.2, 0.35], 3: [-0.2, -0.35]}
