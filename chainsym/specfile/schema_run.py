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
        gamma = self.controller_gamma(data.get("gamma"), child_path(path, "gamma"), n)
        delta = self.controller_delta(data.get("delta"), child_path(path, "delta"), n)
        decay, floor = self.smoothing(data.get("smoothing"), child_path(path, "smoothing"))
        K = ((10.0, 10.0) if data.get("K") is None else
             self.numbers(data["K"], child_path(path, "K"), 2, positive=True, what="gains"))
        gamma_a = (0.0 if data.get("gamma_a") is None else
                   self.number(data["gamma_a"], child_path(path, "gamma_a"), nonneg=True))
        boundary_layer = (0.0 if data.get("boundary_layer") is None else
                          self.number(data["boundary_layer"], child_path(path, "boundary_layer"),
                                      nonneg=True))
        defaults: dict[str, Any] = {"eps": eps, "a_hat0": None, "a_bar": None}
        Gamma = self.inertia_gains(data, path, model, defaults) if model.is_form_a else ()
        controller = Controller(law=law, gamma=gamma, delta=delta, decay=decay, floor=floor,
                                K=K, Gamma=Gamma, gamma_a=gamma_a,
                                boundary_layer=boundary_layer)
        return controller, defaults

    def controller_gamma(self, value: Any, gpath: str, n: int) -> tuple[sp.Expr, ...] | None:
        """controller.gamma: None for auto (derived), else n bounds in x and t."""
        if value is None or value == "auto":
            return None
        if not isinstance(value, list):
            raise self.error(gpath, f"expected 'auto' or a list of {n} bounds, got "
                             f"{describe(value)}", "write gamma: auto")
        allowed = {**{str(s): s for s in chained_symbols(n)}, "t": T_SYM}
        items = self.seq(value, gpath, length=n, what="bounds")
        return tuple(self.bound_expr(v, index_path(gpath, i), allowed)
                     for i, v in enumerate(items))

    def controller_delta(self, value: Any, dpath: str, n: int) -> tuple[float, ...] | None:
        """controller.delta: None for auto, else n numbers >= 0."""
        if value is None or value == "auto":
            return None
        if not isinstance(value, list):
            raise self.error(dpath, f"expected 'auto' or a list of {n} numbers, got "
                             f"{describe(value)}", "write delta: auto")
        return self.numbers(value, dpath, n, nonneg=True)

    def smoothing(self, value: Any, spath: str) -> tuple[float, float]:
        """controller.smoothing: (decay, floor), 1 and 0 where left out."""
        smoothing = self.mapping({} if value is None else value, spath,
                                 optional=("decay", "floor"))
        decay = (1.0 if smoothing.get("decay") is None else
                 self.number(smoothing["decay"], child_path(spath, "decay"), nonneg=True))
        floor = (0.0 if smoothing.get("floor") is None else
                 self.number(smoothing["floor"], child_path(spath, "floor"), nonneg=True))
        return decay, floor

    def inertia_gains(self, data: dict[str, Any], path: str, model: Model,
                      defaults: dict[str, Any]) -> tuple[float, ...]:
        """Form A: controller.Gamma (0.1 each where left out); a_hat0 and a_bar, when given,
        into the team's ``defaults``. One value per inertia parameter each."""
        p = len(model.inertia_parameters)
        Gamma = ((0.1,) * p if data.get("Gamma") is None else
                 self.numbers(data["Gamma"], child_path(path, "Gamma"), p, positive=True,
                              what="gains (one per inertia parameter)"))
        for key in ("a_hat0", "a_bar"):
            if data.get(key) is not None:
                defaults[key] = self.numbers(data[key], child_path(path, key), p,
                                             what="values (one per inertia parameter)")
        return Gamma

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
