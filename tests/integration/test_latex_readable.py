"""The report's derived quantities: short enough to print, and equal to what the kernels
evaluate (the printed SymPy forms, their named subexpressions substituted back, against the
emitted CasADi functions and the unsimplified derivation at random points of the domain)."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
import sympy as sp

from chainsym.model.budget import OverTime, time_limited
from chainsym.report.latex import latex_document
from chainsym.report.latex_readable import (Readable, latex_math, readable_quantities,
                                            split_lines, symbol_names, visible_width,
                                            with_names)

ROOT = Path(__file__).resolve().parents[2]
BUNDLED = sorted(p.stem for p in (ROOT / "specs").glob("*.yaml"))
TOO_LONG = "too long to print"


def _expanded(value):
    return value.expanded() if isinstance(value, Readable) else value


def _draw(rng, ct, names):
    """A random point: configuration in the model's domain, the rest in [-1, 1]."""
    dom = {s: (lo, hi) for s, lo, hi in ct.domain}
    return {s: rng.uniform(*dom.get(s, (-1.0, 1.0))) for s in names}


def _derived(name: str):
    """(derivation, report quantities, report text) of the bundled spec ``name``."""
    import chainsym
    d = chainsym.derive(chainsym.load_spec(ROOT / "specs" / f"{name}.yaml"),
                        transversality=False)
    q = readable_quantities(d)
    return d, q, latex_document("t", {}, q, [], [], names=symbol_names(d))


def _against_kernel(d, q, points: int = 4) -> float:
    """max relative difference of the printed M~, C~, G~, B~, Y from the emitted
    'matrices' CasADi function at random (q, u, q', xi, xi') in the domain."""
    from chainsym.codegen.functions import emit
    fn = emit(d).functions["matrices"]
    ct, dyn = d.chained, d.dynamics
    params = [sp.Symbol(p, real=True) for p, _ in d.spec.model.parameters]
    values = [v for _, v in d.spec.model.parameters]
    rng = np.random.default_rng(7)
    worst = 0.0
    for _ in range(points):
        pt = _draw(rng, ct, list(ct.q) + list(ct.u) + list(dyn.dq) + list(dyn.xi)
                   + list(dyn.dxi))
        out = fn(q=[pt[s] for s in ct.q], u=[pt[s] for s in ct.u], dq=[pt[s] for s in dyn.dq],
                 xi=[pt[s] for s in dyn.xi], dxi=[pt[s] for s in dyn.dxi], c=values)
        sub = {**pt, **dict(zip(params, values))}
        for name in ("M_tilde", "C_tilde", "G_tilde", "B_tilde", "Y"):
            printed = np.array(sp.Matrix(_expanded(q[name])).subs(sub).evalf(), dtype=float)
            kernel = np.array(out[name]).reshape(printed.shape, order="F")
            scale = 1.0 + np.abs(kernel).max()
            worst = max(worst, float(np.abs(printed - kernel).max() / scale))
    return worst


def _against_derivation(d, q, points: int = 4) -> float:
    """max relative difference of every simplified form-A quantity from the unsimplified
    one of the derivation, at random points of the domain."""
    raw, ct = d.quantities(robot_coordinates=True), d.chained
    rng = np.random.default_rng(11)
    fixed = {sp.Symbol(p, real=True): v for p, v in d.spec.model.parameters}
    worst = 0.0
    for key in ("input_map", "T", "phi", "M_tilde", "C_tilde", "B_tilde", "Y"):
        if key not in q:
            continue
        a, b = sp.Matrix(_expanded(q[key])), sp.Matrix(raw[key])
        free = sorted((a.free_symbols | b.free_symbols) - set(fixed), key=str)
        for _ in range(points):
            sub = {**_draw(rng, ct, free), **fixed}
            va = np.array(a.subs(sub).evalf(), dtype=float)
            vb = np.array(b.subs(sub).evalf(), dtype=float)
            worst = max(worst, float(np.abs(va - vb).max() / (1 + np.abs(vb).max())))
    return worst


def test_paper_unicycle_report_prints_every_entry_and_equals_the_kernel():
    d, q, text = _derived("paper-unicycle")
    assert TOO_LONG not in text
    assert "\\dot{\\theta}" in text and "dtheta" not in text and "eps_{" not in text
    assert _against_derivation(d, q) < 1e-9
    assert _against_kernel(d, q) < 1e-9


@pytest.mark.slow
def test_car_like_report_is_short_and_equals_the_kernel():
    d, q, text = _derived("car-like")
    assert TOO_LONG not in text
    # the chained-coordinate form the report used to print is far longer
    chained = d.quantities()["C_tilde"][0, 0]
    printed = _expanded(q["C_tilde"])[0, 0]
    assert len(latex_math(printed)) * 20 < len(latex_math(chained))
    assert _against_kernel(d, q) < 1e-9


def test_named_subexpressions_expand_to_the_entries():
    x, y, t = sp.symbols("x y t", real=True)
    big = (sp.cos(t) ** 2 * x + sp.sin(t) * y + 3) / (x ** 2 + sp.tan(t) ** 2 + 1)
    m = sp.ImmutableMatrix([[big ** 2 * x + big, big * sp.sin(big)], [sp.exp(big), 0]])
    r = with_names(m)
    assert r.definitions and all(str(w).startswith("w_") for w, _ in r.definitions)
    assert [str(w) for w, _ in r.definitions] == [f"w_{k}" for k in
                                                  range(1, len(r.definitions) + 1)]
    assert sp.simplify(r.expanded() - m) == sp.zeros(2, 2)
    assert sum(len(latex_math(e)) for e in r.entries) < sum(len(latex_math(e)) for e in m)
    doc = latex_document("t", {}, {"C_tilde": r}, [], [])
    assert "where" in doc and "w_{1} = " in doc.replace("w_{1} &= ", "w_{1} = ")


def test_a_long_sum_is_broken_over_lines_of_the_width():
    x, t = sp.symbols("x t", real=True)
    e = sum(sp.cos(k * t) * x ** k / (k + 1) for k in range(1, 30))
    lines = split_lines(e, 70)
    assert len(lines) > 3 and all(visible_width(ln) <= 70 for ln in lines)
    assert all(ln.startswith(("+ ", "- ")) for ln in lines[1:])
    doc = latex_document("t", {}, {"chi": sp.ImmutableMatrix([[e]])}, [], [])
    assert TOO_LONG not in doc and "\\begin{align*}" in doc and "&\\quad +" in doc


def test_time_limited_stops_a_long_computation_and_keeps_no_timer():
    import signal
    start = time.monotonic()
    with pytest.raises(OverTime):
        with time_limited(0.2):
            while True:
                sum(range(1000))
    assert time.monotonic() - start < 2.0
    assert signal.getitimer(signal.ITIMER_REAL)[0] == 0.0
    with time_limited(5.0):
        pass
    assert signal.getitimer(signal.ITIMER_REAL)[0] == 0.0


@pytest.mark.slow
@pytest.mark.parametrize("name", BUNDLED)
def test_no_bundled_spec_has_an_entry_too_long_to_print(name):
    d, q, text = _derived(name)
    assert TOO_LONG not in text
    if d.chained is not None:
        assert _against_derivation(d, q) < 1e-9
