"""The test vectors of an exported controller: a chainsym run replayed period by period.

The measurements are the states of a chainsym simulation of the spec (its own plant,
recorded every step); the team's Controller (runtime/controller.py) is stepped on them, and
at SAMPLES periods every agent's inputs (t, q, u, w, what it heard) and the Controller's
outputs (z, z', the input, w one period later) are written down.
"""

from __future__ import annotations

import numpy as np

#: periods run, and the periods recorded among them
PERIODS = 150
SAMPLES = (0, 1, 2, 25, 80, 149)


def record(spec, law: str, artifact) -> tuple[list[dict], dict]:
    """(vectors, info): one dict per (period, agent) with the fields of the module docstring."""
    from ..pipeline import simulate
    from ..runtime.controller import Controller
    sim = spec.simulation
    periods = min(PERIODS, sim.steps)
    short = spec.with_simulation(t_final=periods * sim.dt, record_every=1)
    import warnings
    with warnings.catch_warnings():        # the vectors need states, not the run's advice
        warnings.simplefilter("ignore")
        res = simulate(short, law, artifact=artifact, allow_incomplete=True)
    data = res.data
    ctrl = Controller(spec, law, artifact)
    key = "q" if spec.is_form_a else "x"
    dyn = ctrl.dynamic
    vectors = []
    done = min(periods, data["t"].size - 1)
    for k in range(done):
        t = k * ctrl.period
        q = data[key][k]
        u = data["u"][k] if dyn else np.zeros((spec.m, 2))
        before = ctrl.state
        xd, xdd = ctrl.leader()
        inp = ctrl.step(t, q, u if dyn else None)
        after = ctrl.state
        if k not in SAMPLES:
            continue
        for j in range(spec.m):
            nb, wts, b = ctrl.links(j, k)
            vectors.append({
                "agent": j, "t": t, "q": q[j], "u": u[j],
                "w": np.concatenate([before.beta[j], before.a_hat[j]]),
                "a": wts, "z_heard": after.z[nb], "zd_heard":
                    after.z_dot[nb] if dyn else np.zeros((len(nb), spec.n)),
                "b": b, "xd": xd, "xdd": xdd,
                "z": after.z[j], "zd": after.z_dot[j] if dyn else np.zeros(spec.n),
                "input": inp[j], "w_next": np.concatenate([after.beta[j], after.a_hat[j]])})
    info = {"t_final": done * ctrl.period, "dt": ctrl.period, "delta": ctrl.delta.tolist(),
            "periods": done}
    return vectors, info


def as_text(vectors: list[dict]) -> str:
    """One line a vector: agent, t, q, u, w, count, a, z_heard, zd_heard, b, xd, xdd, then
    the expected z, zd, input, w_next; C99 hexadecimal floats."""
    lines = []
    order = ("t", "q", "u", "w")
    after = ("b", "xd", "xdd", "z", "zd", "input", "w_next")
    for v in vectors:
        vals = [np.atleast_1d(np.asarray(v[k], dtype=float)).ravel() for k in order]
        heard = [np.asarray(v[k], dtype=float).ravel() for k in ("a", "z_heard", "zd_heard")]
        tail = [np.atleast_1d(np.asarray(v[k], dtype=float)).ravel() for k in after]
        nums = [float(x).hex() for a in vals for x in a]
        nums.append(str(len(v["a"])))
        nums += [float(x).hex() for a in heard + tail for x in a]
        lines.append(f"{v['agent']} " + " ".join(nums))
    return "\n".join(lines) + "\n"
