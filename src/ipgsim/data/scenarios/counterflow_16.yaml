name: counterflow_16
description: sixteen agents in four rows 2 m apart; in each row two walk east and two west, so every agent passes two oncoming agents while its neighbours in the rows beside it do the same (s = 1.2 m)
ts: 0.1
horizon: 40
time_limit: 15.0
world:
  boundary: [-7.0, -5.0, 7.0, 5.0]
perception: {enabled: true, sensing_range: 1.5, front_range: .inf, occlusion: true}
agent_defaults: {radius: 0.4, planner: ipg}
agents:
  - {start: [-4.5, -3.25, 0.0, 0.0], goal: [1.5, -3.25, 0.0, 0.0], safety: 1.2}
  - {start: [-1.5, -3.25, 0.0, 0.0], goal: [4.5, -3.25, 0.0, 0.0], safety: 1.2}
  - {start: [1.5, -2.75, 3.141593, 0.0], goal: [-4.5, -2.75, 3.141593, 0.0], safety: 1.2}
  - {start: [4.5, -2.75, 3.141593, 0.0], goal: [-1.5, -2.75, 3.141593, 0.0], safety: 1.2}
  - {start: [-4.5, -0.75, 0.0, 0.0], goal: [1.5, -0.75, 0.0, 0.0], safety: 1.2}
  - {start: [-1.5, -0.75, 0.0, 0.0], goal: [4.5, -0.75, 0.0, 0.0], safety: 1.2}
  - {start: [1.5, -1.25, 3.141593, 0.0], goal: [-4.5, -1.25, 3.141593, 0.0], safety: 1.2}
  - {start: [4.5, -1.25, 3.141593, 0.0], goal: [-1.5, -1.25, 3.141593, 0.0], safety: 1.2}
  - {start: [-4.5, 0.75, 0.0, 0.0], goal: [1.5, 0.75, 0.0, 0.0], safety: 1.2}
  - {start: [-1.5, 0.75, 0.0, 0.0], goal: [4.5, 0.75, 0.0, 0.0], safety: 1.2}
  - {start: [1.5, 1.25, 3.141593, 0.0], goal: [-4.5, 1.25, 3.141593, 0.0], safety: 1.2}
  - {start: [4.5, 1.25, 3.141593, 0.0], goal: [-1.5, 1.25, 3.141593, 0.0], safety: 1.2}
  - {start: [-4.5, 3.25, 0.0, 0.0], goal: [1.5, 3.25, 0.0, 0.0], safety: 1.2}
  - {start: [-1.5, 3.25, 0.0, 0.0], goal: [4.5, 3.25, 0.0, 0.0], safety: 1.2}
  - {start: [1.5, 2.75, 3.141593, 0.0], goal: [-4.5, 2.75, 3.141593, 0.0], safety: 1.2}
  - {start: [4.5, 2.75, 3.141593, 0.0], goal: [-1.5, 2.75, 3.141593, 0.0], safety: 1.2}
