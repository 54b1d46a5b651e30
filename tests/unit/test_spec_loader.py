"""Tests of the spec loader: safe YAML, the expression language and schema validation."""

from __future__ import annotations

import builtins
import copy
import importlib
import os
import re
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np
import pytest
import sympy as sp
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from chainsym.errors import SpecError
from chainsym.specfile import load_spec, load_spec_text, parse_expr_safe
from chainsym.model.spec import FormA, FormB
from chainsym.model.symbols import T_SYM, sym
from chainsym.specfile.yamlsafe import read_yaml_text

ROOT = Path(__file__).resolve().parents[2]
UNICYCLE = ROOT / "specs" / "paper-unicycle.yaml"
CHAINED4 = ROOT / "specs" / "chained4.yaml"


def unicycle() -> dict[str, Any]:
    return yaml.safe_load(UNICYCLE.read_text())


def chained() -> dict[str, Any]:
    return yaml.safe_load(CHAINED4.read_text())


def dump(data: Any) -> str:
    return yaml.safe_dump(data, sort_keys=False)


def edited(base: Callable[[], dict[str, Any]], edit: Callable[[dict[str, Any]], Any]) -> str:
    data = copy.deepcopy(base())
    edit(data)
    return dump(data)


def expect_error(text: str, path: str, fragment: str) -> SpecError:
    with pytest.raises(SpecError) as info:
        load_spec_text(text)
    err = info.value
    assert err.path == path, str(err)
    assert fragment in err.message, str(err)
    assert "\n" not in str(err)
    return err


def counted(kind: str, count: int = 7, **graph: Any) -> dict[str, Any]:
    data = unicycle()
    data["team"] = {"count": count,
                    "initial": {"seed": 3, "box": [[-2, 2], [-2, 2], [-3.14, 3.14]]}}
    data["graph"] = {"kind": kind, "leader": {"r1": 1.0}, **graph}
    return data


# ------------------------------------------------------------------------- bundled specs


def _pins(data: dict[str, Any], names: list[str]) -> tuple[tuple[int, float], ...]:
    return tuple(sorted((names.index(k), float(v)) for k, v in data["graph"]["leader"].items()))


def _eps(value: Any) -> tuple[float, ...]:
    return tuple(float(v) for v in value) if isinstance(value, list) else (float(value),)


def test_unicycle_loads() -> None:
    """Structure is fixed; values (tuned by the project) are read back from the YAML."""
    raw = unicycle()
    spec = load_spec(UNICYCLE)
    assert spec.source == str(UNICYCLE)
    assert isinstance(spec.model, FormA)
    assert spec.form == "A" and spec.n == 3 and spec.m == 5
    assert spec.model.parameter_names == ("m", "I", "R", "L")
    assert spec.model.inertia_parameters == ("m", "I")
    defaults = raw["model"]["parameters"]
    for agent, raw_agent in zip(spec.agents, raw["team"]["agents"]):
        values = {**defaults, **raw_agent.get("parameters", {})}
        assert agent.parameters == tuple(float(values[p]) for p in ("m", "I", "R", "L"))
        assert agent.init == tuple(float(v) for v in raw_agent["q0"])
        assert agent.eps == _eps(raw_agent.get("eps", raw["controller"]["eps"]))
        assert agent.beta0 == (0.0,)
        assert len(agent.a_hat0 or ()) == 2 and len(agent.a_bar or ()) == 2
    names = [a["name"] for a in raw["team"]["agents"]]
    assert spec.graph.directed is bool(raw["graph"].get("directed", False))
    assert len(spec.graph.edges) == len(raw["graph"]["edges"])
    for (a, b, w), edge in zip(spec.graph.edges, raw["graph"]["edges"]):
        assert (names[a], names[b]) == (edge[0], edge[1])
        assert w == (float(edge[2]) if len(edge) == 3 else 1.0)
    assert spec.graph.leader == _pins(raw, names)
    assert spec.controller.gamma is None and spec.controller.delta is None
    assert spec.controller.K == tuple(float(k) for k in raw["controller"]["K"])
    theta, u1, P = sym("theta"), sym("u1"), sym("P")
    assert spec.model.kinematics[2] == sym("u2")
    assert spec.model.kinematics[0] == u1 * sp.cos(theta) + P * sp.sin(theta)
    assert spec.model.disturbances[0].expr == sp.sin(T_SYM) / 5
    assert spec.model.disturbances[0].bound == sp.Rational(1, 5)
    assert spec.model.mass_matrix == sp.Matrix([[sym("m"), 0], [0, sym("I")]])
    assert spec.model.gravity.shape == (2, 1)
    assert spec.model.chained_input == (-sym("u2"), u1 + sym("x3") * sym("u2"))
    assert all(v.free_symbols <= {T_SYM} for v in spec.leader.velocities)
    sim = raw["simulation"]
    assert spec.simulation.steps == round(sim["t_final"] / sim["dt"])


def test_chained4_loads() -> None:
    raw = chained()
    spec = load_spec(str(CHAINED4))
    assert isinstance(spec.model, FormB)
    assert spec.n == 4 and spec.m == 4 and spec.form == "B"
    assert spec.controller.gamma is None and spec.controller.law == "kinematic"
    for agent, raw_agent in zip(spec.agents, raw["team"]["agents"]):
        assert agent.eps == _eps(raw_agent.get("eps", raw["controller"]["eps"]))
        assert len(agent.eps) == 2
        assert agent.beta0 == tuple(float(v) for v in raw_agent.get("beta0", [0, 0]))
        assert agent.a_hat0 is None and agent.a_bar is None and agent.parameters == ()
    names = [a["name"] for a in raw["team"]["agents"]]
    assert spec.graph.directed is True
    assert [(names[a], names[b]) for a, b, _ in spec.graph.edges] == [
        tuple(e[:2]) for e in raw["graph"]["edges"]]
    assert spec.graph.leader == _pins(raw, names)
    (unc,) = spec.model.uncertainty
    assert unc.index == 2 and unc.bound == sp.Abs(sym("x2")) / 10
    # the method (rk4, the only one) is validated, not stored
    assert raw["simulation"].get("method", "rk4") == "rk4"
    assert not hasattr(spec.simulation, "method")
    assert spec.simulation.initial_velocity == raw["simulation"].get("initial_velocity",
                                                                     "rest")


def test_import_from_package_root() -> None:
    cwd = os.getcwd()
    try:
        os.chdir(ROOT)
        assert load_spec("specs/paper-unicycle.yaml").name == "paper-unicycle"
    finally:
        os.chdir(cwd)


# ---------------------------------------------------------------------------- hashing


def test_hash_stable_across_loads_and_formatting() -> None:
    first, second = load_spec(UNICYCLE), load_spec(UNICYCLE)
    assert first.hash == second.hash
    data = unicycle()
    reordered: dict[str, Any] = {}
    for key in reversed(list(data)):
        value = data[key]
        if key in ("controller", "simulation", "graph", "leader"):
            value = dict(reversed(list(value.items())))
        if key == "team":
            value = {"agents": [dict(reversed(list(a.items()))) for a in value["agents"]]}
        reordered[key] = value
    text = "# a comment\n\n" + yaml.safe_dump(reordered, sort_keys=False, indent=4,
                                             default_flow_style=False)
    text = text.replace("\n", "   # trailing comment\n", 3)
    assert load_spec_text(text).hash == first.hash


def test_hash_changes_with_values() -> None:
    base = load_spec(UNICYCLE).hash
    dt = edited(unicycle, lambda d: d["simulation"].update(dt=2.0e-3))
    vel = edited(unicycle, lambda d: d["leader"]["velocities"].update(u1="0.6"))
    mass = edited(unicycle, lambda d: d["team"]["agents"][0]["parameters"].update(m=10.5))
    hashes = {base, load_spec_text(dt).hash, load_spec_text(vel).hash,
              load_spec_text(mass).hash}
    assert len(hashes) == 4


def test_source_is_not_hashed() -> None:
    text = UNICYCLE.read_text()
    assert load_spec_text(text, source="a").hash == load_spec_text(text, source="b").hash
    assert load_spec_text(text, source="a").source == "a"


# ------------------------------------------------------------------------------- YAML


def test_yaml_syntax_error_has_line() -> None:
    text = "format: chainsym/1\nname: x\nmodel:\n  a: [1, 2\n  b: 3\nteam: {\n"
    err = expect_error(text, "<yaml>", "YAML syntax error")
    assert isinstance(err.line, int) and err.line >= 4
    assert "line" in str(err) and "fix:" in str(err)


@pytest.mark.parametrize("text", ["- 1\n- 2\n", "just text\n", "", "42\n"])
def test_top_level_must_be_mapping(text: str) -> None:
    expect_error(text, "<top>", "must be a mapping")


def test_unsafe_tag_refused_and_not_run(tmp_path: Path, monkeypatch: pytest.MonkeyPatch
                                        ) -> None:
    marker = tmp_path / "ran"
    calls: list[Any] = []
    monkeypatch.setattr(os, "system", lambda *a: calls.append(a) or 0)
    text = f'format: chainsym/1\nname: !!python/object/apply:os.system ["touch {marker}"]\n'
    err = expect_error(text, "name", "not allowed")
    assert "python/object/apply:os.system" in err.message
    plain = 'x: !!python/object/apply:os.system ["echo hi"]\n'
    with pytest.raises(SpecError):
        read_yaml_text(plain)
    assert not marker.exists() and not calls


@pytest.mark.parametrize("text", ["a: !!binary aGk=\n", "a: !custom 1\n",
                                  "a: !!timestamp 2001-12-14\n", "a: !!set {x, y}\n"])
def test_nonstandard_tags_refused(text: str) -> None:
    with pytest.raises(SpecError, match="not allowed"):
        read_yaml_text(text)


def test_alias_bomb_refused() -> None:
    lines = ['a: &a ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]']
    for prev, cur in zip("abcdefgh", "bcdefghi"):
        lines.append(f"{cur}: &{cur} [" + ",".join([f"*{prev}"] * 9) + "]")
    start = time.monotonic()
    err = expect_error("\n".join(lines) + "\n", "<top>", "aliases")
    assert time.monotonic() - start < 10
    assert err.hint == "remove YAML aliases/anchors"


def test_small_aliases_are_fine() -> None:
    data = counted("ring")
    data["team"]["initial"]["box"] = "BOX"
    text = dump(data).replace("box: BOX", "box: [&pair [-2, 2], *pair, [-3.14, 3.14]]")
    assert load_spec_text(text).hash == load_spec_text(dump(counted("ring"))).hash
    located = read_yaml_text("a: &p [1, 2]\nb: *p\n")
    assert located.data == {"a": [1, 2], "b": [1, 2]}


def test_recursive_alias_and_merge_keys_refused() -> None:
    with pytest.raises(SpecError, match="recursive"):
        read_yaml_text("a: &a [1, *a]\n")
    with pytest.raises(SpecError, match="merge"):
        read_yaml_text("a: &a {x: 1}\nb: {<<: *a, y: 2}\n")


def test_duplicate_key() -> None:
    text = re.sub(r"\n(  dt: [^\n]*)\n", r"\n\1\n  dt: 2.0e-3\n", UNICYCLE.read_text(), count=1)
    err = expect_error(text, "simulation.dt", "duplicate key")
    lines = text.splitlines()
    assert lines[err.line - 1].strip() == "dt: 2.0e-3"


def test_file_too_large(tmp_path: Path) -> None:
    big = tmp_path / "big.yaml"
    big.write_text("a: 1\n" + "#" * (2 * 1024 * 1024 + 10) + "\n")
    with pytest.raises(SpecError, match="larger than"):
        load_spec(big)
    with pytest.raises(SpecError, match="larger than"):
        load_spec_text(big.read_text())


def test_missing_file() -> None:
    with pytest.raises(SpecError, match="cannot read"):
        load_spec("/nonexistent/spec.yaml")


def test_yaml12_scalars_and_lines() -> None:
    located = read_yaml_text("a: 1e-3\nb: on\nc: no\nd:\n  - x\n  - {e: 0x10}\nf: 1:30\n")
    assert located.data == {"a": 0.001, "b": "on", "c": "no", "d": ["x", {"e": 16}],
                            "f": "1:30"}
    assert located.lines["a"] == 1 and located.lines["d"] == 4
    assert located.lines["d[1]"] == 6 and located.lines["d[1].e"] == 6
    assert located.line("d[1].e.missing") == 6


def test_error_line_points_at_expression() -> None:
    text = re.sub(r'\n(    theta: )"([^"]*)"', r'\n\1"\2 + thetaa"', UNICYCLE.read_text(),
                  count=1)
    err = expect_error(text, "model.kinematics.theta", "undeclared name 'thetaa'")
    assert "did you mean 'theta'" in err.hint
    assert ' + thetaa"' in text.splitlines()[err.line - 1]


# ------------------------------------------------------------------------ top and model


def test_unknown_key_did_you_mean() -> None:
    text = edited(unicycle, lambda d: d["model"].update(kinematic=d["model"].pop("kinematics")))
    err = expect_error(text, "model.kinematic", "unknown key 'kinematic'")
    assert "did you mean 'kinematics'" in err.hint


def test_missing_required_field() -> None:
    expect_error(edited(unicycle, lambda d: d["simulation"].pop("dt")), "simulation.dt",
                 "missing required key 'dt'")
    expect_error(edited(unicycle, lambda d: d.pop("controller")), "controller",
                 "missing required key")


@pytest.mark.parametrize("value", ["chainsym/2", 1, None])
def test_bad_format(value: Any) -> None:
    text = edited(unicycle, lambda d: d.update(format=value))
    err = expect_error(text, "format", "format")
    assert "chainsym/1" in err.hint


@pytest.mark.parametrize("name", ["../etc", "Upper", "a/b", "", "x" * 65, "with space"])
def test_bad_name(name: str) -> None:
    expect_error(edited(unicycle, lambda d: d.update(name=name)), "name", "invalid name")


@pytest.mark.parametrize("edit, path, fragment", [
    (lambda d: d["simulation"].update(t_final="20"), "simulation.t_final", "expected a number"),
    (lambda d: d["simulation"].update(dt=True), "simulation.dt", "expected a number"),
    (lambda d: d["model"].update(parameters=[1, 2]), "model.parameters", "expected a mapping"),
    (lambda d: d["team"].update(agents={"r1": 1}), "team.agents", "expected a list"),
    (lambda d: d["team"]["agents"][1].update(q0=[1.0, 2.0]), "team.agents[1].q0",
     "expected a list of 3"),
    (lambda d: d["model"].update(velocities=["u1"]), "model.velocities", "expected a list of 2"),
    (lambda d: d.update(graph=[1]), "graph", "expected a mapping"),
    (lambda d: d["simulation"].update(record_every=2.5), "simulation.record_every",
     "expected an integer"),
    (lambda d: d["graph"].update(directed="yes"), "graph.directed", "expected true or false"),
    (lambda d: d["model"]["kinematics"].update(X=["u1"]), "model.kinematics.X",
     "expected an expression"),
    (lambda d: d["leader"].update(q0=[0, 0, "0"]), "leader.q0[2]", "expected a number"),
    (lambda d: d.update(description=3), "description", "expected a string"),
])
def test_wrong_types(edit: Callable[[dict[str, Any]], Any], path: str, fragment: str) -> None:
    expect_error(edited(unicycle, edit), path, fragment)


@pytest.mark.parametrize("edit, path", [
    (lambda d: d["model"]["parameters"].update(m=float("nan")), "model.parameters.m"),
    (lambda d: d["simulation"].update(dt=float("inf")), "simulation.dt"),
    (lambda d: d["team"]["agents"][0].update(q0=[0.0, float("-inf"), 0.0]),
     "team.agents[0].q0[1]"),
    (lambda d: d["controller"].update(K=[float("nan"), 1.0]), "controller.K[0]"),
])
def test_nan_and_inf_refused(edit: Callable[[dict[str, Any]], Any], path: str) -> None:
    expect_error(edited(unicycle, edit), path, "finite")


def test_nan_in_yaml_text() -> None:
    text = re.sub(r"t_final: .*", "t_final: .nan", UNICYCLE.read_text())
    expect_error(text, "simulation.t_final", "finite")


@pytest.mark.parametrize("edit, path, fragment", [
    (lambda d: d["simulation"].update(dt=-1e-3), "simulation.dt", "must be positive"),
    (lambda d: d["simulation"].update(t_final=0), "simulation.t_final", "must be positive"),
    (lambda d: d["controller"].update(eps=-0.2), "controller.eps", "must be positive"),
    (lambda d: d["team"]["agents"][2].update(eps=0.0), "team.agents[2].eps", "positive"),
    (lambda d: d["simulation"].update(dt=30.0), "simulation.dt", "exceeds t_final"),
    (lambda d: d["controller"]["smoothing"].update(floor=-1), "controller.smoothing.floor",
     "non-negative"),
    (lambda d: d["controller"].update(gamma_a=-3), "controller.gamma_a", "non-negative"),
    (lambda d: d["controller"].update(Gamma=[0.1, 0.0]), "controller.Gamma[1]", "positive"),
    (lambda d: d["graph"]["leader"].update(r1=-1.0), "graph.leader.r1", "positive"),
    (lambda d: d["graph"]["edges"][0].append(0.0), "graph.edges[0][2]", "positive"),
    (lambda d: d["model"]["disturbances"]["P"].update(bound=-0.2),
     "model.disturbances.P.bound", "non-negative"),
])
def test_out_of_range_numbers(edit: Callable[[dict[str, Any]], Any], path: str,
                              fragment: str) -> None:
    expect_error(edited(unicycle, edit), path, fragment)


@pytest.mark.parametrize("text, fragment", [
    ("().__class__", "attribute access (.__class__)"),
    ("u2.real", "attribute access (.real)"),
    ("__import__('os')", "dunder name '__import__'"),
    ("__builtins__", "dunder name"),
    ("lambda: 1", "lambda"),
    ("u2[0]", "subscript"),
    ("eval('1')", "call of 'eval'"),
    ("open('/etc/passwd')", "call of 'open'"),
    ("thetaa", "undeclared name 'thetaa'"),
    ("u2 +", "syntax error"),
    ("9**9**9", "exponent"),
    ("[x for x in u2]", "comprehension"),
    ("u2 < 1", "comparison"),
    ("u2 and 1", "boolean operator"),
    ("sin(u2, 1)", "takes 1 argument"),
    ("atan2(u2)", "takes 2 arguments"),
    ("sin(x=u2)", "keyword arguments"),
    ("sin(*u2)", "star arguments"),
    ("'text'", "string literal"),
    ("1j", "complex"),
    ("True", "constant True"),
    ("u2 // 2", "floor division"),
    ("u2 ^ 2", "xor"),
    ("1/0", "undefined"),
    ("sqrt(-1)", "not real"),
    ("x" * 4001, "longer than 4000"),
    ("(" * 250 + "u2" + ")" * 250, "syntax error"),
    ("sin(" * 120 + "u2" + ")" * 120, "nested deeper"),
    ("-" * 150 + "u2", "nested deeper"),
    ("u2 # comment", "comments"),
])
def test_forbidden_expression_constructs(text: str, fragment: str) -> None:
    spec_text = edited(unicycle, lambda d: d["model"]["kinematics"].update(theta=text))
    expect_error(spec_text, "model.kinematics.theta", fragment)


def test_undeclared_name_suggestion() -> None:
    with pytest.raises(SpecError) as info:
        parse_expr_safe("thetta + 1", {"theta": sym("theta")}, "p")
    assert info.value.hint == "did you mean 'theta'?"
    with pytest.raises(SpecError) as info:
        parse_expr_safe("sine(theta)", {"theta": sym("theta")}, "p")
    assert "did you mean 'sin'" in info.value.hint


def test_parse_expr_values() -> None:
    x, y = sym("x"), sym("y")
    allowed = {"x": x, "y": y, "t": T_SYM}
    assert parse_expr_safe("0.2", allowed, "p") == sp.Rational(1, 5)
    assert parse_expr_safe(0.2, allowed, "p") == sp.Rational(1, 5)
    assert parse_expr_safe(3, allowed, "p") == sp.Integer(3)
    assert parse_expr_safe("1.0e-3*x", allowed, "p") == x / 1000
    assert parse_expr_safe("-x**2 + +y", allowed, "p") == -x ** 2 + y
    assert parse_expr_safe("atan2(y, x) + Abs(x) + sign(y)", allowed, "p") == (
        sp.atan2(y, x) + sp.Abs(x) + sp.sign(y))
    assert parse_expr_safe("pi/2 + tanh(t) + exp(log(sqrt(x)))", allowed, "p") == (
        sp.pi / 2 + sp.tanh(T_SYM) + sp.sqrt(x))
    assert parse_expr_safe("2**64", allowed, "p") == sp.Integer(2) ** 64
    assert parse_expr_safe("0.1234567890123456789", allowed, "p") == sp.Rational(
        1234567890123456789, 10 ** 19)
    with pytest.raises(SpecError, match="exponent"):
        parse_expr_safe("2**65", allowed, "p")
    with pytest.raises(SpecError, match="bits"):
        parse_expr_safe("(10**60)**60", allowed, "p")
    for bad in (True, None, [1], float("nan"), float("inf")):
        with pytest.raises(SpecError):
            parse_expr_safe(bad, allowed, "p")


@pytest.mark.parametrize("text", [
    "(1e30*x)**9",
    "1e30**(t + 123456789012345678901234567890)",
    "x**(123456789012345678901234567890)",
    "exp(123456789012345678901234567890*(log(2) + 2))",
    "exp(100*log(2*x) + t)",
    "cos(exp(1e30) + sqrt(10))",
    "tan(sin(sqrt(1 - 1e30)))",
    "Abs(sqrt(2) + sqrt(3) + sqrt(5) + sqrt(7) + sqrt(11))",
    "((1 - 123456789012345678901234567890**1e-300)/3)**0.5",
    "1e-400 + x",
    "9" * 400,
    "2**(t/2 + 64)**64",
])
def test_expression_blowups_refused_quickly(text: str) -> None:
    """Constants SymPy would evaluate without end are refused before SymPy sees them."""
    allowed = {"x": sym("x"), "t": T_SYM}
    start = time.monotonic()
    with pytest.raises(SpecError):
        parse_expr_safe(text, allowed, "p")
    assert time.monotonic() - start < 5


VALID_EXPRESSIONS = [
    "x*cos(y) + 0.5*sin(t)", "-x**2/3 + y**(1/2)", "atan2(y, x) - pi", "exp(-t)*Abs(x)",
    "sqrt(x**2 + y**2)", "tanh(sign(x)) + log(2)", "((x))", "1.5e2", "x - -y", "tan(t)/4",
]


def test_eval_exec_sympify_never_called(monkeypatch: pytest.MonkeyPatch) -> None:
    allowed = {"x": sym("x"), "y": sym("y"), "t": T_SYM}
    expected = [parse_expr_safe(text, allowed, "p") for text in VALID_EXPRESSIONS]

    def refuse(*_args: Any, **_kwargs: Any) -> Any:
        raise AssertionError("forbidden call")

    sympify_module = importlib.import_module("sympy.core.sympify")
    parser_module = importlib.import_module("sympy.parsing.sympy_parser")
    original = sympify_module.sympify

    def text_guard(a: Any, *args: Any, **kwargs: Any) -> Any:
        if isinstance(a, str):
            raise AssertionError("sympify called on text")
        return original(a, *args, **kwargs)

    monkeypatch.setattr(builtins, "eval", refuse)
    monkeypatch.setattr(builtins, "exec", refuse)
    monkeypatch.setattr(sp, "sympify", refuse)
    monkeypatch.setattr(sp, "parse_expr", refuse)
    monkeypatch.setattr(sp, "lambdify", refuse)
    monkeypatch.setattr(sympify_module, "sympify", text_guard)
    monkeypatch.setattr(parser_module, "parse_expr", refuse)
    got = [parse_expr_safe(text, allowed, "p") for text in VALID_EXPRESSIONS * 5]
    assert got == expected * 5


@settings(max_examples=200, deadline=None)
@given(st.one_of(st.text(max_size=200),
                 st.text(alphabet="xyt0123456789.+-*/()[], _eapisnco'\"ljbrg#^<", max_size=80)))
def test_parse_expr_safe_total(text: str) -> None:
    allowed = {"x": sym("x"), "y": sym("y"), "t": T_SYM}
    try:
        out = parse_expr_safe(text, allowed, "p")
    except SpecError:
        return
    assert isinstance(out, sp.Expr)


def test_reserved_and_duplicate_names() -> None:
    expect_error(edited(unicycle, lambda d: d["model"].update(configuration=["X", "Y", "x1"])),
                 "model.configuration[2]", "reserved")
    expect_error(edited(unicycle, lambda d: d["model"]["parameters"].update(eps1=1.0)),
                 "model.parameters.eps1", "reserved")
    expect_error(edited(unicycle, lambda d: d["model"].update(inputs=["tau1", "m"])),
                 "model.inputs[1]", "declared twice")
    expect_error(edited(unicycle, lambda d: d["model"].update(velocities=["u1", "_u"])),
                 "model.velocities[1]", "reserved")
    expect_error(edited(unicycle, lambda d: d["model"].update(velocities=["u1", "lambda"])),
                 "model.velocities[1]", "not a valid name")


def _rename_track_width(name: str) -> Callable[[dict[str, Any]], None]:
    """The unicycle with its parameter L renamed."""
    def edit(d: dict[str, Any]) -> None:
        params = d["model"]["parameters"]
        d["model"]["parameters"] = {(name if k == "L" else k): v for k, v in params.items()}
        d["model"]["dynamics"]["input_matrix"] = [["1/R", "1/R"],
                                                  [f"{name}/R", f"-{name}/R"]]
    return edit


def test_rate_names_of_the_configuration_are_reserved() -> None:
    """d<q> is chainsym's symbol for q' (the derivation's measured rates): a parameter named
    dtheta would become theta' and make B~ look singular."""
    err = expect_error(edited(unicycle, _rename_track_width("dtheta")),
                       "model.parameters.dtheta", "reserved")
    assert "theta'" in err.message and "rate of configuration theta" in err.message
    assert "k_dtheta" in err.hint
    expect_error(edited(unicycle, lambda d: d["model"]["parameters"].update(dX=1.0)),
                 "model.parameters.dX", "X', the rate of configuration X")
    expect_error(edited(unicycle, lambda d: d["model"].update(
        configuration=["X", "Y", "dY"])), "model.configuration[2]", "rate of configuration Y")
    expect_error(edited(unicycle, lambda d: d["model"].update(velocities=["u1", "dtheta"])),
                 "model.velocities[1]", "rate of configuration theta")
    for name, path in (("z1", "model.parameters.z1"), ("dbeta1", "model.parameters.dbeta1"),
                       ("y2", "model.parameters.y2"), ("t", "model.parameters.t"),
                       ("sin", "model.parameters.sin")):
        expect_error(edited(unicycle, lambda d: d["model"]["parameters"].update({name: 1.0})),
                     path, "reserved")
    # a form B model has no configuration: a d-name is free there
    spec = load_spec_text(edited(chained, lambda d: d["model"]["chained_form"].update(
        parameters={"dtheta": 1.0})))
    assert spec.model.parameters == (("dtheta", 1.0),)


def test_renamed_parameter_loads_and_derives() -> None:
    """The spec refused with dtheta loads and derives with the name kappa."""
    from chainsym.derivation.derive import derive
    spec = load_spec_text(edited(unicycle, _rename_track_width("kappa")))
    assert [p for p, _ in spec.model.parameters] == ["m", "I", "R", "kappa"]
    d = derive(spec, transversality=False)
    assert d.passed, [c for c in d.checks if not c.passed]
    assert sym("kappa") in d.dynamics.det_B_tilde.free_symbols
    assert not d.dynamics.det_B_tilde.free_symbols & set(d.dynamics.dq)


def test_symbol_registry_reserves_what_it_makes() -> None:
    """Every symbol a family makes is a name the family takes (so the loader refuses it)."""
    from chainsym.model import symbols
    for n in (3, 4, 7):
        for family in symbols.FAMILIES:
            for s in family.make(n):
                assert family.takes(str(s)), (family.shown, s)
                assert symbols.reserved_by(str(s)) is not None
    assert symbols.reserved_by("dtheta", ["theta"]) is not None
    assert symbols.reserved_by("dtheta") is None and symbols.reserved_by("kappa") is None
    assert [str(s) for s in symbols.rate_symbols(["X", "theta"])] == ["dX", "dtheta"]


def test_loader_does_not_import_the_derivation() -> None:
    """The layers point down: loading a spec (with its physical checks of M and B) needs
    neither chainsym.derivation nor the code generator."""
    import subprocess
    import sys
    code = ("import sys; from chainsym.specfile import load_spec; "
            f"load_spec({str(UNICYCLE)!r}); "
            "print(sorted(m for m in sys.modules if m.startswith(('chainsym.derivation', "
            "'chainsym.codegen'))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env={**os.environ, "PYTHONPATH": str(ROOT)}, check=True)
    assert out.stdout.strip() == "[]", out.stdout


def test_inertia_parameters_checked() -> None:
    err = expect_error(edited(unicycle, lambda d: d["model"].update(
        inertia_parameters=["m", "Ii"])), "model.inertia_parameters[1]", "not a declared")
    assert "did you mean 'I'" in err.hint
    expect_error(edited(unicycle, lambda d: d["model"].update(inertia_parameters=[])),
                 "model.inertia_parameters", "at least 1")


def test_kinematics_keys_must_match_configuration() -> None:
    expect_error(edited(unicycle, lambda d: d["model"]["kinematics"].pop("Y")),
                 "model.kinematics.Y", "missing kinematics")
    err = expect_error(edited(unicycle, lambda d: d["model"]["kinematics"].update(thet="1")),
                       "model.kinematics.thet", "not a configuration name")
    assert "did you mean 'theta'" in err.hint
    expect_error(edited(unicycle, lambda d: d["model"]["kinematics"].update(theta="tau1")),
                 "model.kinematics.theta", "undeclared name 'tau1'")


def test_matrix_names_are_scoped() -> None:
    expect_error(edited(unicycle, lambda d: d["model"]["dynamics"].update(
        mass_matrix=[["m", 0], [0, "u1"]])), "model.dynamics.mass_matrix[1][1]", "undeclared")
    spec = load_spec_text(edited(unicycle, lambda d: d["model"]["dynamics"].update(
        coriolis_matrix=[[0, "u2*m"], [0, 0]])))
    assert spec.model.coriolis_matrix[0, 1] == sym("u2") * sym("m")


@pytest.mark.parametrize("value, path", [
    ([["m", 0]], "model.dynamics.mass_matrix"),
    ([["m", 0, 1], [0, "I", 1]], "model.dynamics.mass_matrix[0]"),
    ([["m", 0], "I"], "model.dynamics.mass_matrix[1]"),
    ("m", "model.dynamics.mass_matrix"),
])
def test_wrong_matrix_shape(value: Any, path: str) -> None:
    text = edited(unicycle, lambda d: d["model"]["dynamics"].update(mass_matrix=value))
    expect_error(text, path, "2x2 matrix" if path.endswith("matrix") else "row of 2")


def test_defaults_of_dynamics() -> None:
    def strip(d: dict[str, Any]) -> None:
        for key in ("coriolis_matrix", "gravity", "disturbance_bound"):
            d["model"]["dynamics"].pop(key)
        d["model"].pop("disturbances")
        d["model"]["kinematics"].update(X="u1*cos(theta)", Y="u1*sin(theta)")
    spec = load_spec_text(edited(unicycle, strip))
    assert spec.model.coriolis_matrix == sp.zeros(2, 2)
    assert spec.model.gravity == sp.zeros(2, 1)
    assert spec.model.disturbance_bound == 0 and spec.model.disturbances == ()


def test_model_forms() -> None:
    expect_error(edited(unicycle, lambda d: d["model"].update(chained_form={"n": 3})),
                 "model.parameters", "mixes chained_form")
    expect_error(edited(unicycle, lambda d: d.update(model={})), "model", "either the form A")
    expect_error(edited(chained, lambda d: d["model"]["chained_form"].update(n=2)),
                 "model.chained_form.n", "at least 3")
    expect_error(edited(chained, lambda d: d["model"]["chained_form"].update(n=4.0)),
                 "model.chained_form.n", "expected an integer")
    expect_error(edited(unicycle, lambda d: d["model"]["chained"].update(state=["X", "Y"])),
                 "model.chained.state", "at least 3")


def test_form_b_uncertainty_keys() -> None:
    def edit(d: dict[str, Any]) -> None:
        d["model"]["chained_form"]["uncertainty"]["x7"] = {"expr": "x1", "bound": 1}
    err = expect_error(edited(chained, edit), "model.chained_form.uncertainty.x7",
                       "not a chained state name")
    assert "x1..x4" in err.hint
    expect_error(edited(chained, lambda d: d["model"]["chained_form"]["uncertainty"]["x3"]
                        .update(expr="x5")), "model.chained_form.uncertainty.x3.expr",
                 "undeclared name 'x5'")


def test_form_b_parameters() -> None:
    def edit(d: dict[str, Any]) -> None:
        d["model"]["chained_form"]["parameters"] = {"k": 0.1}
        d["model"]["chained_form"]["uncertainty"]["x3"]["expr"] = "k*sin(t)*x2"
        d["team"]["agents"][1]["parameters"] = {"k": 0.2}
    expect_error(edited(chained, edit), "model.chained_form.uncertainty.x3.expr",
                 "undeclared name 'k'")

    def store(d: dict[str, Any]) -> None:
        d["model"]["chained_form"]["parameters"] = {"k": 0.1}
        d["team"]["agents"][1]["parameters"] = {"k": 0.2}
    spec = load_spec_text(edited(chained, store))
    assert spec.model.parameters == (("k", 0.1),)
    assert spec.agents[0].parameters == (0.1,) and spec.agents[1].parameters == (0.2,)
    expect_error(edited(chained, lambda d: d["model"]["chained_form"].update(
        parameters={"x2": 1.0})), "model.chained_form.parameters.x2", "reserved")


# ----------------------------------------------------------------------- team and eps


def test_eps_length_for_n4() -> None:
    err = expect_error(edited(chained, lambda d: d["controller"].update(eps=[0.1])),
                       "controller.eps", "list of 2 positive numbers")
    assert "eps: [" in err.hint
    expect_error(edited(chained, lambda d: d["controller"].update(eps=0.1)),
                 "controller.eps", "list of 2 positive numbers")
    expect_error(edited(chained, lambda d: d["controller"].update(eps=[0.3, 0.15])),
                 "controller.eps[1]", "strictly increasing")


def test_eps_resolution() -> None:
    def own(d: dict[str, Any]) -> None:
        d["controller"].pop("eps")
        for i, agent in enumerate(d["team"]["agents"]):
            agent["eps"] = 0.1 * (i + 1)
    spec = load_spec_text(edited(unicycle, own))
    assert [a.eps for a in spec.agents] == [(0.1,), (0.2,), (0.1 * 3,), (0.4,), (0.5,)]

    def partial(d: dict[str, Any]) -> None:
        d["controller"].pop("eps")
        d["team"]["agents"][0]["eps"] = 0.3
    err = expect_error(edited(unicycle, partial), "controller.eps", "missing required key")
    assert "team.agents[1]" in err.hint
    spec = load_spec_text(edited(unicycle, lambda d: d["team"]["agents"][4].update(eps=0.7)))
    assert spec.agents[4].eps == (0.7,)
    assert spec.agents[0].eps == _eps(unicycle()["controller"]["eps"])


def test_agent_overrides() -> None:
    def edit(d: dict[str, Any]) -> None:
        d["team"]["agents"][0].update(a_hat0=[1.0, 2.0], a_bar=[3.0, 4.0], beta0=[0.1])
        d["team"]["agents"][1].pop("parameters")
        del d["controller"]["a_hat0"], d["controller"]["a_bar"]
    spec = load_spec_text(edited(unicycle, edit))
    assert spec.agents[0].a_hat0 == (1.0, 2.0) and spec.agents[0].a_bar == (3.0, 4.0)
    assert spec.agents[0].beta0 == (0.1,)
    assert spec.agents[1].parameters == (10.0, 5.0, 0.05, 0.25)
    assert spec.agents[1].a_bar == (10.0, 5.0) and spec.agents[1].a_hat0 == (10.0, 5.0)
    err = expect_error(edited(unicycle, lambda d: d["team"]["agents"][0]["parameters"]
                              .update(mm=1.0)), "team.agents[0].parameters.mm",
                       "not a model parameter")
    assert "did you mean 'm'" in err.hint
    expect_error(edited(unicycle, lambda d: d["team"]["agents"][0].update(beta0=[0, 0])),
                 "team.agents[0].beta0", "expected a list of 1")
    expect_error(edited(unicycle, lambda d: d["team"]["agents"][0].update(a_bar=[1.0])),
                 "team.agents[0].a_bar", "expected a list of 2")


def test_form_specific_agent_keys() -> None:
    def edit(d: dict[str, Any]) -> None:
        d["team"]["agents"][0]["q0"] = d["team"]["agents"][0].pop("x0")
    err = expect_error(edited(chained, edit), "team.agents[0].q0", "unknown key 'q0'")
    assert "x0" in err.hint
    expect_error(edited(chained, lambda d: d["team"]["agents"][0].update(a_bar=[1.0])),
                 "team.agents[0].a_bar", "unknown key")
    expect_error(edited(chained, lambda d: d["controller"].update(Gamma=[1.0])),
                 "controller.Gamma", "unknown key")


def test_duplicate_agent_names() -> None:
    err = expect_error(edited(unicycle, lambda d: d["team"]["agents"][3].update(name="r2")),
                       "team.agents[3].name", "duplicate agent name 'r2'")
    assert "team.agents[1].name" in err.message
    expect_error(edited(unicycle, lambda d: d["team"]["agents"][0].update(name="r 1")),
                 "team.agents[0].name", "invalid agent name")


@pytest.mark.parametrize("kind", ["ring", "path", "star", "complete", "random"])
def test_count_team_with_generated_graphs(kind: str) -> None:
    data = counted(kind)
    spec = load_spec_text(dump(data))
    assert spec.m == 7 and [a.name for a in spec.agents] == [f"r{i}" for i in range(1, 8)]
    expected = np.random.default_rng(3).uniform([-2, -2, -3.14], [2, 2, 3.14], size=(7, 3))
    assert np.array_equal(np.array([a.init for a in spec.agents]), expected)
    eps = _eps(data["controller"]["eps"])
    assert all(a.eps == eps and a.parameters == (10.0, 5.0, 0.05, 0.25) for a in spec.agents)
    # the kind is how the edges are made; the spec keeps the edges (and the document)
    assert spec.document["graph"]["kind"] == kind and not spec.graph.directed
    pairs = {(a, b) for a, b, _ in spec.graph.edges}
    if kind == "path":
        assert pairs == {(i, i + 1) for i in range(6)}
    if kind == "ring":
        assert pairs == {(i, i + 1) for i in range(6)} | {(6, 0)}
    if kind == "star":
        assert pairs == {(0, j) for j in range(1, 7)}
    if kind == "complete":
        assert len(pairs) == 21 and all(a < b for a, b in pairs)
    assert len({frozenset(p) for p in pairs}) == len(pairs)


def test_generated_graphs_directed() -> None:
    spec = load_spec_text(dump(counted("complete", directed=True)))
    assert len(spec.graph.edges) == 42
    spec = load_spec_text(dump(counted("random", count=30, directed=True, degree=3, seed=5)))
    again = load_spec_text(dump(counted("random", count=30, directed=True, degree=3, seed=5)))
    assert spec.graph.edges == again.graph.edges and len(spec.graph.edges) == 90
    rng = np.random.default_rng(5)
    first = rng.choice(np.arange(1, 30), size=3, replace=False)
    assert [e[0] for e in spec.graph.edges[:3]] == [int(j) for j in first]
    assert all(e[1] == 0 for e in spec.graph.edges[:3])
    for i in range(30):
        assert sum(1 for _, b, _ in spec.graph.edges if b == i) == 3
    expect_error(dump(counted("star", directed=True, **{"leader": {"r2": 1.0}})), "graph",
                 "cannot be reached")


def test_graph_kind_errors() -> None:
    err = expect_error(dump(counted("rnig")), "graph.kind", "not one of")
    assert "did you mean 'ring'" in err.hint
    expect_error(dump(counted("ring", degree=3)), "graph.degree", "kind: random only")
    expect_error(dump(counted("random", degree=0)), "graph.degree", "at least 1")

    def both(d: dict[str, Any]) -> None:
        d["graph"]["kind"] = "ring"
    expect_error(edited(unicycle, both), "graph.kind", "both edges and kind")


def test_count_team_errors() -> None:
    data = counted("ring")
    data["team"]["initial"]["box"] = [[-2, 2], [-2, 2]]
    expect_error(dump(data), "team.initial.box", "expected a list of 3")
    data["team"]["initial"]["box"] = [[-2, 2], [2, -2], [0, 1]]
    expect_error(dump(data), "team.initial.box[1]", "exceeds upper bound")
    data = counted("ring")
    data["team"]["count"] = 0
    expect_error(dump(data), "team.count", "at least 1")
    data = counted("ring")
    data["team"]["agents"] = []
    expect_error(dump(data), "team.count", "both agents and count")
    data = counted("ring")
    data["controller"].pop("eps")
    expect_error(dump(data), "controller.eps", "missing required key")


# ----------------------------------------------------------------------------- graph


def test_unknown_agent_in_edges() -> None:
    err = expect_error(edited(unicycle, lambda d: d["graph"]["edges"].append(["r2", "r6"])),
                       "graph.edges[5][1]", "unknown agent 'r6'")
    assert "r" in err.hint
    expect_error(edited(unicycle, lambda d: d["graph"]["leader"].update(r9=1.0)),
                 "graph.leader.r9", "unknown agent")


def test_edge_errors() -> None:
    expect_error(edited(unicycle, lambda d: d["graph"]["edges"].append(["r2", "r2"])),
                 "graph.edges[5]", "self loop")
    expect_error(edited(unicycle, lambda d: d["graph"]["edges"].append(["r2", "r1"])),
                 "graph.edges[5]", "duplicate edge")
    expect_error(edited(unicycle, lambda d: d["graph"]["edges"].append(["r2"])),
                 "graph.edges[5]", "expected an edge")
    expect_error(edited(unicycle, lambda d: d["graph"].pop("edges")), "graph.edges",
                 "missing required key 'edges'")


def test_undirected_edges_stored_once() -> None:
    spec = load_spec(UNICYCLE)
    assert len(spec.graph.edges) == 5 and spec.graph.directed is False
    directed = load_spec_text(edited(unicycle, lambda d: d["graph"].update(
        directed=True, edges=[["r1", "r2"], ["r2", "r1"], ["r1", "r3"], ["r3", "r4"],
                              ["r4", "r5"]])))
    assert len(directed.graph.edges) == 5


def test_unreachable_agents() -> None:
    text = edited(unicycle, lambda d: d["graph"].update(edges=[["r1", "r2"], ["r2", "r3"]],
                                                         leader={"r1": 1.0}))
    err = expect_error(text, "graph", "cannot be reached")
    assert "r4, r5" in err.message and "2 agent(s)" in err.message


def test_unreachable_list_is_truncated() -> None:
    data = counted("path", count=40)
    data["graph"] = {"edges": [["r1", "r2"]], "leader": {"r1": 1.0}}
    err = expect_error(dump(data), "graph", "38 agent(s)")
    assert err.message.endswith(", ...")


def test_directed_reachability() -> None:
    def edit(d: dict[str, Any], directed: bool) -> None:
        d["team"]["agents"] = d["team"]["agents"][:2]
        d["graph"] = {"directed": directed, "edges": [["c1", "c2"]], "leader": {"c2": 1.0}}
    err = expect_error(edited(chained, lambda d: edit(d, True)), "graph", "cannot be reached")
    assert "c1" in err.message
    spec = load_spec_text(edited(chained, lambda d: edit(d, False)))
    assert spec.graph.leader == ((1, 1.0),)


def test_empty_leader_mapping() -> None:
    expect_error(edited(unicycle, lambda d: d["graph"].update(leader={})), "graph.leader",
                 "no agent hears the leader")


# ------------------------------------------------------------------- leader, controller


def test_leader_velocities() -> None:
    expect_error(edited(unicycle, lambda d: d["leader"]["velocities"].pop("u2")),
                 "leader.velocities.u2", "missing required key")
    expect_error(edited(unicycle, lambda d: d["leader"]["velocities"].update(u1="X")),
                 "leader.velocities.u1", "undeclared name 'X'")
    expect_error(edited(chained, lambda d: d["leader"].update(velocities={"u1": 1, "u2": 2})),
                 "leader.velocities.u1", "unknown key")
    expect_error(edited(chained, lambda d: d["leader"].update(x0=[0, 0, 0])),
                 "leader.x0", "expected a list of 4")
    spec = load_spec_text(edited(unicycle, lambda d: d["leader"].update(
        velocities={"u2": 0.5, "u1": "1 + 0*t"})))
    assert spec.leader.velocities == (sp.Integer(1), sp.Rational(1, 2))


def test_law_typo() -> None:
    err = expect_error(edited(unicycle, lambda d: d["controller"].update(law="adaptve")),
                       "controller.law", "not one of")
    assert "did you mean 'adaptive'" in err.hint


def test_adaptive_on_form_b() -> None:
    for law in ("adaptive", "robust"):
        expect_error(edited(chained, lambda d: d["controller"].update(law=law)),
                     "controller.law", "needs a form A model")


def test_dynamic_laws_on_form_a() -> None:
    spec = load_spec_text(edited(unicycle, lambda d: d["controller"].update(law="robust")))
    assert spec.controller.law == "robust" and spec.controller.gamma_a == 3.0


def test_gamma_delta_smoothing() -> None:
    def edit(d: dict[str, Any]) -> None:
        d["controller"].update(gamma=[0, "0.1*Abs(x2)", "0.2 + 0*t"], delta=[1, 2, 3.5])
        d["controller"].pop("smoothing")
    spec = load_spec_text(edited(unicycle, edit))
    assert spec.controller.gamma == (0, sp.Abs(sym("x2")) / 10, sp.Rational(1, 5))
    assert spec.controller.delta == (1.0, 2.0, 3.5)
    assert spec.controller.decay == 1.0 and spec.controller.floor == 0.0
    expect_error(edited(unicycle, lambda d: d["controller"].update(gamma=[0, 1])),
                 "controller.gamma", "expected a list of 3")
    expect_error(edited(unicycle, lambda d: d["controller"].update(gamma="automatic")),
                 "controller.gamma", "expected 'auto'")
    expect_error(edited(unicycle, lambda d: d["controller"].update(delta=[1, -1, 1])),
                 "controller.delta[1]", "non-negative")
    expect_error(edited(unicycle, lambda d: d["controller"].update(gamma=["theta", 0, 0])),
                 "controller.gamma[0]", "undeclared name 'theta'")


def test_controller_defaults() -> None:
    def edit(d: dict[str, Any]) -> None:
        for key in ("K", "Gamma", "a_hat0", "a_bar", "gamma_a", "gamma", "delta"):
            d["controller"].pop(key)
    spec = load_spec_text(edited(unicycle, edit))
    c = spec.controller
    assert (c.K, c.Gamma, c.gamma_a, c.gamma, c.delta) == ((10.0, 10.0), (0.1, 0.1), 0.0,
                                                           None, None)
    assert spec.agents[3].a_bar == (10.0, 5.0) and spec.agents[3].a_hat0 == (10.0, 5.0)
    expect_error(edited(unicycle, lambda d: d["controller"].update(K=[1.0])),
                 "controller.K", "expected a list of 2")


# ------------------------------------------------------------------------- simulation


def test_simulation_checks() -> None:
    expect_error(edited(unicycle, lambda d: d["simulation"].update(method="euler")),
                 "simulation.method", "not one of")
    # method: rk4 (the only method) and no method give the same spec
    with_method = load_spec_text(edited(unicycle, lambda d: d["simulation"].update(
        method="rk4")))
    without = load_spec_text(edited(unicycle, lambda d: d["simulation"].pop("method")))
    assert with_method.hash == without.hash
    # a generated graph and the same edges written out give the same spec
    ring = load_spec_text(edited(unicycle, lambda d: d.update(graph={
        "kind": "ring", "leader": {"r1": 1.0}})))
    names = [a.name for a in ring.agents]
    written = load_spec_text(edited(unicycle, lambda d: d.update(graph={
        "edges": [[names[a], names[b]] for a, b, _ in ring.graph.edges],
        "leader": {"r1": 1.0}})))
    assert written.graph == ring.graph and written.hash == ring.hash
    err = expect_error(edited(unicycle, lambda d: d["simulation"].update(
        initial_velocity="match")), "simulation.initial_velocity", "not one of")
    assert "did you mean 'matched'" in err.hint
    expect_error(edited(unicycle, lambda d: d["simulation"].update(record_every=0)),
                 "simulation.record_every", "at least 1")


def test_too_many_steps() -> None:
    err = expect_error(edited(unicycle, lambda d: d["simulation"].update(t_final=1e6, dt=1e-4)),
                       "simulation.dt", "steps")
    assert "dt" in err.hint


def test_too_much_recorded_data() -> None:
    data = counted("ring", count=10000)
    data["simulation"].update(t_final=100.0, dt=1e-3, record_every=1)
    err = expect_error(dump(data), "simulation.record_every", "GiB")
    assert "record_every" in err.hint
    data["simulation"]["record_every"] = 1000
    assert load_spec_text(dump(data)).m == 10000
