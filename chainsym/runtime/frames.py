"""A run as pandas DataFrames: ``Result.to_dataframe()`` (long format) and
``Summary.to_dataframe()`` (one row per agent).

pandas is an optional dependency (``pip install 'chainsym[pandas]'``); without it both raise
an ``OutputError`` saying so. The names of the quantities are those of the spec: chained
states ``x1..xn``, transformed states ``z1..zn``, transverse angles ``beta1..``, the
kinematic command ``eta1, eta2``, the configuration, velocity and input names of a form A
model (``X``, ``theta``, ``u1``, ``tau1``), commands before saturation with ``_cmd``
(``tau1_cmd``), estimates as ``a_hat_<parameter>``; the leader's rows have agent
``leader`` (its velocity ``x1_dot``...). Units come from the spec: ``m`` for the
configuration variables ``model.position`` names, ``rad`` for ``model.heading`` and for the
transverse angles, ``s`` for time; a quantity whose unit the spec does not declare has ``""``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import OutputError

#: the leader's name in the agent column
LEADER = "leader"


def pandas():
    """The pandas module, or OutputError naming the optional extra that installs it."""
    try:
        import pandas as pd
    except ModuleNotFoundError as exc:
        raise OutputError("to_dataframe needs pandas, which is not installed",
                          "pip install 'chainsym[pandas]' (or pip install pandas)") from exc
    return pd


def units(spec) -> dict[str, str]:
    """Quantity name -> unit, for what the spec declares (the configuration variables named
    by model.position and model.heading, the transverse angles)."""
    out = {f"beta{i + 1}": "rad" for i in range(spec.n - 2)}
    model = spec.model
    if model.is_form_a:
        if model.position is not None:
            out.update({model.configuration[i]: "m" for i in model.position})
        if model.heading is not None:
            out[model.configuration[model.heading]] = "rad"
    return out


def _labels(spec, law: str) -> dict[str, list[str]]:
    """Array name -> the quantity name of each of its components."""
    n = spec.n
    chained = [f"x{i + 1}" for i in range(n)]
    out = {"x": chained, "z": [f"z{i + 1}" for i in range(n)],
           "beta": [f"beta{i + 1}" for i in range(n - 2)], "eta": ["eta1", "eta2"],
           "xd": chained, "xd_dot": [f"{c}_dot" for c in chained]}
    model = spec.model
    if model.is_form_a:
        out.update(q=list(model.configuration), qd=list(model.configuration),
                   u=list(model.velocities), tau=list(model.inputs),
                   tau_cmd=[f"{v}_cmd" for v in model.inputs],
                   u_cmd=[f"{v}_cmd" for v in model.velocities],
                   a_hat=[f"a_hat_{p}" for p in model.inertia_parameters])
    return out


def result_frame(spec, law: str, data: dict[str, Any]):
    """The long-format DataFrame of one run: columns t, agent, quantity, value, unit; one
    row per recorded sample, agent (or the leader) and component, in the order of the
    arrays of trajectory.npz."""
    pd = pandas()
    t = np.asarray(data["t"], dtype=float)
    N = t.size
    names = [str(a) for a in spec.agents.names]
    unit_of = units(spec)
    parts = []
    for key, labels in _labels(spec, law).items():
        if key not in data:
            continue
        arr = np.asarray(data[key], dtype=float)
        if arr.ndim == 2:                          # the leader: (N, k)
            arr = arr[:, None, :]
            who = [LEADER]
        else:
            who = names
        _, m, k = arr.shape
        if k != len(labels) or m != len(who) or arr.shape[0] != N:
            continue                               # not a per-component record
        parts.append(pd.DataFrame({
            "t": np.repeat(t, m * k),
            "agent": pd.Categorical(np.tile(np.repeat(np.array(who, dtype=object), k), N),
                                    categories=names + [LEADER]),
            "quantity": np.tile(np.array(labels, dtype=object), N * m),
            "value": arr.reshape(-1),
            "unit": np.tile(np.array([unit_of.get(q, "") for q in labels], dtype=object),
                            N * m),
        }))
    if not parts:
        return pd.DataFrame({"t": [], "agent": [], "quantity": [], "value": [], "unit": []})
    return pd.concat(parts, ignore_index=True)


def summary_frame(summary):
    """One row per agent (the index, named ``agent``): every per-agent figure of
    summary.json by its name (``final_z_error``, ``peak_position_error``,
    ``saturated_fraction.tau1``, ...)."""
    pd = pandas()
    table = summary.agents
    names = [str(n) for n in table.names]
    return pd.DataFrame({k: np.asarray(v, dtype=float) for k, v in table.columns().items()},
                        index=pd.Index(names, name="agent"))
