"""The communication graph as sparse data (never a dense m x m matrix).

Rows are receivers: row j lists the agents i that j hears, with a_ji. An undirected edge
contributes to both rows. b_j are the leader weights.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from ..model.spec import Graph
from ..model.team import leader_reach


@dataclass(frozen=True)
class CSRGraph:
    m: int
    rowptr: np.ndarray     # int64, m + 1
    col: np.ndarray        # int64
    w: np.ndarray          # float64
    b: np.ndarray          # float64, m

    @property
    def n_edges(self) -> int:
        return int(self.col.size)

    def exchange(self, Z: np.ndarray, xd: np.ndarray) -> np.ndarray:
        """e_j = sum_i a_ji (z_j - z_i) + b_j (z_j - x_d) for Z of shape m x n (the driver's
        exchange, for the Python-side engines and checks)."""
        A = self.scipy()
        return Z * self._diagonal[:, None] - A @ Z - np.outer(self.b, xd)

    @functools.cached_property
    def _diagonal(self) -> np.ndarray:
        """sum_i a_ji + b_j per receiver j."""
        return np.asarray(self.scipy().sum(axis=1)).ravel() + self.b

    def gershgorin_bound(self) -> float:
        """An upper bound on |lambda| of L + diag(b): max_j (2 d_j + b_j)."""
        d = np.zeros(self.m)
        if self.col.size:
            rows = np.repeat(np.arange(self.m), np.diff(self.rowptr))
            np.add.at(d, rows, self.w)
        return float(np.max(2 * d + self.b)) if self.m else 0.0

    def reachable(self) -> np.ndarray:
        """Which agents the leader's state reaches, directly (b_j > 0) or through agents
        they hear (a breadth-first search from the leader along sender -> receiver links)."""
        rows = np.repeat(np.arange(self.m), np.diff(self.rowptr))   # sender col -> receiver
        return leader_reach(self.m, np.flatnonzero(self.b > 0), self.col, rows)

    def scipy(self):
        """The matrix A = (a_ji) as a SciPy CSR matrix (made once)."""
        return self._scipy

    @functools.cached_property
    def _scipy(self):
        import scipy.sparse as sps
        return sps.csr_matrix((self.w, self.col, self.rowptr), shape=(self.m, self.m))


def build_csr(graph: Graph, m: int) -> CSRGraph:
    """The receiver-row CSR of ``graph`` over m agents (array operations only; an undirected
    link is entered in both rows, the (to, from) entry before the (from, to) one)."""
    e = graph.edges
    if graph.directed:
        recv_a, send_a, w_a = e.dst, e.src, e.w
    else:
        k = len(e)
        recv_a, send_a = np.empty(2 * k, dtype=np.int64), np.empty(2 * k, dtype=np.int64)
        recv_a[0::2], recv_a[1::2] = e.dst, e.src
        send_a[0::2], send_a[1::2] = e.src, e.dst
        w_a = np.repeat(e.w, 2)
    recv_a = np.asarray(recv_a, dtype=np.int64)
    send_a = np.asarray(send_a, dtype=np.int64)
    w_a = np.asarray(w_a, dtype=np.float64)
    order = np.lexsort((send_a, recv_a))
    recv_a, send_a, w_a = recv_a[order], send_a[order], w_a[order]
    counts = np.bincount(recv_a, minlength=m) if recv_a.size else np.zeros(m, dtype=np.int64)
    rowptr = np.zeros(m + 1, dtype=np.int64)
    np.cumsum(counts, out=rowptr[1:])
    b = np.zeros(m)
    if graph.leader:
        j, w = zip(*graph.leader)
        np.add.at(b, np.asarray(j, dtype=np.int64), np.asarray(w, dtype=np.float64))
    return CSRGraph(m, rowptr, send_a, w_a, b)
