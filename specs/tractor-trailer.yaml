format: chainsym/1
name: tractor-trailer
description: >
  A car-like tractor (rear-axle position X, Y, heading theta, steering angle phi, wheelbase
  l; u1 the rear-axle speed, u2 the steering rate) towing one trailer hitched at the
  tractor's rear axle (trailer heading theta1, hitch-to-axle length d1). The spec gives no
  chained transform: chainsym finds it from the kinematics (x1, x5 = the trailer axle's
  position). model.domain keeps the steering and the hitch angle where the transform is
  regular (|theta - theta1| < pi/2: no jackknife). No model.dynamics: the spec runs the
  kinematic law only. The leader drives straight at 0.5 m/s; the tractors start near it
  (a larger transient leaves the domain).
model:
  parameters: {l: 0.3, d1: 0.4}
  configuration: [X, Y, theta, phi, theta1]
  velocities: [u1, u2]
  inputs: [tau1, tau2]
  kinematics:
    X: "u1*cos(theta)"
    Y: "u1*sin(theta)"
    theta: "u1*tan(phi)/l"
    phi: "u2"
    theta1: "u1*sin(theta - theta1)/d1"
  domain: {theta: [-0.7, 0.7], phi: [-0.8, 0.8], theta1: [-0.7, 0.7]}
team:
  agents:
    - {name: t1, q0: [-0.1, 0.05, 0.0, 0.0, 0.0]}
    - {name: t2, q0: [-0.05, -0.05, 0.0, 0.0, 0.0]}
    - {name: t3, q0: [0.05, 0.02, 0.0, 0.0, 0.0]}
graph:
  edges: [[t1, t2], [t2, t3]]
  leader: {t1: 1.0, t3: 1.0}
leader:
  q0: [0.0, 0.0, 0.0, 0.0, 0.0]
  velocities: {u1: "0.5", u2: "0.0"}
controller:
  law: kinematic
  eps: [0.2, 0.4, 0.8]
  smoothing: {decay: 1.0, floor: 1.0e-4}
  K: [10.0, 1.0]
simulation:
  t_final: 10.0
  dt: 1.0e-3
  record_every: 50
  initial_velocity: matched
