format: chainsym/1
name: car-like-auto
description: >
  The car-like robot of car-like.yaml (rear-axle position X, Y, heading theta, steering
  angle phi; u1 the rear-axle speed, u2 the steering rate) with no chained block: chainsym
  finds the transform from the kinematics (Murray-Sastry: u1 the generator, x1 = X,
  x4 = Y; docs/spec.md, "Finding the chained form"). model.domain keeps it regular.
model:
  parameters: {m: 4.0, J: 0.5, Js: 0.05, l: 0.3, R: 0.05}
  inertia_parameters: [m, J, Js]
  configuration: [X, Y, theta, phi]
  velocities: [u1, u2]
  inputs: [tau1, tau2]
  kinematics:
    X: "u1*cos(theta)"
    Y: "u1*sin(theta)"
    theta: "u1*tan(phi)/l"
    phi: "u2"
  dynamics:
    mass_matrix: [["m + J*tan(phi)**2/l**2", 0], [0, "Js"]]
    coriolis_matrix: [["J*tan(phi)*u2/(l**2*cos(phi)**2)", 0], [0, 0]]
    input_matrix: [["1/R", 0], [0, 1]]
  domain: {theta: [-1.4, 1.4], phi: [-1.2, 1.2]}
team:
  agents:
    - {name: c1, q0: [-1.0, 0.5, 0.2, 0.0]}
    - {name: c2, q0: [-0.5, -0.6, -0.3, 0.1]}
    - {name: c3, q0: [0.4, 0.3, 0.1, -0.1]}
graph:
  edges: [[c1, c2], [c2, c3]]
  leader: {c1: 1.0, c3: 1.0}
leader:
  q0: [0.0, 0.0, 0.0, 0.3]
  velocities: {u1: "0.5", u2: "-0.3*sin(t)"}
controller:
  law: kinematic
  eps: [0.3, 0.6]
  smoothing: {decay: 1.0, floor: 1.0e-4}
  K: [10.0, 1.0]
  Gamma: [0.05, 0.05, 0.05]
  a_bar: [4.0, 0.5, 0.05]
  gamma_a: 1.0
simulation:
  t_final: 15.0
  dt: 1.0e-4
  record_every: 100
  initial_velocity: matched
