"""Operation budgets: size estimates of SymPy expressions, taken before anything expands.

SymPy's ``expand`` and ``expand_trig`` run in time proportional to the size of their result,
which can be astronomic for a short text (``(X + Y + theta + 1)**64`` has 47,905 terms, a
product of two such powers 2.3e9). chainsym estimates that size from the expression tree, in
time linear in the tree, and refuses or takes a cheaper route when the estimate exceeds a
budget:

* ``expansion_estimate(e)`` -> (terms, nodes) of ``expand(expand_trig(e))``: products
  multiply term counts, an integer power ``s**k`` of a sum of ``m`` terms has
  ``C(k + m - 1, m - 1)`` terms, ``sin/cos/tan`` of a sum ``c1 a1 + ... + cm am`` expand to
  about ``2**(m - 1) * prod(|ci| // 2 + 1)`` terms; functions and symbolic powers count as
  single factors of their (expanded) argument's size. Shared subtrees count once per use,
  as in the printed result.
* ``tree_size(e)``: the number of nodes of ``e`` counted as a tree (shared subtrees once per
  use), the size of its printed form up to a constant.

Both saturate at ``CAP`` and never recurse into SymPy; an expression too deep for Python's
recursion limit counts as ``CAP``.

``time_limited(seconds)`` bounds wall time where sizes cannot be estimated in advance (how
long ``sympy.simplify`` takes on an expression of a given size varies by orders of
magnitude): the block is interrupted with ``OverTime`` when its time is up.
"""

from __future__ import annotations

import contextlib
import math
import signal
import threading
import time
from typing import Iterable

import sympy as sp

#: Saturation value of every estimate.
CAP = 1e30

_TRIG = (sp.sin, sp.cos, sp.tan, sp.cot, sp.sec, sp.csc)


def _monomials(power: int, terms: float) -> float:
    """Number of monomials of degree ``power`` in ``terms`` summands: C(power + terms - 1,
    power), in floating point (saturating)."""
    if terms <= 1 or power <= 0:
        return 1.0
    if terms >= CAP:
        return CAP
    log = math.lgamma(power + terms) - math.lgamma(terms) - math.lgamma(power + 1)
    if log > math.log(CAP):
        return CAP
    return float(round(math.exp(log))) if log < 30 else math.exp(log)


def _cap(value: float) -> float:
    return CAP if not value < CAP else value


def _integer_coefficient(term: sp.Expr) -> int:
    coeff = term.as_coeff_Mul()[0]
    if coeff.is_Integer:
        return min(abs(int(coeff)), 10 ** 6)
    return 1


def expansion_estimate(expr: sp.Basic) -> tuple[float, float]:
    """(terms, nodes) of ``expand(expand_trig(expr))``, estimated without expanding."""
    memo: dict[sp.Basic, tuple[float, float]] = {}

    def walk(node: sp.Basic) -> tuple[float, float]:
        hit = memo.get(node)
        if hit is not None:
            return hit
        if not node.args:
            out = (1.0, 1.0)
        elif node.is_Add:
            parts = [walk(a) for a in node.args]
            out = (_cap(math.fsum(t for t, _ in parts)), _cap(math.fsum(s for _, s in parts)))
        elif node.is_Mul:
            parts = [walk(a) for a in node.args]
            terms = _cap(math.prod(t for t, _ in parts))
            per_term = math.fsum(s / t for t, s in parts)
            out = (terms, _cap(terms * per_term))
        elif node.is_Pow:
            base, exp = node.args
            bt, bs = walk(base)
            et, es = walk(exp)
            if exp.is_Rational and abs(exp) >= 1:
                k = min(int(abs(exp)), 10 ** 6)           # floor(|p/q|): the multinomial part
                terms = _monomials(k, bt)
                size = _cap(terms * (min(k, bt) * (bs / bt) + 2))
                out = (1.0, size) if exp < 0 else (terms, size)
            else:
                # symbolic exponent: x**(a + b) -> x**a * x**b, one factor per summand
                out = (1.0, _cap(bs * max(et, 1.0) + es))
        elif isinstance(node, _TRIG):
            arg = node.args[0]
            at, as_ = walk(arg)
            summands = sp.Add.make_args(arg)
            terms = 2.0 ** min(len(summands) - 1, 100)
            for term in summands:
                terms *= _integer_coefficient(term) // 2 + 1
            terms = _cap(terms)
            out = (terms, _cap(terms * 3 * len(summands) + as_))
        else:
            parts = [walk(a) for a in node.args]
            out = (1.0, _cap(1 + math.fsum(s for _, s in parts)))
        memo[node] = out
        return out

    try:
        if isinstance(expr, sp.MatrixBase):
            parts = [walk(e) for e in expr]
            return (_cap(math.fsum(t for t, _ in parts)), _cap(math.fsum(s for _, s in parts)))
        return walk(expr)
    except RecursionError:
        return CAP, CAP


def tree_size(expr: sp.Basic) -> float:
    """Number of nodes of ``expr`` counted as a tree (saturating at ``CAP``)."""
    memo: dict[sp.Basic, float] = {}

    def walk(node: sp.Basic) -> float:
        hit = memo.get(node)
        if hit is None:
            hit = _cap(1 + math.fsum(walk(a) for a in node.args))
            memo[node] = hit
        return hit

    try:
        if isinstance(expr, sp.MatrixBase):
            return _cap(math.fsum(walk(e) for e in expr))
        return walk(expr)
    except RecursionError:
        return CAP


def largest(exprs: Iterable[sp.Basic]) -> tuple[int, float, float]:
    """(index, terms, nodes) of the entry with the largest expansion estimate."""
    best = (0, 0.0, 0.0)
    for i, e in enumerate(exprs):
        terms, nodes = expansion_estimate(e)
        if (terms, nodes) > best[1:]:
            best = (i, terms, nodes)
    return best


def count(value: float) -> str:
    """A size for messages: ``47,905`` or ``2.3e+09``."""
    return f"{value:,.0f}" if value < 1e7 else f"{value:.2g}"


class OverTime(Exception):
    """Raised inside ``time_limited`` when its seconds are up (caught by its caller)."""


@contextlib.contextmanager
def time_limited(seconds: float):
    """Run the block for at most ``seconds`` of wall time, then raise ``OverTime`` in it.

    SymPy cannot be told to stop, so the limit is a timer signal (``SIGALRM``), available
    only in the main thread of a POSIX process; elsewhere the block runs unlimited and its
    caller's size guards are the only bound. A limit already running outside is kept: the
    inner one ends no later than the outer one would, and the outer timer is restarted
    with what is left of it afterwards."""
    usable = (hasattr(signal, "setitimer") and seconds > 0
              and threading.current_thread() is threading.main_thread())
    if not usable:
        yield
        return
    outer_left = signal.getitimer(signal.ITIMER_REAL)[0]
    outer_handler = signal.getsignal(signal.SIGALRM)
    if outer_left and outer_left < seconds:
        yield                       # the outer limit is the tighter one: let it fire
        return
    start = time.monotonic()

    def _expire(signum, frame):
        raise OverTime(f"over {seconds:g} s")

    signal.signal(signal.SIGALRM, _expire)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, outer_handler)
        if outer_left:
            left = outer_left - (time.monotonic() - start)
            signal.setitimer(signal.ITIMER_REAL, max(left, 1e-3))
