name: circle_swap_8
description: eight agents on a circle of radius 4 m swap to their antipodes in the open (s = 1.2 m)
ts: 0.1
horizon: 40
time_limit: 22.0
world:
  boundary: [-6.5, -6.5, 6.5, 6.5]
perception: {enabled: true, sensing_range: 1.5, front_range: .inf, occlusion: true}
agent_defaults: {radius: 0.4, planner: ipg}
agents:
  - {start: [4.0, 0.0, -3.141593, 0.0], goal: [-4.0, 0.0, -3.141593, 0.0], safety: 1.2}
  - {start: [2.8284, 2.8284, -2.356194, 0.0], goal: [-2.8284, -2.8284, -2.356194, 0.0], safety: 1.2}
  - {start: [0.0, 4.0, -1.570796, 0.0], goal: [0.0, -4.0, -1.570796, 0.0], safety: 1.2}
  - {start: [-2.8284, 2.8284, -0.785398, 0.0], goal: [2.8284, -2.8284, -0.785398, 0.0], safety: 1.2}
  - {start: [-4.0, 0.0, 0.0, 0.0], goal: [4.0, 0.0, 0.0, 0.0], safety: 1.2}
  - {start: [-2.8284, -2.8284, 0.785398, 0.0], goal: [2.8284, 2.8284, 0.785398, 0.0], safety: 1.2}
  - {start: [0.0, -4.0, 1.570796, 0.0], goal: [0.0, 4.0, 1.570796, 0.0], safety: 1.2}
  - {start: [2.8284, -2.8284, 2.356194, 0.0], goal: [-2.8284, 2.8284, 2.356194, 0.0], safety: 1.2}
