"""The team and the graph's links as arrays: ``Team`` (one row per agent) and ``Edges``.

A count team (``team: {count: N, ...}``) never becomes N Python objects: its names are a
lazy ``CountNames`` (r1..rN) and its per-agent values that are the same for every agent
(parameters, eps, beta0, a_hat0, a_bar) are read-only broadcast views of one row. An
``Agent`` is built on demand by ``team[j]`` (a compatibility view for small uses).

The canonical form (``Spec.canonical``, the hash): a team of at most ``LARGE_TEAM`` agents
has the form it always had (one mapping per agent, one triple per link); a larger one
hashes its generator (a count team's block, a generated graph's kind) or the SHA-256 of its
arrays (docs/spec.md, "The spec hash").
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from typing import Any, Iterator, Sequence

import numpy as np

#: teams above this many agents: digests in the canonical form, statistics in summary.json
LARGE_TEAM = 1000

_FIELDS = ("init", "beta0", "parameters", "eps", "a_hat0", "a_bar", "offset")


def _opt(default: Any = None) -> Any:
    return field(default=default, metadata={"omit_default": True, "default": default})


@dataclass(frozen=True, slots=True)
class Agent:
    name: str
    init: tuple[float, ...]              # q0 (form A) or x0 (form B)
    beta0: tuple[float, ...]             # n - 2 values
    parameters: tuple[float, ...]        # every model parameter, model order (defaults filled in)
    eps: tuple[float, ...]               # n - 2 values, eps_1 < ... < eps_{n-2}
    a_hat0: tuple[float, ...] | None     # adaptive law: initial estimate (form A)
    a_bar: tuple[float, ...] | None      # robust law: nominal parameters (form A)
    offset: tuple[float, ...] | None = _opt()   # formation offset c_j (chained, n)


class CountNames(Sequence[str]):
    """The names r1..rN of a count team, made on demand."""

    __slots__ = ("count",)

    def __init__(self, count: int):
        self.count = int(count)

    def __len__(self) -> int:
        return self.count

    def __getitem__(self, j):
        if isinstance(j, slice):
            return [f"r{i + 1}" for i in range(*j.indices(self.count))]
        j = int(j)
        if j < 0:
            j += self.count
        if not 0 <= j < self.count:
            raise IndexError("agent index out of range")
        return f"r{j + 1}"

    def __iter__(self) -> Iterator[str]:
        return (f"r{i + 1}" for i in range(self.count))

    def index(self, name: Any, *_: Any) -> int:
        if isinstance(name, str) and name[:1] == "r" and name[1:].isdigit() \
                and name[1:2] != "0" and int(name[1:]) <= self.count:
            return int(name[1:]) - 1
        raise ValueError(f"{name!r} is not an agent")

    def __contains__(self, name: object) -> bool:
        try:
            self.index(name)
        except ValueError:
            return False
        return True

    def __eq__(self, other: object) -> bool:
        if isinstance(other, CountNames):
            return self.count == other.count
        return isinstance(other, Sequence) and len(other) == self.count \
            and list(self) == list(other)

    def __hash__(self) -> int:
        return hash(("CountNames", self.count))

    def array(self) -> np.ndarray:
        """The names as a NumPy string array (without a Python loop)."""
        return np.char.add("r", np.arange(1, self.count + 1).astype(str))


def _digest(a: np.ndarray | None, dtype: str = "<f8") -> Any:
    """{shape, sha256 of the little-endian bytes} of an array."""
    if a is None:
        return None
    a = np.ascontiguousarray(a, dtype=dtype)
    return {"shape": list(a.shape), "sha256": hashlib.sha256(a.tobytes()).hexdigest()}


def _row(a: np.ndarray | None) -> Any:
    """The row every agent shares (a count team's), canonical; else the array's digest."""
    if a is None:
        return None
    if a.ndim == 2 and a.shape[0] and (a.strides[0] == 0 or bool(np.all(a == a[0]))):
        return [repr(float(v)) for v in a[0]]
    return _digest(a)


def _readonly(a: np.ndarray) -> np.ndarray:
    a.flags.writeable = False
    return a


@dataclass(frozen=True, eq=False)
class Team:
    """The agents as arrays: ``init`` m x dim (q0 or x0), ``beta0`` and ``eps`` m x (n - 2),
    ``parameters`` m x (model parameters), ``a_hat0`` and ``a_bar`` m x p (form A; None
    for form B), ``offset`` m x n or None (``has_offset`` marks the agents that give one,
    None when all do). ``generator`` is a count team's block (what its hash holds)."""

    names: Sequence[str]
    init: np.ndarray
    beta0: np.ndarray
    parameters: np.ndarray
    eps: np.ndarray
    a_hat0: np.ndarray | None = None
    a_bar: np.ndarray | None = None
    offset: np.ndarray | None = None
    has_offset: np.ndarray | None = None
    generator: dict | None = None

    @classmethod
    def from_agents(cls, agents: Sequence[Agent]) -> "Team":
        """The team of explicitly listed agents (every agent gives every field)."""
        agents = list(agents)
        m = len(agents)

        def arr(key: str) -> np.ndarray | None:
            vals = [getattr(a, key) for a in agents]
            if m and all(v is None for v in vals):
                return None
            width = max((len(v) for v in vals if v is not None), default=0)
            return _readonly(np.array([v if v is not None else (0.0,) * width
                                       for v in vals], dtype=float).reshape(m, width))
        offset = arr("offset")
        mask = None
        if offset is not None and any(a.offset is None for a in agents):
            mask = _readonly(np.array([a.offset is not None for a in agents], dtype=bool))
        return cls(names=tuple(a.name for a in agents), init=arr("init"),
                   beta0=arr("beta0"), parameters=arr("parameters"), eps=arr("eps"),
                   a_hat0=arr("a_hat0"), a_bar=arr("a_bar"), offset=offset,
                   has_offset=mask)

    # ---- the agents as a sequence (compatibility: Agent objects on demand)
    @property
    def m(self) -> int:
        return len(self.names)

    def __len__(self) -> int:
        return len(self.names)

    def __bool__(self) -> bool:
        return len(self.names) > 0

    def __getitem__(self, j):
        if isinstance(j, slice):
            return [self[i] for i in range(*j.indices(self.m))]
        j = int(j)
        if j < 0:
            j += self.m
        if not 0 <= j < self.m:
            raise IndexError("agent index out of range")

        def row(a: np.ndarray | None) -> tuple[float, ...] | None:
            return None if a is None else tuple(a[j].tolist())
        offset = row(self.offset)
        if self.has_offset is not None and not self.has_offset[j]:
            offset = None
        return Agent(name=self.names[j], init=row(self.init), beta0=row(self.beta0),
                     parameters=row(self.parameters), eps=row(self.eps),
                     a_hat0=row(self.a_hat0), a_bar=row(self.a_bar), offset=offset)

    def __iter__(self) -> Iterator[Agent]:
        return (self[j] for j in range(self.m))

    def index(self, name: str) -> int:
        """The index of the agent called ``name`` (ValueError when there is none)."""
        if isinstance(self.names, CountNames):
            return self.names.index(name)
        lookup = self.__dict__.get("_lookup")
        if lookup is None:
            lookup = {a: j for j, a in enumerate(self.names)}
            object.__setattr__(self, "_lookup", lookup)
        try:
            return lookup[name]
        except (KeyError, TypeError):
            raise ValueError(f"{name!r} is not an agent") from None

    def offsets(self, n: int) -> np.ndarray:
        """The formation offsets c_j (m x n, zeros where an agent has none)."""
        if self.offset is None:
            return np.zeros((self.m, n))
        c = np.array(self.offset, dtype=float)
        if self.has_offset is not None:
            c[~self.has_offset] = 0.0
        return c

    @property
    def has_offsets(self) -> bool:
        return self.offset is not None and (self.has_offset is None
                                            or bool(self.has_offset.any()))

    def distinct(self, key: str) -> list[tuple[float, ...]]:
        """The distinct rows of ``key`` (e.g. "eps", "parameters"), sorted as tuples."""
        a = getattr(self, key)
        if a is None or not self.m:
            return []
        rows = a[:1] if a.strides[0] == 0 else np.unique(a, axis=0)
        return sorted({tuple(r) for r in rows.tolist()})

    def rows_equal(self, key: str, values: Sequence[float]) -> np.ndarray:
        """Which agents have ``key`` equal to ``values`` (a boolean mask)."""
        return np.all(getattr(self, key) == np.asarray(values, dtype=float), axis=1)

    # ---- equality, hashing
    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Team):
            return NotImplemented
        if self.m != other.m or not _names_equal(self.names, other.names):
            return False
        for key in _FIELDS:
            a, b = getattr(self, key), getattr(other, key)
            if (a is None) != (b is None) or (a is not None and not np.array_equal(a, b)):
                return False
        return _mask(self) == _mask(other)

    def __hash__(self) -> int:
        return hash(_canonical_json(self.canonical_form(True)))

    def canonical_form(self, large: bool) -> Any:
        """The canonical form: one mapping per agent (as chainsym always hashed a team) or,
        for a large team, the generator or the arrays' digests."""
        if not large:
            keys = [k for k in _FIELDS if k != "offset"]
            cols = {k: (None if getattr(self, k) is None else
                        [[repr(v) for v in r] for r in getattr(self, k).tolist()])
                    for k in keys}
            offs = (None if self.offset is None else
                    [[repr(v) for v in r] for r in self.offset.tolist()])
            out = []
            for j in range(self.m):
                d = {"name": self.names[j]}
                d.update({k: (None if cols[k] is None else cols[k][j]) for k in keys})
                if offs is not None and (self.has_offset is None or self.has_offset[j]):
                    d["offset"] = offs[j]
                out.append(d)
            return out
        out = {"m": self.m, "beta0": _row(self.beta0), "parameters": _row(self.parameters),
               "eps": _row(self.eps), "a_hat0": _row(self.a_hat0), "a_bar": _row(self.a_bar)}
        if self.generator is not None:
            out["generator"] = self.generator
        else:
            text = "\n".join(self.names)
            out["names"] = hashlib.sha256(text.encode()).hexdigest()
            out["init"] = _digest(self.init)
            if self.offset is not None:
                out["offset"] = _digest(self.offset)
                if self.has_offset is not None:
                    out["has_offset"] = hashlib.sha256(
                        np.packbits(self.has_offset).tobytes()).hexdigest()
        return out


def _names_equal(a: Sequence[str], b: Sequence[str]) -> bool:
    if isinstance(a, CountNames) or isinstance(b, CountNames):
        return a == b if isinstance(a, CountNames) else b == a
    return tuple(a) == tuple(b)


def _mask(t: Team) -> Any:
    return None if t.has_offset is None else t.has_offset.tobytes()


def _canonical_json(obj: Any) -> str:
    import json
    return json.dumps(obj, sort_keys=True, separators=(",", ":"))


@dataclass(frozen=True, eq=False)
class Edges:
    """The graph's links as arrays: ``src`` -> ``dst`` with weight ``w`` (a_{dst,src} = w).
    Iterating gives (from, to, weight) triples; ``generator`` is a generated graph's
    {kind, ...} (what a large team's hash holds)."""

    src: np.ndarray
    dst: np.ndarray
    w: np.ndarray
    generator: dict | None = None

    @classmethod
    def from_triples(cls, triples: Sequence[tuple[int, int, float]],
                     generator: dict | None = None) -> "Edges":
        t = list(triples)
        src = np.array([e[0] for e in t], dtype=np.int64)
        dst = np.array([e[1] for e in t], dtype=np.int64)
        w = np.array([e[2] for e in t], dtype=np.float64)
        return cls.of(src, dst, w, generator)

    @classmethod
    def of(cls, src, dst, w, generator: dict | None = None) -> "Edges":
        src = _readonly(np.ascontiguousarray(src, dtype=np.int64))
        dst = _readonly(np.ascontiguousarray(dst, dtype=np.int64))
        w = np.ascontiguousarray(np.broadcast_to(np.asarray(w, dtype=np.float64), src.shape))
        return cls(src, dst, _readonly(w), generator)

    def __len__(self) -> int:
        return int(self.src.size)

    def __getitem__(self, k):
        if isinstance(k, slice):
            return list(zip(self.src[k].tolist(), self.dst[k].tolist(), self.w[k].tolist()))
        return (int(self.src[k]), int(self.dst[k]), float(self.w[k]))

    def __iter__(self) -> Iterator[tuple[int, int, float]]:
        return zip(self.src.tolist(), self.dst.tolist(), self.w.tolist())

    def __eq__(self, other: object) -> bool:
        if isinstance(other, (tuple, list)):
            other = Edges.from_triples(other)
        if not isinstance(other, Edges):
            return NotImplemented
        return (np.array_equal(self.src, other.src) and np.array_equal(self.dst, other.dst)
                and np.array_equal(self.w, other.w))

    def __hash__(self) -> int:
        return hash(_canonical_json(self.canonical_form(True)))

    def canonical_form(self, large: bool) -> Any:
        if not large:
            return [[a, b, repr(w)] for a, b, w in self]
        if self.generator is not None:
            return {"generator": self.generator}
        return {"src": _digest(self.src, "<i8"), "dst": _digest(self.dst, "<i8"),
                "w": _digest(self.w)}


def leader_reach(m: int, pinned: np.ndarray, src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """Which of m agents the leader's state reaches (a bool array): a breadth-first search
    from the leader, node m, to the ``pinned`` agents and along the links src -> dst
    (sender -> receiver). Repeated links are summed as float weights, never dropped."""
    import scipy.sparse as sps
    from scipy.sparse.csgraph import breadth_first_order
    pinned = np.asarray(pinned, dtype=np.int64)
    s = np.concatenate([np.full(pinned.size, m, dtype=np.int64),
                        np.asarray(src, dtype=np.int64)])
    d = np.concatenate([pinned, np.asarray(dst, dtype=np.int64)])
    G = sps.csr_matrix((np.ones(s.size), (s, d)), shape=(m + 1, m + 1))
    order = breadth_first_order(G, m, directed=True, return_predecessors=False)
    seen = np.zeros(m + 1, dtype=bool)
    seen[order] = True
    return seen[:m]
