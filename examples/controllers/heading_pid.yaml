name: user_heading_pid
description: >
  Two robots track a circle side by side (0.5 m apart), with the user's PID heading tracker
  (examples/controllers/heading_pid.py).
duration: 40
seed: 4
robots:
  - {id: 1, pose: [1.0, -0.3, 1.57], controller: {use: "heading_pid:HeadingPID", params: {kp: 4.0, ki: 0.5}}}
  - {id: 2, pose: [0.5, -0.3, 1.57], controller: {use: "heading_pid:HeadingPID", params: {kp: 4.0, ki: 0.5}}}
reference:
  kind: circle
  radius: 0.8
  period: 40
  offsets: {1: [0.25, 0.0], 2: [-0.25, 0.0]}
