"""The model part of a spec: form A (a physical robot) or form B (already chained).

Names the model declares are checked once (identifiers, declared once across the model, not
reserved: ``reserved_problem`` refuses the expression language's names and the symbols
chainsym creates itself, from ``model.symbols``) and become real SymPy symbols; every expression is parsed against the names its
field may use.
"""

from __future__ import annotations

import keyword
import re
from typing import Any, Sequence

import sympy as sp

from ..model.spec import Disturbance, FormA, FormB, Model, Uncertainty
from ..model.symbols import T_SYM, chained_symbols, reserved_by, reserved_summary, sym
from .expr import CONSTANTS, FUNCTIONS
from .schema_base import Reader, Symbols, describe, did_you_mean
from .yamlsafe import child_path, index_path

MAX_N = 99

IDENT_RE = re.compile(r"[A-Za-z][A-Za-z0-9_]{0,63}")

_FORM_A_REQUIRED = ("parameters", "configuration", "velocities", "inputs", "kinematics")
#: model.chained is optional: absent, the derivation finds the transform from the
#: kinematics (derivation.chained_search); model.chained.input is optional beside state.
#: model.dynamics (with inertia_parameters) is optional for a spec run only under the
#: kinematic law.
_FORM_A_KEYS = _FORM_A_REQUIRED + ("inertia_parameters", "dynamics", "chained",
                                    "disturbances", "domain", "input_limits",
                                    "velocity_limits", "position", "heading")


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
        if (IDENT_RE.fullmatch(candidate) and reserved_by(candidate, configuration) is None
                and candidate not in FUNCTIONS):
            return candidate
    return "k"


class ModelReader(Reader):
    """model: form A or form B."""

    #: the form A configuration names once declared (their rates d<q> are reserved)
    configuration: tuple[str, ...] = ()

    def model(self, value: Any, path: str) -> Model:
        data = self.names_mapping(value, path, "model fields")
        if "chained_form" in data:
            mixed = [k for k in data if k not in ("chained_form", "domain")]
            if mixed:
                raise self.error(child_path(path, mixed[0]),
                                 f"model mixes chained_form with {mixed[0]!r}",
                                 "use either the form A fields or chained_form, not both")
            fb = self.form_b(data["chained_form"], child_path(path, "chained_form"))
            if data.get("domain") is None:
                return fb
            from dataclasses import replace
            return replace(fb, domain=self.domain(data["domain"], child_path(path, "domain"),
                                                  list(fb.state_names), "chained state"))
        if not any(k in data for k in _FORM_A_KEYS):
            unknown = [k for k in data if k not in _FORM_A_KEYS]
            if unknown:
                self.mapping(data, path, optional=_FORM_A_KEYS + ("chained_form",))
            raise self.error(path, "model needs either the form A fields or chained_form",
                             "give parameters, configuration, velocities, inputs and "
                             "kinematics (with dynamics, inertia_parameters and chained "
                             "optional), or chained_form: {n: ...}")
        self.mapping(data, path, required=_FORM_A_REQUIRED, optional=_FORM_A_KEYS,
                     hints={"n": "form B: put n under chained_form"})
        if data.get("dynamics") is not None and data.get("inertia_parameters") is None:
            raise self.error(child_path(path, "inertia_parameters"),
                             "missing required key 'inertia_parameters'",
                             "list the parameters the dynamics are linear in, e.g. [m, I]")
        return self.form_a(data, path)

    def declare(self, name: Any, path: str, declared: dict[str, str]) -> str:
        """Check one declared name and record it for uniqueness."""
        if not isinstance(name, str):
            raise self.error(path, f"expected a name, got {describe(name)}",
                             "write an identifier such as theta")
        if name.startswith("_"):
            raise self.error(path, f"name {name!r} is reserved (leading underscore)",
                             "choose a name that starts with a letter")
        if not IDENT_RE.fullmatch(name) or keyword.iskeyword(name):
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
        dynamics_given = data.get("dynamics") is not None
        inertia = self.inertia_list(data.get("inertia_parameters"),
                                    child_path(path, "inertia_parameters"), names)
        configuration, velocities, inputs = self.robot_names(data, path, declared)
        p_syms: Symbols = {p: sym(p) for p in names}
        q_syms: Symbols = {q: sym(q) for q in configuration}
        u_syms: Symbols = {u: sym(u) for u in velocities}
        t_sym: Symbols = {"t": T_SYM}
        disturbances = self.disturbance_list(data.get("disturbances"),
                                             child_path(path, "disturbances"), declared,
                                             {**q_syms, **p_syms, **t_sym})
        d_syms: Symbols = {d.name: sym(d.name) for d in disturbances}
        kinematics = self.kinematics(data["kinematics"], child_path(path, "kinematics"),
                                     configuration,
                                     {**q_syms, **u_syms, **d_syms, **p_syms, **t_sym})
        qp = {**q_syms, **p_syms}
        qup = {**q_syms, **u_syms, **p_syms}
        dyn_path = child_path(path, "dynamics")
        dyn, mass, input_matrix, coriolis, gravity, rho = self.dynamics(
            data.get("dynamics"), dyn_path, qp, qup, t_sym)
        chained_state, chained_input = self.chained_maps(data, path, configuration, qp, qup)
        input_limits = self.limits(data.get("input_limits"), child_path(path, "input_limits"),
                                   inputs, "inputs")
        velocity_limits = self.limits(data.get("velocity_limits"),
                                      child_path(path, "velocity_limits"), velocities,
                                      "velocities")
        position, heading = self.pose(data, path, configuration)
        domain = (() if data.get("domain") is None else
                  self.domain(data["domain"], child_path(path, "domain"), configuration,
                              "configuration"))
        force = self.disturbance_force(dyn.get("disturbance_force"),
                                       child_path(dyn_path, "disturbance_force"),
                                       {**qup, **d_syms, **t_sym})
        return FormA(parameters=parameters, inertia_parameters=inertia,
                     configuration=configuration, velocities=velocities, inputs=inputs,
                     disturbances=disturbances, kinematics=kinematics,
                     mass_matrix=mass, input_matrix=input_matrix, coriolis_matrix=coriolis,
                     gravity=gravity, disturbance_bound=rho, chained_state=chained_state,
                     chained_input=chained_input, input_limits=input_limits,
                     velocity_limits=velocity_limits, position=position, heading=heading,
                     domain=domain, disturbance_force=force, dynamics_given=dynamics_given)

    def inertia_list(self, value: Any, ipath: str, names: list[str]) -> tuple[str, ...]:
        """model.inertia_parameters: declared parameters, each once (() when left out)."""
        items = (self.seq(value, ipath, min_len=1, what="parameter names")
                 if value is not None else [])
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
        return tuple(inertia)

    def robot_names(self, data: dict[str, Any], path: str, declared: dict[str, str]
                    ) -> tuple[tuple[str, ...], tuple[str, ...], tuple[str, ...]]:
        """(configuration, velocities, inputs), each name declared once; the names declared
        before the configuration are checked against it too (reserved_problem)."""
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
        return configuration, velocities, inputs

    def disturbance_list(self, value: Any, dpath: str, declared: dict[str, str],
                         allowed: Symbols) -> tuple[Disturbance, ...]:
        """model.disturbances: {name: {expr, bound}} in q, the parameters and t."""
        disturbances: list[Disturbance] = []
        if value is None:
            return ()
        for key, entry in self.names_mapping(value, dpath, "disturbances").items():
            sub = child_path(dpath, key)
            self.declare(key, sub, declared)
            entry = self.mapping(entry, sub, required=("expr", "bound"))
            disturbances.append(Disturbance(
                name=key,
                expr=self.expr(entry["expr"], child_path(sub, "expr"), allowed),
                bound=self.bound_expr(entry["bound"], child_path(sub, "bound"), allowed)))
        return tuple(disturbances)

    def kinematics(self, value: Any, kpath: str, configuration: tuple[str, ...],
                   allowed: Symbols) -> tuple[sp.Expr, ...]:
        """model.kinematics: q'_i for every configuration name, in configuration order."""
        kin = self.names_mapping(value, kpath, "configuration names to q'")
        for key in kin:
            if key not in configuration:
                raise self.error(child_path(kpath, key),
                                 f"{key!r} is not a configuration name",
                                 did_you_mean(key, configuration, "configuration"))
        kinematics = []
        for q in configuration:
            sub = child_path(kpath, q)
            if kin.get(q) is None:
                raise self.error(sub, f"missing kinematics for configuration {q!r}",
                                 f"add {q}: <expression for {q}'>")
            kinematics.append(self.expr(kin[q], sub, allowed))
        return tuple(kinematics)

    def dynamics(self, value: Any, dyn_path: str, qp: Symbols, qup: Symbols, t_sym: Symbols):
        """model.dynamics: (its mapping, M, B, C, G, rho); left out, M and B stand at the
        identity and C, G, rho at zero (the kinematic law only: never used)."""
        if value is None:
            value = {"mass_matrix": [[1, 0], [0, 1]], "input_matrix": [[1, 0], [0, 1]]}
        dyn = self.mapping(value, dyn_path,
                           required=("mass_matrix", "input_matrix"),
                           optional=("coriolis_matrix", "gravity", "disturbance_bound",
                                     "disturbance_force"))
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
        return dyn, mass, input_matrix, coriolis, gravity, rho

    def chained_maps(self, data: dict[str, Any], path: str, configuration: tuple[str, ...],
                     qp: Symbols, qup: Symbols) -> tuple[tuple, tuple]:
        """model.chained: (x(q), v(q, u, x)), () each where left out (the derivation finds
        them); without it the configuration must have 3 to MAX_N coordinates."""
        cpath = child_path(path, "chained")
        chained_state: tuple = ()
        chained_input: tuple = ()
        if data.get("chained") is not None:
            chained = self.mapping(data["chained"], cpath, required=("state",),
                                   optional=("input",))
            spath = child_path(cpath, "state")
            states = self.seq(chained["state"], spath, min_len=3, max_len=MAX_N,
                              what="chained state expressions")
            chained_state = tuple(self.expr(v, index_path(spath, i), qp)
                                  for i, v in enumerate(states))
            x_syms = {str(s): s for s in chained_symbols(len(states))}
            in_path = child_path(cpath, "input")
            if chained.get("input") is not None:
                inputs_raw = self.seq(chained["input"], in_path, length=2,
                                      what="expressions (v1, v2)")
                chained_input = tuple(self.expr(v, index_path(in_path, i),
                                                {**qup, **x_syms})
                                      for i, v in enumerate(inputs_raw))
        elif len(configuration) < 3 or len(configuration) > MAX_N:
            raise self.error(child_path(path, "configuration"),
                             f"a chained transform needs 3 to {MAX_N} configuration "
                             f"coordinates, got {len(configuration)}",
                             "give 3 or more coordinates, or model.chained.state")
        return chained_state, chained_input

    def disturbance_force(self, value: Any, fpath: str,
                          allowed: Symbols) -> sp.ImmutableMatrix | None:
        """model.dynamics.disturbance_force: d(q, u, t, disturbances), None when left out
        or zero."""
        if value is None:
            return None
        rows = self.seq(value, fpath, length=2, what="entries")
        force = sp.ImmutableMatrix(
            [[self.expr(v, index_path(fpath, i), allowed)] for i, v in enumerate(rows)])
        return None if force.is_zero_matrix else force

    def limits(self, value: Any, path: str, names: Sequence[str], what: str
               ) -> tuple[tuple[int, float, float], ...] | None:
        """model.input_limits / velocity_limits: {name: [lo, hi]} with finite lo < hi, for
        some of ``names``; (index, lo, hi) in the model's order, None when left out."""
        if value is None:
            return None
        data = self.names_mapping(value, path, f"{what} to [lo, hi]")
        if not data:
            raise self.error(path, f"no {what} listed",
                             f"give e.g. {{{names[0]}: [-1, 1]}}, or leave the field out")
        out = []
        for key, pair in data.items():
            sub = child_path(path, key)
            if key not in names:
                raise self.error(sub, f"{key!r} is not one of the model's {what}",
                                 did_you_mean(key, names, what))
            lo, hi = self.numbers(pair, sub, 2, what="numbers [lo, hi]")
            if not lo < hi:
                raise self.error(sub, f"limits [{lo!r}, {hi!r}] are empty or a single point",
                                 "write [lo, hi] with lo < hi (e.g. [-20, 20])")
            if lo > 0 or hi < 0:
                raise self.error(sub, f"limits [{lo!r}, {hi!r}] exclude 0",
                                 "give limits with lo <= 0 <= hi: a robot at rest must be "
                                 "within them")
            out.append((names.index(key), lo, hi))
        return tuple(sorted(out))

    def pose(self, data: dict[str, Any], path: str, configuration: Sequence[str]
             ) -> tuple[tuple[int, int] | None, int | None]:
        """model.position [X, Y] and model.heading theta: configuration names."""
        position = heading = None
        if data.get("position") is not None:
            ppath = child_path(path, "position")
            items = self.seq(data["position"], ppath, length=2, what="configuration names")
            idx = []
            for i, item in enumerate(items):
                sub = index_path(ppath, i)
                self.string(item, sub)
                if item not in configuration:
                    raise self.error(sub, f"{item!r} is not a configuration name",
                                     did_you_mean(item, configuration, "configuration"))
                idx.append(configuration.index(item))
            if idx[0] == idx[1]:
                raise self.error(ppath, f"position names {items[0]!r} twice",
                                 "give two different configuration names, e.g. [X, Y]")
            position = (idx[0], idx[1])
        if data.get("heading") is not None:
            hpath = child_path(path, "heading")
            item = self.string(data["heading"], hpath)
            if item not in configuration:
                raise self.error(hpath, f"{item!r} is not a configuration name",
                                 did_you_mean(item, configuration, "configuration"))
            heading = configuration.index(item)
            if position is not None and heading in position:
                raise self.error(hpath, f"{item!r} is also a position coordinate",
                                 "the heading is the configuration angle, e.g. theta")
        return position, heading

    def domain(self, value: Any, path: str, names: Sequence[str],
               what: str) -> tuple[tuple[str, float, float], ...]:
        """model.domain: {name: [lo, hi]} with lo < hi, for some of ``names``."""
        data = self.names_mapping(value, path, f"{what} names to [lo, hi]")
        out = []
        for key, val in data.items():
            sub = child_path(path, key)
            if key not in names:
                raise self.error(sub, f"{key!r} is not a {what} name",
                                 did_you_mean(key, names, what))
            lo, hi = self.numbers(val, sub, 2, what="bounds [lo, hi]")
            if not lo < hi:
                raise self.error(sub, f"the domain of {key} is empty: lo = {lo:g} is not "
                                 f"below hi = {hi:g}", "write [lo, hi] with lo < hi, e.g. "
                                 "[-1.4, 1.4]")
            out.append((key, lo, hi))
        order = list(names)
        return tuple(sorted(out, key=lambda e: order.index(e[0])))

    def matrix(self, value: Any, path: str, allowed: Symbols) -> sp.ImmutableMatrix:
        """A 2x2 matrix of expressions, [[a, b], [c, d]]."""
        shape_hint = "write a 2x2 matrix as [[a, b], [c, d]]"
        if not isinstance(value, list) or len(value) != 2:
            raise self.error(path, f"expected a 2x2 matrix, got {describe(value)}",
                             shape_hint)
        rows = []
        for i, row in enumerate(value):
            rpath = index_path(path, i)
            if not isinstance(row, list) or len(row) != 2:
                raise self.error(rpath, f"expected a matrix row of 2 entries, got "
                                 f"{describe(row)}", shape_hint)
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
