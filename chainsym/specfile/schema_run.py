"""The controller and simulation parts of a spec: the law and its gains, and the run."""

from __future__ import annotations

from typing import Any

import sympy as sp

from ..model.limits import check_run_size, dividing_step as _dividing, step_remainder
from ..model.spec import Controller, Model, Simulation
from ..model.symbols import T_SYM, chained_symbols
from ..model.vocabulary import law_problem
from .schema_base import Reader, describe
from .yamlsafe import child_path, index_path

INITIAL_VELOCITIES = ("rest", "matched")
METHODS = ("rk4",)

_CONTROLLER_KEYS = ("law", "eps", "gamma", "delta", "smoothing", "K", "Gamma", "a_hat0",
                    "a_bar", "gamma_a", "boundary_layer")
_FORM_A_ONLY_CONTROLLER = ("Gamma", "a_hat0", "a_bar")


class RunReader(Reader):
    """controller and simulation."""

    def controller(self, value: Any, path: str,
                   model: Model) -> tuple[Controller, dict[str, Any]]:
        form_b = not model.is_form_a
        hints = ({k: f"{k} applies to form A models only" for k in _FORM_A_ONLY_CONTROLLER}
                 if form_b else None)
        keys = [k for k in _CONTROLLER_KEYS if not (form_b and k in _FORM_A_ONLY_CONTROLLER)]
        data = self.mapping(value, path, required=("law",), optional=keys, hints=hints)
        n = model.n
        law_path = child_path(path, "law")
        law = self.string(data["law"], law_path)
        problem = law_problem(model.form, law, getattr(model, "dynamics_given", True))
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
                                 f"{describe(gamma_raw)}", "write gamma: auto")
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
                                 f"{describe(delta_raw)}", "write delta: auto")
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
        boundary_layer = (0.0 if data.get("boundary_layer") is None else
                          self.number(data["boundary_layer"], child_path(path, "boundary_layer"),
                                      nonneg=True))
        Gamma: tuple[float, ...] = ()
        defaults: dict[str, Any] = {"eps": eps, "a_hat0": None, "a_bar": None}
        if model.is_form_a:
            p = len(model.inertia_parameters)
            Gamma = ((0.1,) * p if data.get("Gamma") is None else
                     self.numbers(data["Gamma"], child_path(path, "Gamma"), p, positive=True,
                                  what="gains (one per inertia parameter)"))
            for key in ("a_hat0", "a_bar"):
                if data.get(key) is not None:
                    defaults[key] = self.numbers(data[key], child_path(path, key), p,
                                                 what="values (one per inertia parameter)")
        controller = Controller(law=law, gamma=gamma, delta=delta, decay=decay, floor=floor,
                                K=K, Gamma=Gamma, gamma_a=gamma_a,
                                boundary_layer=boundary_layer)
        return controller, defaults

    def simulation(self, value: Any, path: str, model: Model, m: int) -> Simulation:
        data = self.mapping(value, path, required=("t_final", "dt"),
                            optional=("method", "record_every", "initial_velocity"))
        t_final = self.number(data["t_final"], child_path(path, "t_final"), positive=True)
        dt_path = child_path(path, "dt")
        dt = self.number(data["dt"], dt_path, positive=True)
        if dt > t_final:
            raise self.error(dt_path, f"dt = {dt!r} exceeds t_final = {t_final!r}",
                             "use dt <= t_final")
        end = step_remainder(t_final, dt)
        if end is not None:
            raise self.error(dt_path, f"dt = {dt!r} does not divide t_final = {t_final!r} "
                             f"(a whole number of steps ends at t = {end:.6g} s)",
                             f"use a dt that divides t_final, e.g. {_dividing(t_final, dt):g}")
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
