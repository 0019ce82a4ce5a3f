name: corridor_crowd
description: two groups of three agents pass each other through a 5 m wide corridor with two pillars (s = 1.1 m)
ts: 0.1
horizon: 40
time_limit: 24.0
world:
  boundary: [-6.0, -2.5, 6.0, 2.5]
  circles:
    - {center: [-1.5, 0.9], radius: 0.35}
    - {center: [1.5, -0.9], radius: 0.35}
perception: {enabled: true, sensing_range: 1.5, front_range: .inf, occlusion: true}
agent_defaults: {radius: 0.4, planner: ipg}
agents:
  - {start: [-5.0, -1.2, 0.0, 0.0], goal: [5.0, -1.2, 0.0, 0.0], safety: 1.1}
  - {start: [-5.0, 0.0, 0.0, 0.0], goal: [5.0, 0.0, 0.0, 0.0], safety: 1.1}
  - {start: [-5.0, 1.2, 0.0, 0.0], goal: [5.0, 1.2, 0.0, 0.0], safety: 1.1}
  - {start: [5.0, -0.9, 3.141593, 0.0], goal: [-5.0, -0.9, 3.141593, 0.0], safety: 1.1}
  - {start: [5.0, 0.3, 3.141593, 0.0], goal: [-5.0, 0.3, 3.141593, 0.0], safety: 1.1}
  - {start: [5.0, 1.5, 3.141593, 0.0], goal: [-5.0, 1.5, 3.141593, 0.0], safety: 1.1}
