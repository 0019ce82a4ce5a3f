name: open_area
description: three agents with safety parameters 0.8, 1.6 and 2.4 m swap places in the open
ts: 0.1
horizon: 40
time_limit: 15.0
world:
  boundary: [-5.0, -5.0, 5.0, 5.0]
perception: {enabled: true, sensing_range: 1.5, front_range: .inf, occlusion: true}
agent_defaults: {radius: 0.4, planner: ipg}
agents:
  - {start: [0.0, 3.5, -1.5707963, 0.0], goal: [0.0, -3.5, -1.5707963, 0.0], safety: 0.8}
  - {start: [-3.0311, -1.75, 0.5235988, 0.0], goal: [3.0311, 1.75, 0.5235988, 0.0], safety: 1.6}
  - {start: [3.0311, -1.75, 2.6179939, 0.0], goal: [-3.0311, 1.75, 2.6179939, 0.0], safety: 2.4}
