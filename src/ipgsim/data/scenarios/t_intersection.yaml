name: t_intersection
description: a stem meets a corridor; walls hide each agent from the other until the junction
ts: 0.1
horizon: 40
time_limit: 15.0
world:
  boundary: [-6.0, -6.0, 6.0, 0.6]
  rectangles:
    - [-6.0, -6.0, -0.6, -0.6]
    - [0.6, -6.0, 6.0, -0.6]
perception: {enabled: true, sensing_range: 1.5, front_range: .inf, occlusion: true}
agent_defaults: {radius: 0.4, planner: ipg}
agents:
  - {start: [0.0, -2.5, 1.5707963, 0.0], goal: [4.5, 0.0, 0.0, 0.0], safety: 1.6}
  - {start: [5.0, 0.0, 3.1415927, 0.0], goal: [-4.5, 0.0, 3.1415927, 0.0], safety: 1.6}
