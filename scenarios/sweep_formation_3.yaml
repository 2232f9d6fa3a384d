name: sweep_formation_3
description: >
  The Do vs VFO task (do_3.yaml: three robots, a triangle formation on a 0.8 m circle, the same
  starts), 40 s, the noisy camera, and Bernoulli loss on the pose frames each robot receives: the
  scenario of the shipped robustness sweep (README, Sweeps). lab sweep varies the law
  (--grid controller=vfo_apf,do,heading_pid:HeadingPID) and the loss
  (--grid faults.rules[0].loss=0%,10%,...); import_path finds the user's law of examples/.
duration: 40
seed: 5
camera: noisy
import_path: [../examples/controllers]
robots:
  - {id: 1, pose: [1.2, 0.2, 1.57], controller: vfo_apf}
  - {id: 2, pose: [0.0, 0.6, 3.14], controller: vfo_apf}
  - {id: 3, pose: [0.0, -0.6, 0.0], controller: vfo_apf}
reference:
  kind: circle
  center: [0.0, 0.0]
  radius: 0.8
  period: 25.0
  offsets: {1: [0.35, 0.0], 2: [-0.2, 0.35], 3: [-0.2, -0.35]}
faults:
  rules:
    - {key: "lab/*/poses", loss: 0%}
