"""--check-dt: the step error of a run, estimated by running it again at dt/2.

RK4's global error is C dt^4, so for the states x_dt and x_dt/2 recorded at the same times
the error of the run at dt is about |x_dt - x_dt/2| * 16/15 (Richardson). The run is also
repeated at dt with its initial state moved by one ulp: when that moves the recorded states
by more than a tenth of the step error, the answer is set by rounding, not by the step (the sign law of
the robust controller, docs/math.md section 12), and a smaller dt cannot make it more
accurate.
"""

from __future__ import annotations

import numpy as np

from ..model.team import LARGE_TEAM

#: with a large team, the per-agent entries list only this many agents (the worst)
SHOWN_AGENTS = 20
#: a one-ulp change of the initial state that moves the run by more than this share of the
#: step error estimate makes the run rounding-sensitive: a well-conditioned run moves by
#: about 1e-14, and a run whose sign law is discontinuous (docs/math.md section 12) by as
#: much as its step error, which then no longer measures the accuracy
ROUNDING_SHARE = 0.1


def state_keys(run_layout, data: dict) -> list[str]:
    """The recorded arrays that are agent state (q or x, u, beta, a_hat)."""
    return [name for name, part, _ in run_layout.recorded() if part == "state" and name in data]


def _deviation(a: dict, b: dict, keys: list[str]) -> np.ndarray:
    """max over the keys' components of |a - b| per sample and agent (N x m)."""
    N = min(a["t"].size, b["t"].size)
    dev = None
    for k in keys:
        d = np.max(np.abs(a[k][:N] - b[k][:N]), axis=2)
        dev = d if dev is None else np.maximum(dev, d)
    return dev


def dt_check(spec, layout, data: dict, half: dict, half_complete: bool,
             nudged: dict | None, dt: float) -> dict:
    """summary.json's ``dt_check`` from the run (``data``), the run at dt/2 (``half``,
    recorded at the same times) and the run with the initial state moved by one ulp."""
    keys = state_keys(layout, data)
    names = spec.agents.names
    t = data["t"]
    out: dict = {"dt": dt, "dt_half": dt / 2, "quantities": keys,
                 "half_complete": bool(half_complete)}
    if half["t"].size != t.size or not np.allclose(half["t"], t, rtol=0, atol=1e-9 * dt):
        out.update(max_error_estimate=None, agents={}, t_worst=None)
        out["note"] = "the run at dt/2 did not reach every recorded time"
        return out
    est = _deviation(data, half, keys) * 16.0 / 15.0            # N x m
    per = est.max(axis=0)
    when = t[est.argmax(axis=0)]
    worst = int(np.argmax(per)) if per.size else 0
    order = np.argsort(-per)[:SHOWN_AGENTS] if spec.m > LARGE_TEAM else range(spec.m)
    out["max_error_estimate"] = float(per.max()) if per.size else 0.0
    out["t_worst"] = float(when[worst]) if per.size else None
    out["agent_worst"] = names[worst] if per.size else None
    out["agents"] = {names[j]: {"error_estimate": float(per[j]), "t_worst": float(when[j])}
                     for j in order}
    if nudged is not None and nudged["t"].size == t.size:
        rnd = _deviation(data, nudged, keys)
        r = float(rnd.max()) if rnd.size else 0.0
        out["rounding"] = {"max_change": r, "t_worst": float(t[np.unravel_index(
            int(np.argmax(rnd)), rnd.shape)[0]]) if rnd.size else None,
            "sensitive": bool(r > ROUNDING_SHARE * out["max_error_estimate"])}
    else:
        out["rounding"] = None
    return out


def dt_check_warning(check: dict) -> str | None:
    """The warning when rounding moves the run more than the step error does."""
    rnd = check.get("rounding")
    if rnd and rnd["sensitive"]:
        return (f"rounding: moving the initial state by one ulp changes the recorded states by "
                f"{rnd['max_change']:.3g} (at t = {rnd['t_worst']:.4g} s), more than a tenth "
                f"of the step error estimate {check['max_error_estimate']:.3g}: the run follows its "
                "rounding; a smaller dt will not make it more accurate (use "
                "controller.boundary_layer for the robust law)")
    return None
