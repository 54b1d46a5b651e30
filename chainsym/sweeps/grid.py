"""The combinations of a sweep: ``--set PATH=V1,V2,...`` values, ``--seeds``, and the
validated Spec of every (values, seed) pair.

A seed sets ``team.initial.seed`` of a counted team. For a team of listed agents it
perturbs every agent's initial state (``q0`` in form A, ``x0`` in form B): each component
gets an independent uniform offset in [-PERTURBATION, PERTURBATION] drawn with NumPy's
``default_rng(seed)``, agent after agent in the team's order. With a network that loses
messages or adds noise, a seed also sets ``network.seed`` (each seed is another realisation
of the losses and the noise), unless the sweep sets ``network.seed`` itself.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

from ..errors import SpecError

#: half-width of the uniform offset a seed adds to each initial-state component of listed
#: agents
PERTURBATION = 0.05


def split_values(text: str) -> list[str]:
    """``text`` split on commas outside brackets and quotes: ``[20,20],[50,50]`` gives
    ``['[20,20]', '[50,50]']``."""
    parts, depth, quote, cur = [], 0, None, []
    for ch in text:
        if quote:
            if ch == quote:
                quote = None
        elif ch in "'\"":
            quote = ch
        elif ch in "[{(":
            depth += 1
        elif ch in "]})":
            depth -= 1
        elif ch == "," and depth == 0:
            parts.append("".join(cur))
            cur = []
            continue
        cur.append(ch)
    parts.append("".join(cur))
    return [p.strip() for p in parts]


#: most values one --set may list, and most runs a grid may hold (each run is validated
#: before the first one starts, at ~10 ms each)
MAX_VALUES = 10_000
MAX_RUNS = 100_000


def parse_set(arg: str) -> tuple[str, list[Any]]:
    """``PATH=V1,V2,...`` -> (path, values), each value read by the spec files' own YAML
    reader (specfile.yamlsafe: the YAML 1.2 core schema, so ``yes`` and ``1:30`` stay
    strings and ``1e-3`` is a float; its limits on size, depth and aliases)."""
    from ..specfile.yamlsafe import read_yaml_text
    path, eq, rest = arg.partition("=")
    path = path.strip()
    if not eq or not path or not rest.strip():
        raise SpecError("--set", f"expected PATH=V1,V2,..., got '{arg[:80]}'",
                        "write e.g. --set controller.eps=0.3,0.5")
    texts = split_values(rest)
    if len(texts) > MAX_VALUES:
        raise SpecError("--set", f"{path}: {len(texts):,} values, more than {MAX_VALUES:,}",
                        "sweep fewer values, or split the grid into several sweeps")
    values = []
    for text in texts:
        if not text:
            raise SpecError("--set", f"an empty value in '{arg[:80]}'",
                            "separate values by single commas")
        try:
            values.append(read_yaml_text(text).data)
        except SpecError as exc:
            raise SpecError("--set", f"{path}: '{text[:40]}' is not a value a spec can hold "
                            f"({exc.message})", exc.hint or "write values in YAML syntax, "
                            "e.g. [20, 20] or 0.5") from None
    return path, values


def parse_seeds(text: str | int | Sequence[int] | None) -> list[int] | None:
    """``N`` -> 0..N-1, ``A..B`` -> A..B inclusive, a list as given; None stays None."""
    if text is None:
        return None
    if isinstance(text, int) and not isinstance(text, bool):
        text = str(text)
    if not isinstance(text, str):
        seeds = list(itertools.islice(text, MAX_RUNS + 1))
        if len(seeds) > MAX_RUNS:
            raise SpecError("seeds", f"more than {MAX_RUNS:,} seeds", "give fewer seeds")
        if not seeds or any(not isinstance(s, int) or isinstance(s, bool) or s < 0
                            for s in seeds):
            raise SpecError("seeds", f"expected whole numbers >= 0, got {seeds!r}",
                            "pass e.g. seeds=4 or seeds=range(4)")
        return seeds
    hint = "give --seeds N (0..N-1) or --seeds A..B (inclusive)"
    try:
        if len(text) > 40:
            raise ValueError(text)
        if ".." in text:
            a, b = (int(v) for v in text.split("..", 1))
        else:
            a, b = 0, int(text) - 1
    except ValueError:
        raise SpecError("--seeds", f"expected N or A..B, got '{text[:40]}'", hint) from None
    if a < 0 or b < a:
        raise SpecError("--seeds", f"no seeds in '{text[:40]}' (whole numbers >= 0, A <= B)",
                        hint)
    if b - a + 1 > MAX_RUNS:
        raise SpecError("--seeds", f"{b - a + 1:,} seeds, more runs than a sweep may hold "
                        f"({MAX_RUNS:,})", "give fewer seeds, or split them into sweeps "
                        "of A..B ranges")
    return list(range(a, b + 1))


def yaml_text(value: Any) -> str:
    """``value`` in YAML flow syntax on one line (the table's cells for --set paths)."""
    import yaml
    text = yaml.safe_dump(value, default_flow_style=True, width=10 ** 9).strip()
    return text[:-4].strip() if text.endswith("\n...") else text


@dataclass(frozen=True)
class Run:
    """One run of a sweep: the values set (path -> value), the seed (or None) and its
    validated spec."""

    values: tuple[tuple[str, Any], ...]
    seed: int | None
    spec: Any

    @property
    def run_id(self) -> str:
        """12 hex digits of the values (as YAML) and the seed: the key of a row."""
        body = json.dumps([[p, yaml_text(v)] for p, v in self.values] + [self.seed])
        return hashlib.sha256(body.encode()).hexdigest()[:12]

    @property
    def label(self) -> str:
        parts = [f"{p}={yaml_text(v)}" for p, v in self.values]
        if self.seed is not None:
            parts.append(f"seed={self.seed}")
        return ", ".join(parts) or "(the spec as given)"


def with_seed(spec, seed: int | None, network_seed: bool = True):
    """``spec`` for one seed (see the module docstring); None leaves it as it is.
    ``network_seed``: the seed also sets network.seed (when the network draws numbers)."""
    if seed is None:
        return spec
    doc = spec.document or {}
    team = doc.get("team") or {}
    net = spec.network
    changes = {}
    if network_seed and net is not None and (net.loss is not None or net.noise is not None):
        changes["network.seed"] = seed
    if "count" in team:
        return spec.with_values({"team.initial.seed": seed, **changes})
    import numpy as np
    key = "q0" if spec.is_form_a else "x0"
    rng = np.random.default_rng(seed)
    for i, agent in enumerate(team.get("agents") or []):
        q0 = agent.get(key)
        if not isinstance(q0, list):
            continue
        offs = rng.uniform(-PERTURBATION, PERTURBATION, size=len(q0))
        changes[f"team.agents.{i}.{key}"] = [float(v) + float(o) for v, o in zip(q0, offs)]
    return spec.with_values(changes)


def grid_size(values: Mapping[str, Sequence[Any]], seeds: list[int] | None) -> int:
    """The number of runs of a grid (values of each path times seeds)."""
    return math.prod(len(list(v)) for v in values.values()) * \
        (len(seeds) if seeds is not None else 1)


def combinations(spec, values: Mapping[str, Sequence[Any]],
                 seeds: list[int] | None) -> list[Run]:
    """Every (values, seed) combination as a validated Run, in grid order (the first path
    slowest, seeds fastest). A combination the schema refuses is a SpecError naming it."""
    paths = list(values)
    for p in paths:
        vs = values[p]
        if isinstance(vs, (str, bytes)) or not hasattr(vs, "__iter__"):
            raise SpecError(p, f"expected a list of values, got {vs!r}",
                            "pass {path: [v1, v2, ...]}")
    lists = [list(values[p]) for p in paths]
    for p, vs in zip(paths, lists):
        if not vs:
            raise SpecError(p, "no values to sweep", "give at least one value")
        texts = [yaml_text(v) for v in vs]
        twice = sorted({t for t in texts if texts.count(t) > 1})
        if twice:
            raise SpecError(p, f"the value {twice[0]} is given twice", "give each value once")
    total = grid_size(values, seeds)
    if total > MAX_RUNS:
        raise SpecError("--set", f"the grid has {total:,} runs, more than a sweep may hold "
                        f"({MAX_RUNS:,})", "sweep fewer values or seeds, or split the grid")
    runs = []
    for combo in itertools.product(*lists):
        pairs = tuple(zip(paths, combo))
        try:
            base = spec.with_values(dict(pairs)) if pairs else spec
        except SpecError as exc:
            raise _naming(exc, Run(pairs, None, None).label) from None
        for seed in (seeds if seeds is not None else [None]):
            try:
                runs.append(Run(pairs, seed, with_seed(base, seed,
                                                       "network.seed" not in paths)))
            except SpecError as exc:
                raise _naming(exc, Run(pairs, seed, None).label) from None
    return runs


def _naming(exc: SpecError, label: str) -> SpecError:
    return SpecError(exc.path, f"in the combination {label}: {exc.message}", exc.hint,
                     exc.line)
