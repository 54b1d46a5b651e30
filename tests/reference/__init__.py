"""Independent pure-NumPy reference for chainsym's mathematics (tests only).

This package re-derives, from docs/math.md alone, everything the test suite compares
chainsym's compiled simulation against. It imports nothing from chainsym, SymPy or CasADi.
It is deliberately plain: clarity over speed, vectorised over agents where that is easy.

Array conventions: a leading axis runs over agents, so a chained state is (m, n), a
transverse-function Jacobian (m, n, n-2), the matrix chi (m, n, n). Indices in code are
0-based; comments quote docs/math.md's 1-based names (x1 = x[..., 0]).

Derivatives: df/dbeta is analytic (closed-form dF_k/db_k of each factor, pushed through the
group product as forward-mode tangents, so it stays complex-analytic); eta' for the dynamic
laws is one complex-step evaluation of the kinematic law along (x', beta', e', 1), exact to
rounding (no subtraction), so it can be compared with chainsym's symbolic derivative at 1e-8.

Modules (each imports only NumPy, the standard library and its siblings):

  expr        complex-step safe helpers (cabs) and the restricted expression compiler
  group       the Lie group of docs/math.md, section 2
  transverse  the transverse function, its frame (z, M_z, chi) and z'
  plant       the wheeled robot of docs/math.md, section 8 (form A)
  scenario    the spec's numbers as arrays (Scenario), RK4 on dicts, delta: auto
  laws        Theorem 1 and the closed-loop right-hand sides (kinematic, adaptive, robust)
  network     the network of docs/math.md, section 13: schedule, delay, loss, noise and the
              counter-based random numbers (NetworkExchange replaces the ideal exchange)
  simulate    simulate(spec, law, t_final, dt, record_every=1, gamma=None, delta=None), the
              public entry point

Conventions chosen where docs/math.md leaves room (tests relying on them should know):
* delta=None and controller.delta "auto": delta_k = max |x_dk'| over the grid of THIS call
  (i = 0..round(t_final/dt)), so it depends on the horizon; a numeric list in
  controller.delta / controller.gamma is used when the caller passes None.
* gamma "auto": |blockdiag(1, e^{-f1 N})| @ gamma_raw per agent at the current state, with
  gamma_raw = (0, 0, |bound of P|) for the wheeled robot and the spec's uncertainty bounds
  (e.g. 0.1|x2|) for form B.
* B~ = (1/R)[[x3 - L, x3 + L], [1, 1]] uses the agent's own R, L (only a = (m, I) is unknown).
* robust law: the recorded "a_hat" is the constant a_bar (agent value, else controller.a_bar,
  else the model's m, I). adaptive: a_hat(0) = agent a_hat0, else controller.a_hat0, else a_bar.
* initial_velocity: rest gives u(0) = 0; matched gives u(0) = T(q0) eta(0).
* tau (and the kinematic law's eta) recorded at a sample is the law at the recorded state
  and time.
* network: the recorded outputs at t_k (u, tau) and initial_velocity: matched use what
  stage 0 of step k (step 0) hears; the final record's exchange (step = steps) is made
  like any other but not counted in ``messages`` / ``messages_lost``.
"""
