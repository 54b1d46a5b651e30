format: chainsym/1
name: chained4-network
description: >
  The chained4 team (form B, n = 4, four agents) over a network that misbehaves: messages
  arrive 20 ms late and 20 % of them are lost, received values carry noise of standard
  deviation 1e-3, and the graph switches twice: at t = 5 s to an undirected path heard by
  the leader through c2 only, at t = 10 s back to a directed ring with c4 pinned. The
  network is outside the theorems; compare its errors with the ideal run of chained4.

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
  t_final: 20.0
  dt: 1.0e-3
  record_every: 20

network:
  delay: 0.02
  loss: 0.2
  noise: 1.0e-3
  seed: 1
  schedule:
    - {t: 5.0, edges: [[c1, c2], [c2, c3], [c3, c4]], leader: {c2: 1.0}}
    - {t: 10.0, directed: true, edges: [[c4, c3], [c3, c2], [c2, c1], [c1, c4]], leader: {c4: 1.0}}
