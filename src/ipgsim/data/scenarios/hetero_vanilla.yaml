name: hetero_vanilla
description: an IPG agent and a vanilla (constant-velocity prediction) agent in the narrow way
ts: 0.1
horizon: 40
time_limit: 15.0
world:
  boundary: [-2.0, -3.0, 10.0, 3.0]
  circles:
    - {center: [4.0, 2.5], radius: 2.0}
    - {center: [4.0, -2.5], radius: 2.0}
perception: {enabled: true, sensing_range: 1.5, front_range: .inf, occlusion: true}
agent_defaults: {radius: 0.4}
agents:
  - {start: [0.6, -1.2, 0.42513934, 0.0], goal: [8.6, 1.67, 1.6472664, 0.0], safety: 1.1, planner: ipg}
  - {start: [8.07, 2.28, -2.2843637, 0.0], goal: [-0.18, -0.09, -2.2551827, 0.0], safety: 1.7, planner: vanilla}
