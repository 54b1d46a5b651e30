format: chainsym/1
name: tractor-two-trailers
description: >
  A car-like tractor (rear-axle position X, Y, heading theta, steering angle phi, wheelbase
  l; u1 the rear-axle speed, u2 the steering rate) towing two trailers, each hitched at the
  axle of the one before (headings theta1, theta2, hitch-to-axle lengths d1, d2). The spec
  gives no chained transform: chainsym finds it from the kinematics (x1, x6 = the last
  trailer axle's position). model.domain keeps the steering and the hitch angles where the
  transform is regular (no jackknife). No model.dynamics: the spec runs the kinematic law
  only. The leader drives straight at 0.5 m/s; the tractors start near it.
model:
  parameters: {l: 0.3, d1: 0.4, d2: 0.4}
  configuration: [X, Y, theta, phi, theta1, theta2]
  velocities: [u1, u2]
  inputs: [tau1, tau2]
  kinematics:
    X: "u1*cos(theta)"
    Y: "u1*sin(theta)"
    theta: "u1*tan(phi)/l"
    phi: "u2"
    theta1: "u1*sin(theta - theta1)/d1"
    theta2: "u1*cos(theta - theta1)*sin(theta1 - theta2)/d2"
  domain: {theta: [-0.5, 0.5], phi: [-0.8, 0.8], theta1: [-0.5, 0.5], theta2: [-0.5, 0.5]}
team:
  agents:
    - {name: t1, q0: [-0.1, 0.05, 0.0, 0.0, 0.0, 0.0]}
    - {name: t2, q0: [-0.05, -0.05, 0.0, 0.0, 0.0, 0.0]}
    - {name: t3, q0: [0.05, 0.02, 0.0, 0.0, 0.0, 0.0]}
graph:
  edges: [[t1, t2], [t2, t3]]
  leader: {t1: 1.0, t3: 1.0}
leader:
  q0: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  velocities: {u1: "0.5", u2: "0.0"}
controller:
  law: kinematic
  eps: [0.2, 0.4, 0.8, 1.6]
  smoothing: {decay: 1.0, floor: 1.0e-4}
  K: [10.0, 1.0]
simulation:
  t_final: 10.0
  dt: 1.0e-3
  record_every: 50
  initial_velocity: matched
