format: chainsym/1
name: bench-chained3
description: >
  The set-up/memory scaling case of chainsym's benchmark (benchmarks/README.md): a
  three-dimensional chained system (form B) with an uncertain third channel
  phi3 = 0.1 sin(t) x2 (bounded by 0.1 |x2|), a counted team (benchmarks/scale.py replaces
  team.count) on a ring, the leader heard by r1. 20 steps of dt = 1 ms, recorded at the
  start and the end.

model:
  chained_form:
    n: 3
    uncertainty:
      x3: {expr: "0.1*sin(t)*x2", bound: "0.1*Abs(x2)"}

team:
  count: 1000
  initial: {seed: 1, box: [[-1, 1], [-1, 1], [-1, 1]]}

graph:
  kind: ring
  leader: {r1: 1.0}

leader:
  x0: [0.0, 0.0, 0.0]
  velocities: {v1: "0.3*cos(0.5*t)", v2: "0.3*cos(t)"}

controller:
  law: kinematic
  eps: 0.3
  gamma: auto
  delta: auto
  smoothing: {decay: 1.0, floor: 1.0e-4}

simulation:
  t_final: 0.02
  dt: 1.0e-3
  record_every: 20
