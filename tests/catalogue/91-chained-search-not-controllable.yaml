# expect: model.kinematics | the system is not controllable: the Lie brackets of g1, g2 span 2 of n = 3
format: chainsym/1
name: paper-unicycle
description: >
  Section IV of the report "Distributed Tracking Control of Multiple Nonholonomic Mechanical Systems with Non-ideal Nonholonomic Constraints": five wheeled robots (36)-(38) with slip P = 0.2 sin t along
  the wheel axis, tracking a leader over a communication graph. The report leaves the graph,
  initial states, leader path, eps, gains and robot parameters open; chainsym's choices are:
  an undirected graph r1-r2-r3-r4-r5 with a chord r1-r4 (weight 0.5), the leader heard by
  r1, r3 and r5 (r2 and r4 only hear neighbours); a leader at 0.3 m/s whose heading
  theta_d = 2.405 sin(0.3 t) traces a closed figure-eight through the origin (2.405 is the
  first zero of the Bessel function J0, so the mean drift vanishes and the chained
  coordinates x_d stay bounded); eps = 0.3; smoothing decay 1 with floor 1e-4 (docs/math.md,
  section 12: with floor 0 a fixed step of 1 ms loses stability late in the run); gains
  K = 50, Gamma = 0.1; velocities matched to the kinematic law at t = 0 (from rest, the
  dynamic laws start with eta' of order 1e4); robot parameters spread by up to 20 % around
  m = 10 kg, I = 5 kg m^2, R = 0.05 m, L = 0.25 m.

model:
  parameters: {m: 10.0, I: 5.0, R: 0.05, L: 0.25}
  inertia_parameters: [m, I]
  configuration: [X, Y, theta]
  velocities: [u1, u2]
  inputs: [tau1, tau2]
  kinematics:
    X: "u1"
    Y: "u2"
    theta: "0"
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
