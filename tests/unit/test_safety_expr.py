"""Hostile input within the length limits: expression budgets, spec names, spec files.

* Expressions whose expansion, derivative or printed form would take SymPy minutes and
  gigabytes are refused within seconds, with one line naming the field (exit 2); error
  lines are cut to a few hundred characters; no RecursionError escapes the derivation.
* Reasonable larger models (a car-like robot with tan and 1/cos**3 in an n = 4 chained
  form) still derive.
* Names are validated with fullmatch (no trailing newline); only regular files (or the
  pipe on stdin) are read as specs, so a FIFO cannot block the loader.

The wall-clock bounds are robustness bounds (the unguarded cases ran for minutes), not
performance targets.
"""

from __future__ import annotations

import os
import re
import stat
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import sympy as sp

from chainsym import cli
from chainsym.errors import SpecError
from chainsym.specfile import load_spec, load_spec_text
from chainsym.specfile.expr import parse_expr_safe
from chainsym.model.symbols import sym
from chainsym.derivation import numeric
from chainsym.model import budget, evaluate
from chainsym.derivation.derive import derive

ROOT = Path(__file__).resolve().parents[2]
UNICYCLE = (ROOT / "specs" / "paper-unicycle.yaml").read_text()
STATE = 'state: ["-theta", "X*cos(theta) + Y*sin(theta)", "-X*sin(theta) + Y*cos(theta)"]'
KIN_X = '    X: "u1*cos(theta) + P*sin(theta)"\n'
LINE_RE = re.compile(r"^chainsym: spec error: \S+.*: .+ \(fix: .+\)$")
#: A generous bound for one `chainsym check` subprocess on a hostile spec.
WALL = 20.0


def _with_state(extra: str) -> str:
    assert STATE in UNICYCLE
    return UNICYCLE.replace(STATE, f'state: ["-theta", "X*cos(theta) + Y*sin(theta) + '
                                   f'{extra}", "-X*sin(theta) + Y*cos(theta)"]')


def _trig_kinematics(terms: int = 59) -> str:
    assert KIN_X in UNICYCLE
    trig = " + ".join(f"sin({k}*(X+theta))" for k in range(1, terms + 1))
    return UNICYCLE.replace(KIN_X, f'    X: "u1*cos(theta) + P*sin(theta) + P*({trig})"\n')


HOSTILE = {
    "expand-product": (_with_state("1e-9*(X+Y+theta+1)**64*(X-Y+theta+2)**64"),
                       "model.chained.state[1]", "too large to derive with"),
    "power-tower": (_with_state("X" + "**X" * 59), "model.chained.state[1]",
                    "too large to derive with"),
    "trig-sum": (_trig_kinematics(), "model.kinematics.X", "too large to derive with"),
}


def _run(args, tmp_path, **kw):
    env = dict(os.environ, CHAINSYM_GENERATED=str(tmp_path / "gen"),
               PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    t0 = time.monotonic()
    r = subprocess.run([sys.executable, "-m", "chainsym", *args], cwd=tmp_path, env=env,
                       capture_output=True, text=True, timeout=120, **kw)
    return r, time.monotonic() - t0


def _one_line(stderr: str, path: str, message: str) -> str:
    assert "Traceback" not in stderr, stderr[-2000:]
    lines = stderr.splitlines()
    assert len(lines) == 1, stderr[:2000]
    line = lines[0]
    assert LINE_RE.match(line), line[:2000]
    assert line.startswith(f"chainsym: spec error: {path}"), line[:500]
    assert message in line, line[:2000]
    return line


# ---- reproduction 9: hostile expressions within the length limits ------------------------
@pytest.mark.parametrize("case", sorted(HOSTILE))
def test_hostile_expression_is_refused_quickly_on_one_line(case, tmp_path):
    text, path, message = HOSTILE[case]
    spec = tmp_path / "hostile.yaml"
    spec.write_text(text)
    r, seconds = _run(["check", str(spec)], tmp_path)
    assert r.returncode == 2, (r.stdout[-500:], r.stderr[-2000:])
    line = _one_line(r.stderr, path, message)
    assert len(line) < 800, len(line)
    assert seconds < WALL, f"{case}: {seconds:.1f} s"
    assert not (tmp_path / "gen").exists()


def test_expansion_estimate_counts_multinomial_terms():
    X, Y, th = sym("X"), sym("Y"), sym("theta")
    terms, _ = budget.expansion_estimate((X + Y + th + 1) ** 64)
    assert terms == pytest.approx(47905)          # C(67, 3), exactly len(expand(...).args)
    small = (X + Y + 1) ** 3
    assert budget.expansion_estimate(small)[0] == len(sp.expand(small).args) == 10
    product, _ = budget.expansion_estimate((X + Y + th + 1) ** 64 * (X - Y + th + 2) ** 64)
    assert product > 2e9
    trig, _ = budget.expansion_estimate(sp.sin(3 * X + 2 * Y))
    assert trig >= len(sp.expand(sp.expand_trig(sp.sin(3 * X + 2 * Y))).args)
    assert budget.tree_size(X * Y + 1) == 5   # Add(1, Mul(X, Y)): 2 + 3 nodes


def test_simplify_quick_takes_the_cheap_route_past_its_budget():
    X, Y, th = sym("X"), sym("Y"), sym("theta")
    big = (X + Y + th + 1) ** 64 * (X - Y + th + 2) ** 64 + sp.sin(th) ** 2 + sp.cos(th) ** 2
    t0 = time.monotonic()
    assert numeric.simplify_quick(big) == big     # unchanged, not expanded
    assert time.monotonic() - t0 < 5
    assert numeric.simplify_quick(sp.sin(th) ** 2 + sp.cos(th) ** 2 + X) == X + 1


@pytest.mark.parametrize("text", ["1e-9*(X+Y+theta+1)**64", "(X+Y+theta)**40*(X-Y)**30",
                                  " + ".join(f"sin({k}*(X+theta))" for k in range(1, 60))])
def test_parser_refuses_expansions_over_budget(text):
    allowed = {n: sym(n) for n in ("X", "Y", "theta")}
    with pytest.raises(SpecError, match="too large to derive with") as info:
        parse_expr_safe(text, allowed, "model.chained.state[1]", 7)
    line = str(info.value)
    assert line.startswith("model.chained.state[1] (line 7): ") and "(fix: " in line
    assert "\n" not in line and len(line) < 600


@pytest.mark.parametrize("text", ["(X + Y)**10", "(X + Y + theta + 1)**6",
                                  "sin(10*theta)*cos(5*X) + tan(theta)**3",
                                  "tan(phi)/(l*cos(theta)**3)", "X**X + exp(-(X**2 + Y**2))",
                                  " + ".join(f"sin({k}*theta)" for k in range(1, 20))])
def test_parser_accepts_reasonable_larger_expressions(text):
    allowed = {n: sym(n) for n in ("X", "Y", "theta", "phi", "l")}
    parse_expr_safe(text, allowed, "p")


CAR = """\
format: chainsym/1
name: car-like
model:
  parameters: {m: 10.0, I: 5.0, l: 1.2}
  inertia_parameters: [m, I]
  configuration: [X, Y, theta, phi]
  velocities: [u1, u2]
  inputs: [tau1, tau2]
  disturbances:
    P: {expr: "0.1*sin(t)", bound: 0.1}
  kinematics:
    X: "u1*cos(theta)"
    Y: "u1*sin(theta) + P"
    theta: "u1*tan(phi)/l"
    phi: "u2"
  dynamics:
    mass_matrix: [["m", 0], [0, "I"]]
    input_matrix: [[1, 0], [0, 1]]
  chained:
    state: ["X", "tan(phi)/(l*cos(theta)**3)", "tan(theta)", "Y"]
    input: ["u1*cos(theta)",
            "u2/(l*cos(phi)**2*cos(theta)**3) + 3*tan(phi)**2*sin(theta)*u1/(l**2*cos(theta)**4)"]
team:
  agents:
    - {name: a1, q0: [0.1, 0.2, 0.1, 0.05]}
    - {name: a2, q0: [-0.1, 0.3, -0.1, 0.0]}
graph:
  edges: [[a1, a2]]
  leader: {a1: 1.0}
leader:
  q0: [0, 0, 0, 0]
  velocities: {u1: "0.3", u2: "0.1*cos(t)"}
controller:
  law: kinematic
  eps: [0.15, 0.3]
  gamma: auto
  delta: auto
simulation:
  t_final: 1.0
  dt: 1.0e-3
"""


def test_car_like_n4_model_still_derives():
    """tan(phi)/(l cos(theta)**3) and tan(theta) in an n = 4 chained form: within every
    budget, derived exactly as before the budgets existed."""
    spec = load_spec_text(CAR)
    t0 = time.monotonic()
    d = derive(spec, transversality=False)
    assert time.monotonic() - t0 < 30
    checks = {c.name: c for c in d.checks}
    assert checks["chained form"].passed
    assert checks["inverse transform"].figure == "found"
    assert checks["Property 2 (linear in a)"].passed
    assert d.chained is not None and d.chained.inverse_map is not None
    # T = S^-1 was simplified as usual, not left unexpanded by the budget
    assert budget.expansion_estimate(d.chained.T)[1] < 2000


@pytest.mark.parametrize("name", ["paper-unicycle.yaml", "chained4.yaml"])
def test_bundled_specs_are_within_budget(name):
    d = derive(load_spec(ROOT / "specs" / name), transversality=False)
    assert d.passed


# ---- no RecursionError escapes --------------------------------------------------------------
@pytest.mark.slow
def test_numeric_checks_survive_expressions_too_large_for_lambdify():
    x, y = sp.symbols("x y")
    big = sp.Add(*[sp.sin(k * x) * y for k in range(1, 4001)])   # lambdify: RecursionError
    fn = numeric.numpy_function([x, y], big)
    value = float(fn(0.3, 0.7))
    exact = 0.7 * float(np.sum(np.sin(0.3 * np.arange(1, 4001))))
    assert value == pytest.approx(exact, rel=1e-9, abs=1e-9)
    assert numeric.max_abs_at_random(big - big.subs(y, y), [x, y]) == 0.0
    assert np.isfinite(numeric.max_abs_at_random(big, [x, y]))


def test_tree_function_agrees_with_lambdify():
    x, y = sp.symbols("x y")
    m = sp.Matrix([[sp.sin(x) * y ** 2 + sp.atan2(y, x), sp.exp(-x) / (1 + y ** 2)],
                   [sp.Abs(x - y) * sp.sign(y) + sp.pi, sp.tan(x) ** 3 * sp.sqrt(y ** 2 + 1)]])
    f, g = evaluate.tree_function([x, y], m), sp.lambdify([x, y], m, "numpy")
    for point in ((0.3, -0.7), (1.1, 0.4)):
        assert np.allclose(f(*point), g(*point), rtol=1e-13, atol=1e-13)
    assert f(0.3, np.array([0.1, 0.2, 0.3])).shape == (2, 2, 3)


def test_recursion_in_the_derivation_is_a_spec_error(monkeypatch):
    from chainsym.derivation import derive as derive_mod

    def deep(*_a, **_k):
        raise RecursionError("maximum recursion depth exceeded")

    monkeypatch.setattr(derive_mod, "derive_chained", deep)
    with pytest.raises(SpecError, match="too large to derive with") as info:
        derive(load_spec(ROOT / "specs" / "paper-unicycle.yaml"), transversality=False)
    assert info.value.path == "model" and info.value.exit_status == 2


# ---- error lines are capped -----------------------------------------------------------------
def test_error_lines_show_at_most_a_few_hundred_characters():
    err = SpecError("model.chained.state", "residual = " + "X**(" * 100_000, "fix it", 3)
    line = str(err)
    assert len(line) < 500 and "\n" not in line
    assert "(399,711 more characters)" in line and line.endswith("(fix: fix it)")
    assert str(SpecError("a", "short", "hint")) == "a: short (fix: hint)"


def test_printed_expressions_in_derivation_errors_are_cut():
    from chainsym.derivation.chained import SHOWN_CHARS, brief
    X = sym("X")
    text = brief(sp.Add(*[X ** k for k in range(1, 400)]))
    assert len(text) < SHOWN_CHARS + 60 and "more characters)" in text
    assert brief([X + 1, X]) == "[X + 1, X]"


# ---- reproduction 12: names and spec files ------------------------------------------------
@pytest.mark.parametrize("old,new,path", [
    ("name: paper-unicycle\n", 'name: "paper-unicycle\\n"\n', "name"),
    ("- {name: r1,", '- {name: "r1\\n",', "team.agents[0].name"),
    ("configuration: [X, Y, theta]", 'configuration: [X, Y, "theta\\n"]',
     "model.configuration[2]"),
    ("parameters: {m: 10.0, I: 5.0, R: 0.05, L: 0.25}",
     'parameters: {m: 10.0, I: 5.0, R: 0.05, "L\\n": 0.25}', "model.parameters.L"),
])
def test_trailing_newline_in_a_name_is_refused(old, new, path):
    assert old in UNICYCLE
    with pytest.raises(SpecError) as info:
        load_spec_text(UNICYCLE.replace(old, new, 1))
    assert info.value.path.startswith(path), info.value.path
    assert "\n" not in str(info.value)


def test_trailing_newline_name_writes_no_cache_folder(tmp_path, monkeypatch, capsys):
    spec = tmp_path / "nl.yaml"
    spec.write_text(UNICYCLE.replace("name: paper-unicycle\n", 'name: "paper-unicycle\\n"\n'))
    monkeypatch.setenv("CHAINSYM_GENERATED", str(tmp_path / "gen"))
    monkeypatch.chdir(tmp_path)
    assert cli.main(["generate", str(spec)]) == 2
    _one_line(capsys.readouterr().err, "name", "invalid name 'paper-unicycle\\n'")
    assert not (tmp_path / "gen").exists()


def test_yaml_core_schema_tags_do_not_accept_a_trailing_newline():
    base = UNICYCLE.replace("directed: false", 'directed: !!bool "false\\n"')
    with pytest.raises(SpecError, match="is not a boolean"):
        load_spec_text(base)


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no FIFOs here")
def test_fifo_spec_is_refused_without_blocking(tmp_path):
    fifo = tmp_path / "spec.yaml"
    os.mkfifo(fifo)
    r, seconds = _run(["check", str(fifo)], tmp_path, stdin=subprocess.DEVNULL)
    assert r.returncode == 2, r.stderr
    _one_line(r.stderr, "<file>", "FIFO")
    assert str(fifo) in r.stderr and seconds < WALL


def test_directory_spec_is_one_line(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("CHAINSYM_GENERATED", str(tmp_path / "gen"))
    assert cli.main(["check", str(tmp_path)]) == 2
    _one_line(capsys.readouterr().err, "<file>", "it is a directory")


def test_device_spec_is_one_line(capsys):
    assert cli.main(["check", os.devnull]) == 2
    _one_line(capsys.readouterr().err, "<file>", "a device, not a regular file")


def test_unreadable_spec_is_one_line(tmp_path, monkeypatch, capsys):
    spec = tmp_path / "spec.yaml"
    spec.write_text(UNICYCLE)
    if os.geteuid() != 0:                      # root reads any file: simulate EACCES instead
        spec.chmod(0)
    else:
        real_open = os.open

        def denied(path, *args, **kwargs):
            if os.fspath(path) == str(spec):
                raise PermissionError(13, "Permission denied", str(spec))
            return real_open(path, *args, **kwargs)

        monkeypatch.setattr(os, "open", denied)
    try:
        assert cli.main(["check", str(spec)]) == 2
        _one_line(capsys.readouterr().err, "<file>", "Permission denied")
    finally:
        spec.chmod(stat.S_IRUSR | stat.S_IWUSR)


@pytest.mark.slow
def test_stdin_pipe_is_read_and_dash_is_not_special(tmp_path):
    """`chainsym check /dev/stdin` reads a pipe on stdin; `-` is an ordinary (missing) path;
    a terminal or device on stdin is refused, not waited for."""
    r, _ = _run(["check", "/dev/stdin"], tmp_path,
                input=(ROOT / "specs" / "chained4.yaml").read_text())
    assert r.returncode == 0, r.stderr
    assert "all checks pass" in r.stdout
    r, _ = _run(["check", "-"], tmp_path, stdin=subprocess.DEVNULL)
    assert r.returncode == 2
    _one_line(r.stderr, "SPEC", "no such file: -")
    r, _ = _run(["check", "/dev/stdin"], tmp_path, stdin=subprocess.DEVNULL)
    assert r.returncode == 2
    _one_line(r.stderr, "<file>", "not a regular file")
