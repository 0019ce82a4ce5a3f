name: hetero_ignore
description: an IPG agent crosses the path of an agent that ignores everyone, in the open
ts: 0.1
horizon: 40
time_limit: 15.0
world:
  boundary: [-5.0, -5.0, 5.0, 5.0]
perception: {enabled: true, sensing_range: 1.5, front_range: .inf, occlusion: true}
agent_defaults: {radius: 0.4}
agents:
  - {start: [0.0, -4.0, 1.5707963, 0.0], goal: [0.0, 4.0, 1.5707963, 0.0], safety: 1.6, planner: ipg}
  - {start: [-4.0, 0.0, 0.0, 0.0], goal: [4.0, 0.0, 0.0, 0.0], safety: 1.6, planner: ignore}
