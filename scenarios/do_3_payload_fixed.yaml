name: do_3_payload_fixed
description: >
  do_3_payload.yaml with Do's adaptation off (k3 = 0): the estimates stay at the model's values
  while the bodies carry 0.8 kg more, and Coulomb friction, which Do's model has no term for, is
  not compensated either.
duration: 90
seed: 5
camera: ideal
robots:
  - {id: 1, pose: [0.35, 0.0, 0.8], controller: do, payload: 0.8, gains: {k1: 2.0, k3: 0}}
  - {id: 2, pose: [-0.2, 0.5, 0.8], controller: do, payload: 0.8, gains: {k1: 2.0, k3: 0}}
  - {id: 3, pose: [-0.3, -0.45, 0.8], controller: do, payload: 0.8, gains: {k1: 2.0, k3: 0}}
reference:
  kind: lemniscate
  center: [0.0, 0.0]
  a: 1.1
  b: 0.6
  period: 25.0
  offsets: {1: [0.35, 0.0], 2: [-0.2, 0.35], 3: [-0.2, -0.35]}
