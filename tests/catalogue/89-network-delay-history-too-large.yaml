# expect: network.delay | needs a history of about
format: chainsym/1
name: chained4
description: >
  A four-dimensional chained system (form B, Section II) with an uncertain third channel
  phi3 = 0.1 sin(t) x2, bounded by 0.1 |x2|. Four agents on a directed ring, the leader heard
  by c1 and c3, the leader's inputs v1d = 0.3 cos(t/2), v2d = 0.3 cos(t) (incommensurate
  enough that x_d stays small). eps = (0.15, 0.3) satisfies the n = 4 transversality
  condition eps2 > 4 eps1 / 3; smoothing floor 1e-4.

model:
  chained_form:
    n: 4
    uncertainty:
      x3: {expr: "0.1*sin(t)*x2", bound: "0.1*Abs(x2)"}

team:
  agents:
    - {name: c1, x0: [0.5, -0.4, 0.3, 0.2]}
    - {name: c2, x0: [-0.6, 0.5, -0.2, 0.4]}
    - {name: c3, x0: [0.3, 0.6, 0.5, -0.3]}
    - {name: c4, x0: [-0.4, -0.5, -0.4, -0.2], beta0: [0.5, -0.5]}

graph:
  directed: true
  edges: [[c1, c2], [c2, c3], [c3, c4], [c4, c1]]
  leader: {c1: 1.0, c3: 1.0}

leader:
  x0: [0.0, 0.0, 0.0, 0.0]
  velocities: {v1: "0.3*cos(0.5*t)", v2: "0.3*cos(t)"}

controller:
  law: kinematic
  eps: [0.15, 0.3]
  gamma: auto
  delta: auto
  smoothing: {decay: 1.0, floor: 1.0e-4}

simulation:
  t_final: 4000.0
  dt: 1.0e-4
  record_every: 100000

network:
  delay: 3000.0
