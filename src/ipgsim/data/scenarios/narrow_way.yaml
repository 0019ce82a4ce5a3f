name: narrow_way
description: two agents cross the 1 m gap between two circles (published case 2_agent_0903131309)
ts: 0.1
horizon: 40
time_limit: 10.0
world:
  boundary: [-2.0, -3.0, 10.0, 3.0]
  circles:
    - {center: [4.0, 2.5], radius: 2.0}
    - {center: [4.0, -2.5], radius: 2.0}
perception: {enabled: true, sensing_range: 1.5, front_range: .inf, occlusion: true}
agent_defaults: {radius: 0.4, Q: [0.01, 0.01, 0.0, 0.0], R: [1.0, 1.0], D: 40.0, B: 10.0,
                 v_bounds: [-5.0, 5.0], u_min: [-2.0, -1.5707963267948966],
                 u_max: [2.0, 1.5707963267948966], planner: ipg}
agents:
  - {start: [0.6, -1.2, 0.42513934, 0.0], goal: [8.6, 1.67, 1.6472664, 0.0], safety: 1.1}
  - {start: [8.07, 2.28, -2.2843637, 0.0], goal: [-0.18, -0.09, -2.2551827, 0.0], safety: 1.7}
