"""The per-agent figures of a run as arrays: ``AgentTable``, and how summary.json holds them.

A team of at most LARGE_TEAM agents gets one ``agents`` entry per agent in summary.json (as
chainsym always wrote it); a larger one gets ``agent_statistics`` (per figure: max, median
and the WORST agents with their names and values) and every figure per agent in
``agents.npz`` (docs/spec.md, "Results"). ``AgentTable[j]`` builds one ``AgentSummary`` on
demand; nothing here loops over the agents in Python for a large team.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterator, Sequence

import numpy as np

from ..model.team import LARGE_TEAM, CountNames

#: agents listed per figure in agent_statistics (the largest values)
WORST = 10
#: the figures of every agent, in summary.json's order (None-valued without samples)
FIGURES = ("final_x_error", "peak_x_error", "final_z_error", "peak_z_error", "peak_input")
PHYSICAL = ("final_position_error", "peak_position_error", "final_heading_error",
            "peak_heading_error")


@dataclass(frozen=True)
class AgentSummary:
    """One agent's error norms over the recorded samples (None without samples) and its
    largest input (|tau| for the dynamic laws, |eta| for the kinematic law)."""

    name: str
    final_x_error: float | None
    peak_x_error: float | None
    final_z_error: float | None
    peak_z_error: float | None
    peak_input: float
    #: with model.input_limits / velocity_limits: per limited input, the fraction of the
    #: recorded samples at which the command was outside its limits, and the largest |command|
    saturated_fraction: dict[str, float] | None = None
    peak_demand: dict[str, float] | None = None
    #: with model.position / model.heading: physical errors (m, rad; heading wrapped)
    final_position_error: float | None = None
    peak_position_error: float | None = None
    final_heading_error: float | None = None
    peak_heading_error: float | None = None

    def to_dict(self) -> dict:
        d = {"name": self.name, "final_x_error": self.final_x_error,
             "peak_x_error": self.peak_x_error, "final_z_error": self.final_z_error,
             "peak_z_error": self.peak_z_error, "peak_input": self.peak_input}
        if self.saturated_fraction is not None:
            d["saturated_fraction"] = dict(self.saturated_fraction)
            d["peak_demand"] = dict(self.peak_demand or {})
        for key in PHYSICAL:
            if getattr(self, key) is not None:
                d[key] = getattr(self, key)
        return d


def worst(values: np.ndarray, k: int = WORST) -> np.ndarray:
    """Indices of the k largest values, largest first (NaN counted as the largest, ties in
    agent order)."""
    v = np.asarray(values, dtype=float)
    key = np.where(np.isnan(v), np.inf, v)
    if v.size > 4 * k:                     # the candidates first, then an exact order
        cut = np.partition(key, v.size - k)[v.size - k]
        cand = np.flatnonzero(key >= cut)
    else:
        cand = np.arange(v.size)
    order = np.lexsort((cand, -key[cand]))
    return cand[order[:k]]


def statistics(values: np.ndarray, names: Sequence[str], k: int = WORST) -> dict:
    """{max, median, worst: [[name, value], ...]} of one per-agent figure."""
    v = np.asarray(values, dtype=float)
    if not v.size:
        return {"max": None, "median": None, "worst": []}
    return {"max": float(np.max(v)), "median": float(np.median(v)),
            "worst": [[names[int(j)], float(v[j])] for j in worst(v, k)]}


class AgentTable(Sequence[AgentSummary]):
    """Every agent's figures as arrays (length m): ``figures`` (FIGURES, None without
    samples, and the PHYSICAL ones the model has), ``saturated``/``demand`` (per limited
    input, or None)."""

    def __init__(self, names: Sequence[str], figures: dict[str, np.ndarray | None],
                 saturated: dict[str, np.ndarray] | None = None,
                 demand: dict[str, np.ndarray] | None = None):
        self.names = names
        self.figures = figures
        self.saturated = saturated
        self.demand = demand

    def __len__(self) -> int:
        return len(self.names)

    @property
    def large(self) -> bool:
        return len(self.names) > LARGE_TEAM

    def __getitem__(self, j):
        if isinstance(j, slice):
            return [self[i] for i in range(*j.indices(len(self)))]
        j = int(j)
        if j < 0:
            j += len(self)
        if not 0 <= j < len(self):
            raise IndexError("agent index out of range")

        def val(key: str) -> float | None:
            a = self.figures.get(key)
            return None if a is None else float(a[j])
        per = {k: val(k) for k in FIGURES + PHYSICAL}
        sat = None if self.saturated is None else \
            {k: float(v[j]) for k, v in self.saturated.items()}
        dem = None if self.demand is None else {k: float(v[j]) for k, v in self.demand.items()}
        return AgentSummary(name=self.names[j], saturated_fraction=sat, peak_demand=dem,
                            **per)

    def __iter__(self) -> Iterator[AgentSummary]:
        return (self[j] for j in range(len(self)))

    def entries(self) -> list[dict]:
        """summary.json's ``agents``: one mapping per agent."""
        return [a.to_dict() for a in self]

    def columns(self) -> dict[str, np.ndarray]:
        """Every per-agent figure, by its summary.json name (saturated_fraction.<input>,
        peak_demand.<input> for the limited inputs)."""
        out = {k: v for k, v in self.figures.items() if v is not None}
        for label, group in (("saturated_fraction", self.saturated),
                             ("peak_demand", self.demand)):
            for k, v in (group or {}).items():
                out[f"{label}.{k}"] = v
        return out

    def statistics(self, k: int = WORST) -> dict:
        """summary.json's ``agent_statistics``: per figure, max, median and the k worst."""
        return {key: statistics(v, self.names, k) for key, v in self.columns().items()}

    def arrays(self) -> dict[str, np.ndarray]:
        """agents.npz: ``name`` and every figure per agent."""
        names = self.names.array() if isinstance(self.names, CountNames) else \
            np.array(list(self.names), dtype=str)
        return {"name": names, **{k: np.asarray(v, dtype=float)
                                  for k, v in self.columns().items()}}
