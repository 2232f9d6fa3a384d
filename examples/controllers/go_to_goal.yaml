name: user_go_to_goal
description: >
  Four robots swap corners through the centre, past an obstacle, each with the user's go-to-goal
  law made safe by barrier certificates (examples/controllers/go_to_goal.py).
duration: 30
seed: 3
robots:
  - {id: 1, pose: [-1.2, -1.0, 0.7], controller: {use: "go_to_goal:GoToGoal", params: {k: 1.0, safety: 0.3}}}
  - {id: 2, pose: [1.2, -1.0, 2.4], controller: {use: "go_to_goal:GoToGoal", params: {k: 1.0, safety: 0.3}}}
  - {id: 3, pose: [1.2, 1.0, -2.4], controller: {use: "go_to_goal:GoToGoal", params: {k: 1.0, safety: 0.3}}}
  - {id: 4, pose: [-1.2, 1.0, -0.7], controller: {use: "go_to_goal:GoToGoal", params: {k: 1.0, safety: 0.3}}}
reference:
  kind: setpoint
  targets: {1: [1.2, 1.0], 2: [-1.2, 1.0], 3: [-1.2, -1.0], 4: [1.2, -1.0]}
obstacles:
  - {center: [0.0, 0.0], radius: 0.12}
