format: chainsym/1
name: paper-unicycle-auto
description: >
  The robots of paper-unicycle.yaml (Section IV of the report: five wheeled robots with slip
  P = 0.2 sin t along the wheel axis) with no chained block: chainsym finds the transform
  from the kinematics (the heading rate u2 is the generator: x1 = theta,
  x3 = X sin(theta) - Y cos(theta); docs/spec.md, "Finding the chained form"). Team, graph,
  leader and gains as in paper-unicycle.yaml.

model:
  parameters: {m: 10.0, I: 5.0, R: 0.05, L: 0.25}
  inertia_parameters: [m, I]
  configuration: [X, Y, theta]
  velocities: [u1, u2]
  inputs: [tau1, tau2]
  disturbances:
    P: {expr: "0.2*sin(t)", bound: 0.2}
  kinematics:
    X: "u1*cos(theta) + P*sin(theta)"
    Y: "u1*sin(theta) - P*cos(theta)"
    theta: "u2"
  dynamics:
    mass_matrix: [["m", 0], [0, "I"]]
    input_matrix: [["1/R", "1/R"], ["L/R", "-L/R"]]
    coriolis_matrix: [[0, 0], [0, 0]]
    gravity: [0, 0]
    disturbance_bound: 0.0

team:
  agents:
    - {name: r1, q0: [-1.0, 0.5, 0.3], parameters: {m: 10.0, I: 5.0}}
    - {name: r2, q0: [0.8, -0.9, -0.4], parameters: {m: 11.0, I: 5.5}}
    - {name: r3, q0: [1.2, 1.0, 0.6], parameters: {m: 9.0, I: 4.5}}
    - {name: r4, q0: [-0.6, -1.2, -0.2], parameters: {m: 12.0, I: 6.0}}
    - {name: r5, q0: [0.3, 1.4, 0.1], parameters: {m: 8.0, I: 4.0}}

graph:
  directed: false
  edges: [[r1, r2], [r2, r3], [r3, r4], [r4, r5], [r1, r4, 0.5]]
  leader: {r1: 1.0, r3: 1.0, r5: 1.0}

leader:
  q0: [0.0, 0.0, 0.0]
  velocities: {u1: "0.3", u2: "0.7215*cos(0.3*t)"}

controller:
  law: kinematic
  eps: 0.3
  gamma: auto
  delta: auto
  smoothing: {decay: 1.0, floor: 1.0e-4}
  K: [50.0, 50.0]
  Gamma: [0.1, 0.1]
  a_hat0: [8.0, 4.0]
  a_bar: [10.0, 5.0]
  gamma_a: 3.0

simulation:
  t_final: 20.0
  dt: 1.0e-3
  method: rk4
  record_every: 20
  initial_velocity: matched
