"""Validation of plain spec data (from ``yamlsafe``) into the dataclasses of ``model``.

The rules are those of ``SPEC-FORMAT.md``. Every problem is a ``SpecError`` carrying the YAML
path, the line it sits on, a one-line message and a hint. Conventions:

* An optional key given as ``null`` counts as absent (its default applies).
* Parameter order is the spec's (a semantic order: it is the order of ``Agent.parameters``);
  disturbances keep declaration order; form-B uncertainties are sorted by component; leader
  pins are sorted by agent index, so reordering mapping keys elsewhere never changes the hash.
* Undirected graphs store every edge once as ``(from, to, w)`` with ``Graph.directed`` False,
  meaning ``a_{to,from} = a_{from,to} = w``.
* Form-B uncertainty expressions use x1..xn and t only; form-B parameters are stored (and
  overridable per agent) but not usable in expressions.
"""

from __future__ import annotations

import difflib
import keyword
import math
import re
from collections import deque
from typing import Any, Iterable, Mapping, Sequence

import numpy as np
import sympy as sp

from ..errors import SpecError
from .expr import CONSTANTS, FUNCTIONS, parse_expr_safe
from ..model.spec import (Agent, Controller, Disturbance, FormA, FormB, Graph, Leader, Model,
                          Simulation, Spec, Uncertainty)
from ..model.symbols import T_SYM, chained_symbols, reserved_by, reserved_summary, sym
from ..model.limits import check_run_size
from ..model.vocabulary import law_problem
from .yamlsafe import Located, child_path, index_path

FORMAT = "chainsym/1"
GRAPH_KINDS = ("ring", "path", "complete", "star", "random")
INITIAL_VELOCITIES = ("rest", "matched")
METHODS = ("rk4",)
MAX_N = 99
MAX_AGENTS = 1_000_000
MAX_EDGES = 10_000_000

# Names are matched with fullmatch: "$" alone would accept a trailing newline
# ("paper-unicycle\n" would name a cache folder with a newline in it).
_SPEC_NAME_RE = re.compile(r"[a-z0-9_-]{1,64}")
_AGENT_NAME_RE = re.compile(r"[A-Za-z0-9_-]{1,64}")
_IDENT_RE = re.compile(r"[A-Za-z][A-Za-z0-9_]{0,63}")

_TOP_KEYS = ("format", "name", "description", "model", "team", "graph", "leader",
             "controller", "simulation")
_FORM_A_REQUIRED = ("parameters", "inertia_parameters", "configuration", "velocities",
                    "inputs", "kinematics", "dynamics", "chained")
_FORM_A_KEYS = _FORM_A_REQUIRED + ("disturbances",)
_CONTROLLER_KEYS = ("law", "eps", "gamma", "delta", "smoothing", "K", "Gamma", "a_hat0",
                    "a_bar", "gamma_a")
_FORM_A_ONLY_CONTROLLER = ("Gamma", "a_hat0", "a_bar")

Symbols = dict[str, sp.Symbol]


def build_spec(located: Located, source: str = "") -> Spec:
    """Validate ``located.data`` and build the immutable ``Spec``."""
    return _Builder(located).spec(source)


def reserved_problem(name: str, configuration: Sequence[str] = ()) -> tuple[str, str] | None:
    """(message, fix) when ``name`` is taken by the expression language or is one of the
    symbols chainsym creates itself (``model.symbols``, including d<q> for the spec's
    configuration names); else None."""
    if name in CONSTANTS or name in FUNCTIONS:
        what = "a constant" if name in CONSTANTS else "a function"
        return (f"name {name!r} is reserved: it is {what} of the expression language",
                f"rename it, e.g. {_free_name(name, configuration)}")
    use = reserved_by(name, configuration)
    if use is None:
        return None
    return (f"name {name!r} is reserved: it is chainsym's symbol for {use}",
            f"rename it, e.g. {_free_name(name, configuration)}; chainsym names its own "
            f"symbols {reserved_summary()}")


def _free_name(name: str, configuration: Sequence[str]) -> str:
    for candidate in (f"k_{name}", f"{name}_k", "k"):
        if (_IDENT_RE.fullmatch(candidate) and reserved_by(candidate, configuration) is None
                and candidate not in FUNCTIONS):
            return candidate
    return "k"


def did_you_mean(word: Any, choices: Iterable[str], what: str = "allowed") -> str:
    """A hint naming the closest of ``choices`` (or listing them)."""
    options = list(choices)
    close = difflib.get_close_matches(str(word), options, n=1)
    if close:
        return f"did you mean {close[0]!r}?"
    shown = ", ".join(options[:12]) + (", ..." if len(options) > 12 else "")
    return f"{what}: {shown}" if shown else "nothing is allowed here"


def _describe(value: Any) -> str:
    if value is None:
        return "nothing (null)"
    if isinstance(value, bool):
        return f"the boolean {str(value).lower()}"
    if isinstance(value, dict):
        return "a mapping"
    if isinstance(value, list):
        return f"a list of {len(value)}"
    if isinstance(value, str):
        return f"the string {value[:40]!r}"
    if isinstance(value, (int, float)):
        return f"the number {value!r}"
    return type(value).__name__


class _Builder:
    """Holds the line map and the partial results while one spec is validated."""

    def __init__(self, located: Located):
        self.loc = located
        #: the form A configuration names once declared (their rates d<q> are reserved)
        self.configuration: tuple[str, ...] = ()

    # ----------------------------------------------------------------------- primitives

    def error(self, path: str, message: str, hint: str | None = None) -> SpecError:
        return SpecError(path, message, hint, self.loc.line(path))

    def mapping(self, value: Any, path: str, required: Sequence[str] = (),
                optional: Sequence[str] = (), hints: Mapping[str, str] | None = None,
                what: str = "a mapping") -> dict[str, Any]:
        """Check ``value`` is a mapping with string keys, no unknown and no missing keys."""
        if not isinstance(value, dict):
            raise self.error(path, f"expected {what}, got {_describe(value)}",
                             "write key: value entries here")
        allowed = list(required) + [k for k in optional if k not in required]
        for key in value:
            if not isinstance(key, str):
                raise self.error(child_path(path, key), f"key {key!r} is not a string",
                                 "quote the key")
            if key not in allowed:
                hint = (hints or {}).get(key) or did_you_mean(key, allowed, "allowed keys")
                raise self.error(child_path(path, key), f"unknown key {key!r}", hint)
        for key in required:
            if value.get(key) is None:
                raise self.error(child_path(path, key), f"missing required key {key!r}",
                                 f"add {key}: ... under {path or 'the top level'}")
        return value

    def names_mapping(self, value: Any, path: str, what: str) -> dict[str, Any]:
        """A mapping whose keys are names (string keys, any values)."""
        if not isinstance(value, dict):
            raise self.error(path, f"expected a mapping of {what}, got {_describe(value)}",
                             "write name: value entries here")
        for key in value:
            if not isinstance(key, str):
                raise self.error(child_path(path, key), f"key {key!r} is not a string",
                                 "quote the name")
        return value

    def number(self, value: Any, path: str, *, positive: bool = False,
               nonneg: bool = False) -> float:
        """A finite real number (bool refused); optionally > 0 or >= 0."""
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.error(path, f"expected a number, got {_describe(value)}",
                             "write a plain number such as 0.5 (not quoted)")
        try:
            out = float(value)
        except OverflowError:
            raise self.error(path, "number is too large", "use a finite number") from None
        if not math.isfinite(out):
            raise self.error(path, f"expected a finite number, got {out}",
                             "NaN and infinity are not allowed; write a finite number")
        if positive and out <= 0:
            raise self.error(path, f"must be positive, got {out!r}", "use a number > 0")
        if nonneg and out < 0:
            raise self.error(path, f"must be non-negative, got {out!r}", "use a number >= 0")
        return out

    def integer(self, value: Any, path: str, minimum: int | None = None,
                maximum: int | None = None) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(path, f"expected an integer, got {_describe(value)}",
                             "write a whole number such as 3")
        if minimum is not None and value < minimum:
            raise self.error(path, f"must be at least {minimum}, got {value}",
                             f"use an integer >= {minimum}")
        if maximum is not None and value > maximum:
            raise self.error(path, f"must be at most {maximum}, got {value}",
                             f"use an integer <= {maximum}")
        return value

    def string(self, value: Any, path: str) -> str:
        if not isinstance(value, str):
            raise self.error(path, f"expected a string, got {_describe(value)}",
                             "write text here (quote it if needed)")
        return value

    def boolean(self, value: Any, path: str) -> bool:
        if not isinstance(value, bool):
            raise self.error(path, f"expected true or false, got {_describe(value)}",
                             "write true or false")
        return value

    def choice(self, value: Any, path: str, options: Sequence[str]) -> str:
        text = self.string(value, path)
        if text not in options:
            raise self.error(path, f"{text!r} is not one of {', '.join(options)}",
                             did_you_mean(text, options, "choose one of"))
        return text

    def seq(self, value: Any, path: str, length: int | None = None,
            min_len: int | None = None, max_len: int | None = None,
            what: str = "items") -> list[Any]:
        """A list, optionally of an exact length or a length range."""
        shape = f"a list of {length} {what}" if length is not None else f"a list of {what}"
        if not isinstance(value, list):
            raise self.error(path, f"expected {shape}, got {_describe(value)}",
                             "write [a, b, ...]")
        if length is not None and len(value) != length:
            raise self.error(path, f"expected {shape}, got {len(value)}",
                             f"give exactly {length} {what}")
        if min_len is not None and len(value) < min_len:
            raise self.error(path, f"expected at least {min_len} {what}, got {len(value)}",
                             f"give at least {min_len} {what}")
        if max_len is not None and len(value) > max_len:
            raise self.error(path, f"expected at most {max_len} {what}, got {len(value)}",
                             f"give at most {max_len} {what}")
        return value

    def numbers(self, value: Any, path: str, length: int, *, positive: bool = False,
                nonneg: bool = False, what: str = "numbers") -> tuple[float, ...]:
        items = self.seq(value, path, length=length, what=what)
        return tuple(self.number(v, index_path(path, i), positive=positive, nonneg=nonneg)
                     for i, v in enumerate(items))

    def expr(self, value: Any, path: str, allowed: Mapping[str, sp.Symbol]) -> sp.Expr:
        return parse_expr_safe(value, allowed, path, self.loc.line(path))

    def bound_expr(self, value: Any, path: str, allowed: Mapping[str, sp.Symbol]) -> sp.Expr:
        """An expression that must be non-negative when it is a plain number."""
        out = self.expr(value, path, allowed)
        if out.is_number:
            try:
                numeric = float(sp.N(out))
            except (TypeError, ValueError, OverflowError):
                raise self.error(path, "bound is not a real number",
                                 "use a non-negative number") from None
            if not math.isfinite(numeric) or numeric < 0:
                raise self.error(path, f"bound must be a non-negative number, got {out}",
                                 "use a number >= 0")
        return out

    # ------------------------------------------------------------------------------ spec

    def spec(self, source: str) -> Spec:
        top = self.loc.data
        if not isinstance(top, dict):
            raise self.error("", f"the spec must be a mapping, got {_describe(top)}",
                             f"start the file with format: {FORMAT}")
        if "format" not in top or top["format"] is None:
            raise self.error("format", "missing required key 'format'",
                             f"add format: {FORMAT} at the top")
        if top["format"] != FORMAT:
            raise self.error("format", f"unsupported format {_describe(top['format'])}",
                             f"write format: {FORMAT}")
        self.mapping(top, "", required=[k for k in _TOP_KEYS if k != "description"],
                     optional=["description"])
        name = self.string(top["name"], "name")
        if not _SPEC_NAME_RE.fullmatch(name):
            raise self.error("name", f"invalid name {name[:70]!r}",
                             "use 1-64 characters from a-z, 0-9, _ and -")
        description = top.get("description")
        description = "" if description is None else self.string(description, "description")
        model = self.model(top["model"], "model")
        controller, defaults = self.controller(top["controller"], "controller", model)
        agents = self.team(top["team"], "team", model, defaults)
        if isinstance(model, FormA):
            self.check_physical(model, agents, top["team"])
        graph = self.graph(top["graph"], "graph", agents)
        leader = self.leader(top["leader"], "leader", model)
        simulation = self.simulation(top["simulation"], "simulation", model, len(agents))
        return Spec(format=FORMAT, name=name, description=description, model=model,
                    agents=agents, graph=graph, leader=leader, controller=controller,
                    simulation=simulation, source=source, document=top)

    # ----------------------------------------------------------------------------- model

    def model(self, value: Any, path: str) -> Model:
        data = self.names_mapping(value, path, "model fields")
        if "chained_form" in data:
            mixed = [k for k in data if k != "chained_form"]
            if mixed:
                raise self.error(child_path(path, mixed[0]),
                                 f"model mixes chained_form with {mixed[0]!r}",
                                 "use either the form A fields or chained_form, not both")
            return self.form_b(data["chained_form"], child_path(path, "chained_form"))
        if not any(k in data for k in _FORM_A_KEYS):
            unknown = [k for k in data if k not in _FORM_A_KEYS]
            if unknown:
                self.mapping(data, path, optional=_FORM_A_KEYS + ("chained_form",))
            raise self.error(path, "model needs either the form A fields or chained_form",
                             "give parameters, inertia_parameters, configuration, "
                             "velocities, inputs, kinematics, dynamics and chained, or "
                             "chained_form: {n: ...}")
        self.mapping(data, path, required=_FORM_A_REQUIRED, optional=_FORM_A_KEYS,
                     hints={"n": "form B: put n under chained_form"})
        return self.form_a(data, path)

    def declare(self, name: Any, path: str, declared: dict[str, str]) -> str:
        """Check one declared name and record it for uniqueness."""
        if not isinstance(name, str):
            raise self.error(path, f"expected a name, got {_describe(name)}",
                             "write an identifier such as theta")
        if name.startswith("_"):
            raise self.error(path, f"name {name!r} is reserved (leading underscore)",
                             "choose a name that starts with a letter")
        if not _IDENT_RE.fullmatch(name) or keyword.iskeyword(name):
            raise self.error(path, f"{name[:70]!r} is not a valid name",
                             "use a letter followed by up to 63 letters, digits or _ "
                             "(no Python keywords)")
        problem = reserved_problem(name, self.configuration)
        if problem is not None:
            raise self.error(path, *problem)
        if name in declared:
            raise self.error(path, f"name {name!r} is declared twice (also at "
                             f"{declared[name]})", "give every name once")
        declared[name] = path
        return name

    def parameter_values(self, value: Any, path: str,
                         declared: dict[str, str]) -> tuple[tuple[str, float], ...]:
        data = self.names_mapping(value, path, "parameter names to values")
        out = []
        for key, val in data.items():
            sub = child_path(path, key)
            self.declare(key, sub, declared)
            out.append((key, self.number(val, sub)))
        return tuple(out)

    def name_list(self, value: Any, path: str, declared: dict[str, str],
                  length: int | None = None, min_len: int | None = None) -> tuple[str, ...]:
        items = self.seq(value, path, length=length, min_len=min_len, what="names")
        return tuple(self.declare(v, index_path(path, i), declared)
                     for i, v in enumerate(items))

    def form_a(self, data: dict[str, Any], path: str) -> FormA:
        declared: dict[str, str] = {}
        parameters = self.parameter_values(data["parameters"],
                                           child_path(path, "parameters"), declared)
        names = [p for p, _ in parameters]
        ipath = child_path(path, "inertia_parameters")
        items = self.seq(data["inertia_parameters"], ipath, min_len=1, what="parameter names")
        inertia: list[str] = []
        for i, item in enumerate(items):
            sub = index_path(ipath, i)
            self.string(item, sub)
            if item not in names:
                raise self.error(sub, f"{item!r} is not a declared parameter",
                                 did_you_mean(item, names, "parameters"))
            if item in inertia:
                raise self.error(sub, f"inertia parameter {item!r} is listed twice",
                                 "list every inertia parameter once")
            inertia.append(item)
        configuration = self.name_list(data["configuration"], child_path(path, "configuration"),
                                       declared, min_len=1)
        self.configuration = configuration
        for earlier, where in declared.items():     # parameters and configuration names
            problem = reserved_problem(earlier, configuration)
            if problem is not None:
                raise self.error(where, *problem)
        velocities = self.name_list(data["velocities"], child_path(path, "velocities"),
                                    declared, length=2)
        inputs = self.name_list(data["inputs"], child_path(path, "inputs"), declared, length=2)

        p_syms: Symbols = {p: sym(p) for p in names}
        q_syms: Symbols = {q: sym(q) for q in configuration}
        u_syms: Symbols = {u: sym(u) for u in velocities}
        t_sym: Symbols = {"t": T_SYM}

        dpath = child_path(path, "disturbances")
        disturbances: list[Disturbance] = []
        raw_dist = data.get("disturbances")
        if raw_dist is not None:
            dist_allowed = {**q_syms, **p_syms, **t_sym}
            for key, entry in self.names_mapping(raw_dist, dpath, "disturbances").items():
                sub = child_path(dpath, key)
                self.declare(key, sub, declared)
                entry = self.mapping(entry, sub, required=("expr", "bound"))
                disturbances.append(Disturbance(
                    name=key,
                    expr=self.expr(entry["expr"], child_path(sub, "expr"), dist_allowed),
                    bound=self.bound_expr(entry["bound"], child_path(sub, "bound"),
                                          dist_allowed)))
        d_syms: Symbols = {d.name: sym(d.name) for d in disturbances}

        kpath = child_path(path, "kinematics")
        kin = self.names_mapping(data["kinematics"], kpath, "configuration names to q'")
        for key in kin:
            if key not in configuration:
                raise self.error(child_path(kpath, key),
                                 f"{key!r} is not a configuration name",
                                 did_you_mean(key, configuration, "configuration"))
        kin_allowed = {**q_syms, **u_syms, **d_syms, **p_syms, **t_sym}
        kinematics = []
        for q in configuration:
            sub = child_path(kpath, q)
            if kin.get(q) is None:
                raise self.error(sub, f"missing kinematics for configuration {q!r}",
                                 f"add {q}: <expression for {q}'>")
            kinematics.append(self.expr(kin[q], sub, kin_allowed))

        dyn_path = child_path(path, "dynamics")
        dyn = self.mapping(data["dynamics"], dyn_path,
                           required=("mass_matrix", "input_matrix"),
                           optional=("coriolis_matrix", "gravity", "disturbance_bound"))
        qp = {**q_syms, **p_syms}
        qup = {**q_syms, **u_syms, **p_syms}
        mass = self.matrix(dyn["mass_matrix"], child_path(dyn_path, "mass_matrix"), qp)
        input_matrix = self.matrix(dyn["input_matrix"], child_path(dyn_path, "input_matrix"),
                                   qp)
        coriolis = (sp.ImmutableMatrix.zeros(2, 2) if dyn.get("coriolis_matrix") is None else
                    self.matrix(dyn["coriolis_matrix"],
                                child_path(dyn_path, "coriolis_matrix"), qup))
        gpath = child_path(dyn_path, "gravity")
        if dyn.get("gravity") is None:
            gravity = sp.ImmutableMatrix.zeros(2, 1)
        else:
            rows = self.seq(dyn["gravity"], gpath, length=2, what="entries")
            gravity = sp.ImmutableMatrix(
                [[self.expr(v, index_path(gpath, i), qp)] for i, v in enumerate(rows)])
        rho = (sp.Integer(0) if dyn.get("disturbance_bound") is None else
               self.bound_expr(dyn["disturbance_bound"],
                               child_path(dyn_path, "disturbance_bound"), {**qup, **t_sym}))

        cpath = child_path(path, "chained")
        chained = self.mapping(data["chained"], cpath, required=("state", "input"))
        spath = child_path(cpath, "state")
        states = self.seq(chained["state"], spath, min_len=3, max_len=MAX_N,
                          what="chained state expressions")
        chained_state = tuple(self.expr(v, index_path(spath, i), qp)
                              for i, v in enumerate(states))
        x_syms = {str(s): s for s in chained_symbols(len(states))}
        in_path = child_path(cpath, "input")
        inputs_raw = self.seq(chained["input"], in_path, length=2, what="expressions (v1, v2)")
        chained_input = tuple(self.expr(v, index_path(in_path, i), {**qup, **x_syms})
                              for i, v in enumerate(inputs_raw))
        return FormA(parameters=parameters, inertia_parameters=tuple(inertia),
                     configuration=configuration, velocities=velocities, inputs=inputs,
                     disturbances=tuple(disturbances), kinematics=tuple(kinematics),
                     mass_matrix=mass, input_matrix=input_matrix, coriolis_matrix=coriolis,
                     gravity=gravity, disturbance_bound=rho, chained_state=chained_state,
                     chained_input=chained_input)

    def matrix(self, value: Any, path: str, allowed: Symbols) -> sp.ImmutableMatrix:
        """A 2x2 matrix of expressions, [[a, b], [c, d]]."""
        shape_hint = "write a 2x2 matrix as [[a, b], [c, d]]"
        if not isinstance(value, list) or len(value) != 2:
            raise self.error(path, f"expected a 2x2 matrix, got {_describe(value)}",
                             shape_hint)
        rows = []
        for i, row in enumerate(value):
            rpath = index_path(path, i)
            if not isinstance(row, list) or len(row) != 2:
                raise self.error(rpath, f"expected a matrix row of 2 entries, got "
                                 f"{_describe(row)}", shape_hint)
            rows.append([self.expr(v, index_path(rpath, j), allowed)
                         for j, v in enumerate(row)])
        return sp.ImmutableMatrix(rows)

    def form_b(self, value: Any, path: str) -> FormB:
        data = self.mapping(value, path, required=("n",), optional=("uncertainty", "parameters"))
        n = self.integer(data["n"], child_path(path, "n"), minimum=3, maximum=MAX_N)
        declared: dict[str, str] = {}
        parameters: tuple[tuple[str, float], ...] = ()
        if data.get("parameters") is not None:
            parameters = self.parameter_values(data["parameters"],
                                               child_path(path, "parameters"), declared)
        x_names = [f"x{i}" for i in range(1, n + 1)]
        allowed = {**{str(s): s for s in chained_symbols(n)}, "t": T_SYM}
        upath = child_path(path, "uncertainty")
        uncertainty = []
        if data.get("uncertainty") is not None:
            raw = self.names_mapping(data["uncertainty"], upath, "chained state names")
            for key, entry in raw.items():
                sub = child_path(upath, key)
                if key not in x_names:
                    raise self.error(sub, f"{key!r} is not a chained state name (n = {n})",
                                     f"use one of x1..x{n}; " + did_you_mean(key, x_names))
                entry = self.mapping(entry, sub, required=("expr", "bound"))
                uncertainty.append(Uncertainty(
                    index=x_names.index(key),
                    expr=self.expr(entry["expr"], child_path(sub, "expr"), allowed),
                    bound=self.bound_expr(entry["bound"], child_path(sub, "bound"), allowed)))
        uncertainty.sort(key=lambda u: u.index)
        return FormB(n=n, uncertainty=tuple(uncertainty), parameters=parameters)

    # ------------------------------------------------------------------------ controller

    def eps(self, value: Any, path: str, n: int) -> tuple[float, ...]:
        """eps: one positive number for n = 3, a list of n - 2 for n > 3 (increasing)."""
        k = n - 2
        if n == 3 and not isinstance(value, list):
            return (self.number(value, path, positive=True),)
        if not isinstance(value, list) or len(value) != k:
            example = ", ".join(f"{0.1 * (i + 1):.1f}" for i in range(k))
            raise self.error(path, f"eps must be a list of {k} positive numbers for n = {n}, "
                             f"got {_describe(value)}", f"write eps: [{example}]")
        out = tuple(self.number(v, index_path(path, i), positive=True)
                    for i, v in enumerate(value))
        for i in range(1, k):
            if out[i] <= out[i - 1]:
                raise self.error(index_path(path, i), "eps must be strictly increasing "
                                 f"(eps_{i + 1} = {out[i]} <= eps_{i} = {out[i - 1]})",
                                 "order eps_1 < eps_2 < ...")
        return out

    def controller(self, value: Any, path: str,
                   model: Model) -> tuple[Controller, dict[str, Any]]:
        form_b = model.form == "B"
        hints = ({k: f"{k} applies to form A models only" for k in _FORM_A_ONLY_CONTROLLER}
                 if form_b else None)
        keys = [k for k in _CONTROLLER_KEYS if not (form_b and k in _FORM_A_ONLY_CONTROLLER)]
        data = self.mapping(value, path, required=("law",), optional=keys, hints=hints)
        n = model.n
        law_path = child_path(path, "law")
        law = self.string(data["law"], law_path)
        problem = law_problem(model.form, law)
        if problem is not None:
            raise self.error(law_path, *problem)
        eps = (None if data.get("eps") is None else
               self.eps(data["eps"], child_path(path, "eps"), n))

        gpath = child_path(path, "gamma")
        gamma_raw = data.get("gamma")
        gamma: tuple[sp.Expr, ...] | None = None
        if gamma_raw is not None and gamma_raw != "auto":
            if not isinstance(gamma_raw, list):
                raise self.error(gpath, f"expected 'auto' or a list of {n} bounds, got "
                                 f"{_describe(gamma_raw)}", "write gamma: auto")
            allowed = {**{str(s): s for s in chained_symbols(n)}, "t": T_SYM}
            items = self.seq(gamma_raw, gpath, length=n, what="bounds")
            gamma = tuple(self.bound_expr(v, index_path(gpath, i), allowed)
                          for i, v in enumerate(items))

        dpath = child_path(path, "delta")
        delta_raw = data.get("delta")
        delta: tuple[float, ...] | None = None
        if delta_raw is not None and delta_raw != "auto":
            if not isinstance(delta_raw, list):
                raise self.error(dpath, f"expected 'auto' or a list of {n} numbers, got "
                                 f"{_describe(delta_raw)}", "write delta: auto")
            delta = self.numbers(delta_raw, dpath, n, nonneg=True)

        spath = child_path(path, "smoothing")
        smoothing = self.mapping({} if data.get("smoothing") is None else data["smoothing"],
                                 spath, optional=("decay", "floor"))
        decay = (1.0 if smoothing.get("decay") is None else
                 self.number(smoothing["decay"], child_path(spath, "decay"), nonneg=True))
        floor = (0.0 if smoothing.get("floor") is None else
                 self.number(smoothing["floor"], child_path(spath, "floor"), nonneg=True))

        K = ((10.0, 10.0) if data.get("K") is None else
             self.numbers(data["K"], child_path(path, "K"), 2, positive=True, what="gains"))
        gamma_a = (0.0 if data.get("gamma_a") is None else
                   self.number(data["gamma_a"], child_path(path, "gamma_a"), nonneg=True))
        Gamma: tuple[float, ...] = ()
        defaults: dict[str, Any] = {"eps": eps, "a_hat0": None, "a_bar": None}
        if isinstance(model, FormA):
            p = len(model.inertia_parameters)
            Gamma = ((0.1,) * p if data.get("Gamma") is None else
                     self.numbers(data["Gamma"], child_path(path, "Gamma"), p, positive=True,
                                  what="gains (one per inertia parameter)"))
            for key in ("a_hat0", "a_bar"):
                if data.get(key) is not None:
                    defaults[key] = self.numbers(data[key], child_path(path, key), p,
                                                 what="values (one per inertia parameter)")
        controller = Controller(law=law, gamma=gamma, delta=delta, decay=decay, floor=floor,
                                K=K, Gamma=Gamma, gamma_a=gamma_a)
        return controller, defaults

    # ------------------------------------------------------------------------------ team

    def team(self, value: Any, path: str, model: Model,
             defaults: dict[str, Any]) -> tuple[Agent, ...]:
        data = self.names_mapping(value, path, "team fields")
        if "agents" in data and ("count" in data or "initial" in data):
            extra = "count" if "count" in data else "initial"
            raise self.error(child_path(path, extra), f"team gives both agents and {extra}",
                             "use either agents or count + initial")
        if "agents" in data or "count" not in data:
            self.mapping(data, path, required=("agents",),
                         hints={"initial": "initial goes with count"})
            return self.agent_list(data["agents"], child_path(path, "agents"), model,
                                   defaults)
        self.mapping(data, path, required=("count", "initial"))
        return self.counted_agents(data, path, model, defaults)

    def default_eps(self, defaults: dict[str, Any], where: str) -> tuple[float, ...]:
        """controller.eps, required when an agent (at ``where``) gives none."""
        eps = defaults["eps"]
        if eps is None:
            raise self.error("controller.eps", "missing required key 'eps'",
                             f"give controller.eps, or an eps for every agent "
                             f"({where} has none)")
        return eps

    def inertia_values(self, model: Model, defaults: dict[str, Any],
                       data: Mapping[str, Any], path: str
                       ) -> tuple[tuple[float, ...] | None, tuple[float, ...] | None]:
        """(a_hat0, a_bar) of one agent: its own values, the controller's, or defaults."""
        if not isinstance(model, FormA):
            return None, None
        p = len(model.inertia_parameters)
        what = "values (one per inertia parameter)"
        own = {k: (None if data.get(k) is None else
                   self.numbers(data[k], child_path(path, k), p, what=what))
               for k in ("a_hat0", "a_bar")}
        base = dict(model.parameters)
        a_bar = (own["a_bar"] or defaults["a_bar"]
                 or tuple(base[name] for name in model.inertia_parameters))
        a_hat0 = own["a_hat0"] or defaults["a_hat0"] or a_bar
        return a_hat0, a_bar

    def agent_list(self, value: Any, path: str, model: Model,
                   defaults: dict[str, Any]) -> tuple[Agent, ...]:
        items = self.seq(value, path, min_len=1, max_len=MAX_AGENTS, what="agents")
        form_a = isinstance(model, FormA)
        init_key, other_key = ("q0", "x0") if form_a else ("x0", "q0")
        dim = len(model.configuration) if isinstance(model, FormA) else model.n
        optional = ["parameters", "eps", "beta0"] + (["a_hat0", "a_bar"] if form_a else [])
        hints = {other_key: f"form {model.form} agents give {init_key}"}
        if not form_a:
            hints.update({k: f"{k} applies to form A models only" for k in ("a_hat0", "a_bar")})
        param_names = list(model.parameter_names)
        base = dict(model.parameters)
        seen: dict[str, str] = {}
        agents = []
        for i, item in enumerate(items):
            apath = index_path(path, i)
            data = self.mapping(item, apath, required=("name", init_key), optional=optional,
                                hints=hints, what="an agent mapping {name: ..., "
                                f"{init_key}: [...]}}")
            npath = child_path(apath, "name")
            name = self.string(data["name"], npath)
            if not _AGENT_NAME_RE.fullmatch(name):
                raise self.error(npath, f"invalid agent name {name[:70]!r}",
                                 "use 1-64 characters from A-Z, a-z, 0-9, _ and -")
            if name in seen:
                raise self.error(npath, f"duplicate agent name {name!r} (also at "
                                 f"{seen[name]})", "give every agent its own name")
            seen[name] = npath
            init = self.numbers(data[init_key], child_path(apath, init_key), dim,
                                what="initial values")
            params = dict(base)
            ppath = child_path(apath, "parameters")
            if data.get("parameters") is not None:
                for key, val in self.names_mapping(data["parameters"], ppath,
                                                   "parameter values").items():
                    sub = child_path(ppath, key)
                    if key not in base:
                        raise self.error(sub, f"{key!r} is not a model parameter",
                                         did_you_mean(key, param_names, "parameters"))
                    params[key] = self.number(val, sub)
            if data.get("eps") is not None:
                eps = self.eps(data["eps"], child_path(apath, "eps"), model.n)
            else:
                eps = self.default_eps(defaults, apath)
            beta0 = ((0.0,) * (model.n - 2) if data.get("beta0") is None else
                     self.numbers(data["beta0"], child_path(apath, "beta0"), model.n - 2))
            a_hat0, a_bar = self.inertia_values(model, defaults, data, apath)
            agents.append(Agent(name=name, init=init, beta0=beta0,
                                parameters=tuple(params[p] for p in param_names), eps=eps,
                                a_hat0=a_hat0, a_bar=a_bar))
        return tuple(agents)

    def counted_agents(self, data: dict[str, Any], path: str, model: Model,
                       defaults: dict[str, Any]) -> tuple[Agent, ...]:
        count = self.integer(data["count"], child_path(path, "count"), minimum=1,
                             maximum=MAX_AGENTS)
        ipath = child_path(path, "initial")
        initial = self.mapping(data["initial"], ipath, required=("seed", "box"))
        seed = self.integer(initial["seed"], child_path(ipath, "seed"), minimum=0)
        dim = len(model.configuration) if isinstance(model, FormA) else model.n
        bpath = child_path(ipath, "box")
        what = ("[lo, hi] pairs (one per configuration component)" if model.form == "A"
                else "[lo, hi] pairs (one per chained state)")
        rows = self.seq(initial["box"], bpath, length=dim, what=what)
        lo, hi = [], []
        for i, pair in enumerate(rows):
            sub = index_path(bpath, i)
            a, b = self.numbers(pair, sub, 2, what="numbers [lo, hi]")
            if a > b:
                raise self.error(sub, f"box lower bound {a} exceeds upper bound {b}",
                                 "write [lo, hi] with lo <= hi")
            lo.append(a)
            hi.append(b)
        eps = self.default_eps(defaults, child_path(path, "count"))
        states = np.random.default_rng(seed).uniform(np.array(lo), np.array(hi),
                                                     size=(count, dim))
        params = tuple(v for _, v in model.parameters)
        a_hat0, a_bar = self.inertia_values(model, defaults, {}, path)
        beta0 = (0.0,) * (model.n - 2)
        return tuple(Agent(name=f"r{i + 1}", init=tuple(float(v) for v in states[i]),
                           beta0=beta0, parameters=params, eps=eps, a_hat0=a_hat0,
                           a_bar=a_bar)
                     for i in range(count))

    def check_physical(self, model: FormA, agents: Sequence[Agent], team: Any) -> None:
        """M symmetric positive definite and B regular at the model's and every agent's
        parameter values (a zero or negative mass, a zero wheel radius)."""
        from ..model.physical import check_mass_and_input
        defaults = tuple(v for _, v in model.parameters)
        sets = [("model.dynamics.mass_matrix", defaults, "the model's parameter values")]
        seen = {defaults}
        listed = isinstance(team, dict) and "agents" in team
        for i, a in enumerate(agents):
            if a.parameters not in seen:
                seen.add(a.parameters)
                path = f"team.agents[{i}].parameters" if listed else "team"
                sets.append((path, a.parameters, f"agent {a.name}'s parameters"))
        try:
            check_mass_and_input(model, sets)
        except SpecError as exc:
            raise self.error(exc.path, exc.message, exc.hint) from None

    # ----------------------------------------------------------------------------- graph

    def agent_ref(self, value: Any, path: str, index: Mapping[str, int]) -> int:
        if not isinstance(value, str):
            raise self.error(path, f"expected an agent name, got {_describe(value)}",
                             "write the agent's name (quote names that look like numbers)")
        if value not in index:
            raise self.error(path, f"unknown agent {value!r}",
                             did_you_mean(value, list(index), "agents"))
        return index[value]

    def graph(self, value: Any, path: str, agents: Sequence[Agent]) -> Graph:
        data = self.names_mapping(value, path, "graph fields")
        if "edges" in data and "kind" in data:
            raise self.error(child_path(path, "kind"), "graph gives both edges and kind",
                             "use either edges or kind")
        generated = "kind" in data
        optional = ["directed"] + (["kind", "degree", "seed"] if generated else ["edges"])
        data = self.mapping(data, path, required=["leader"] + (["kind"] if generated else []),
                            optional=optional,
                            hints={k: f"{k} goes with kind: random"
                                   for k in ("degree", "seed") if not generated})
        if "edges" not in data and not generated:
            raise self.error(child_path(path, "edges"), "missing required key 'edges'",
                             "give edges: [[from, to], ...] or kind: ring|path|complete|"
                             "star|random")
        directed = (False if data.get("directed") is None else
                    self.boolean(data["directed"], child_path(path, "directed")))
        index = {a.name: i for i, a in enumerate(agents)}
        m = len(agents)
        kind: str | None = None
        if generated:
            kind = self.choice(data["kind"], child_path(path, "kind"), GRAPH_KINDS)
            for key in ("degree", "seed"):
                if kind != "random" and data.get(key) is not None:
                    raise self.error(child_path(path, key),
                                     f"{key} applies to kind: random only",
                                     f"remove {key} or use kind: random")
            edges = self.generated_edges(kind, m, directed, data, path)
        else:
            edges = self.edge_list(data["edges"], child_path(path, "edges"), index, directed)
        lpath = child_path(path, "leader")
        pins_raw = self.names_mapping(data["leader"], lpath, "agent names to weights")
        if not pins_raw:
            raise self.error(lpath, "no agent hears the leader",
                             "give at least one agent and its weight, e.g. {r1: 1.0}")
        pins = sorted((self.agent_ref(name, child_path(lpath, name), index),
                       self.number(w, child_path(lpath, name), positive=True))
                      for name, w in pins_raw.items())
        self.check_reachable(path, agents, edges, directed, [j for j, _ in pins])
        return Graph(directed=directed, edges=tuple(edges), leader=tuple(pins))

    def edge_list(self, value: Any, path: str, index: Mapping[str, int],
                  directed: bool) -> list[tuple[int, int, float]]:
        items = self.seq(value, path, max_len=MAX_EDGES, what="edges")
        edges: list[tuple[int, int, float]] = []
        seen: dict[tuple[int, int], str] = {}
        for k, item in enumerate(items):
            epath = index_path(path, k)
            if not isinstance(item, list) or len(item) not in (2, 3):
                raise self.error(epath, f"expected an edge [from, to] or [from, to, weight], "
                                 f"got {_describe(item)}", "write [r1, r2] or [r1, r2, 0.5]")
            a = self.agent_ref(item[0], index_path(epath, 0), index)
            b = self.agent_ref(item[1], index_path(epath, 1), index)
            w = (1.0 if len(item) == 2 else
                 self.number(item[2], index_path(epath, 2), positive=True))
            if a == b:
                raise self.error(epath, f"self loop on agent {item[0]!r}",
                                 "remove the edge; agents do not listen to themselves")
            key = (a, b) if directed else (min(a, b), max(a, b))
            if key in seen:
                raise self.error(epath, f"duplicate edge {item[0]} -> {item[1]} (also at "
                                 f"{seen[key]})", "give every edge once" +
                                 ("" if directed else "; undirected edges work both ways"))
            seen[key] = epath
            edges.append((a, b, w))
        return edges

    def generated_edges(self, kind: str, m: int, directed: bool, data: Mapping[str, Any],
                        path: str) -> list[tuple[int, int, float]]:
        """Edges of a ring, path, star, complete or random graph over agents in order."""
        kpath = child_path(path, "kind")
        if kind == "complete":
            size = m * (m - 1) // (1 if directed else 2)
            if size > MAX_EDGES:
                raise self.error(kpath, f"a complete graph on {m} agents has {size} edges "
                                 f"(more than {MAX_EDGES})", "use kind: random or ring")
            return [(i, j, 1.0) for i in range(m) for j in range(m)
                    if i != j and (directed or i < j)]
        if kind == "path":
            return [(i, i + 1, 1.0) for i in range(m - 1)]
        if kind == "ring":
            ring = [(i, i + 1, 1.0) for i in range(m - 1)]
            return ring + ([(m - 1, 0, 1.0)] if m >= 3 else [])
        if kind == "star":
            return [(0, j, 1.0) for j in range(1, m)]
        degree = (2 if data.get("degree") is None else
                  self.integer(data["degree"], child_path(path, "degree"), minimum=1))
        seed = (1 if data.get("seed") is None else
                self.integer(data["seed"], child_path(path, "seed"), minimum=0))
        k = min(degree, m - 1)
        if m * k > MAX_EDGES:
            raise self.error(child_path(path, "degree"), f"the random graph would have "
                             f"{m * k} edges (more than {MAX_EDGES})", "lower degree")
        rng = np.random.default_rng(seed)
        edges: list[tuple[int, int, float]] = []
        seen: set[tuple[int, int]] = set()
        for i in range(m):
            if k == 0:
                continue
            # Same draw as rng.choice(<agents other than i>, k, replace=False).
            for j in rng.choice(m - 1, size=k, replace=False):
                j = int(j) + (1 if j >= i else 0)
                key = (j, i) if directed else (min(i, j), max(i, j))
                if key not in seen:
                    seen.add(key)
                    edges.append((j, i, 1.0))
        return edges

    def check_reachable(self, path: str, agents: Sequence[Agent],
                        edges: Sequence[tuple[int, int, float]], directed: bool,
                        pinned: Sequence[int]) -> None:
        """Every agent must be reachable from the leader along from -> to edges."""
        m = len(agents)
        adjacency: list[list[int]] = [[] for _ in range(m)]
        for a, b, _ in edges:
            adjacency[a].append(b)
            if not directed:
                adjacency[b].append(a)
        reached = [False] * m
        queue = deque(pinned)
        for j in pinned:
            reached[j] = True
        while queue:
            a = queue.popleft()
            for b in adjacency[a]:
                if not reached[b]:
                    reached[b] = True
                    queue.append(b)
        missing = [agents[i].name for i in range(m) if not reached[i]]
        if missing:
            shown = ", ".join(missing[:10]) + (", ..." if len(missing) > 10 else "")
            raise self.error(path, f"{len(missing)} agent(s) cannot be reached from the "
                             f"leader: {shown}", "add edges from reached agents towards "
                             "them (from -> to) or list them under graph.leader")

    # ---------------------------------------------------------------------------- leader

    def leader(self, value: Any, path: str, model: Model) -> Leader:
        form_a = isinstance(model, FormA)
        init_key, other_key = ("q0", "x0") if form_a else ("x0", "q0")
        data = self.mapping(value, path, required=(init_key, "velocities"),
                            hints={other_key: f"form {model.form} leaders give {init_key}"})
        dim = len(model.configuration) if isinstance(model, FormA) else model.n
        init = self.numbers(data[init_key], child_path(path, init_key), dim,
                            what="initial values")
        names = model.velocities if isinstance(model, FormA) else ("v1", "v2")
        vpath = child_path(path, "velocities")
        vel = self.mapping(data["velocities"], vpath, required=names,
                           what=f"a mapping {{{names[0]}: ..., {names[1]}: ...}}")
        allowed = {"t": T_SYM}
        return Leader(init=init, velocities=tuple(
            self.expr(vel[v], child_path(vpath, v), allowed) for v in names))

    # ------------------------------------------------------------------------ simulation

    def simulation(self, value: Any, path: str, model: Model, m: int) -> Simulation:
        data = self.mapping(value, path, required=("t_final", "dt"),
                            optional=("method", "record_every", "initial_velocity"))
        t_final = self.number(data["t_final"], child_path(path, "t_final"), positive=True)
        dt_path = child_path(path, "dt")
        dt = self.number(data["dt"], dt_path, positive=True)
        if dt > t_final:
            raise self.error(dt_path, f"dt = {dt!r} exceeds t_final = {t_final!r}",
                             "use dt <= t_final")
        if data.get("method") is not None:       # validated; rk4 is the only method
            self.choice(data["method"], child_path(path, "method"), METHODS)
        record_every = (1 if data.get("record_every") is None else
                        self.integer(data["record_every"], child_path(path, "record_every"),
                                     minimum=1))
        initial_velocity = ("rest" if data.get("initial_velocity") is None else
                            self.choice(data["initial_velocity"],
                                        child_path(path, "initial_velocity"),
                                        INITIAL_VELOCITIES))
        check_run_size(t_final, dt, record_every, model, m, error=self.error,
                       paths={"steps": dt_path,
                              "record_every": child_path(path, "record_every")})
        return Simulation(t_final=t_final, dt=dt, record_every=record_every,
                          initial_velocity=initial_velocity)
