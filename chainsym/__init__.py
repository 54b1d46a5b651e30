"""chainsym: distributed tracking controllers for fleets of nonholonomic robots.

Pipeline: spec (YAML) -> symbolic derivation (SymPy) -> emitted CasADi functions ->
compiled C -> fixed-step multi-agent integrator -> results, plots, LaTeX
(``chainsym.pipeline`` states the stages). The Python API::

    import chainsym
    spec = chainsym.load_spec("paper-unicycle")      # a bundled spec; or a path, or YAML text
    spec = spec.with_values({"controller.eps": 0.4, "simulation.t_final": 5})
    result = chainsym.simulate(spec, law="kinematic")
    result.summary.max_final_z_error, result.data["x"].shape
    result.save("results/eps-0.4")
    ctrl = chainsym.controller(spec, law="adaptive")      # drive your own plant
    tau = ctrl.step(0.0, q, u)                              # (m, 2), held over ctrl.period
    table = chainsym.sweep(spec, {"controller.eps": [0.3, 0.5]}, seeds=4)   # on Dask

Every error chainsym raises is a ``ChainsymError`` (``SpecError``, ``BuildError``,
``SimulationError``, ``OutputError``). Attributes are imported on first use, so the command
line starts without loading SymPy or CasADi.
"""

from __future__ import annotations

import importlib

from .errors import (BuildError, ChainsymError, ChainsymWarning, OutputError, SimulationError,
                     SpecError)

from .version import __version__

_LAZY = {
    "load_spec": "pipeline", "derive": "pipeline", "build": "pipeline",
    "simulate": "pipeline", "Result": "pipeline", "controller": "pipeline",
    "Controller": "runtime.controller",
    "Spec": "model.spec", "LAWS": "model.vocabulary",
    "sweep": "sweeps.execute", "as_columns": "sweeps.store",
    "examples": "specfile.bundled",
}

__all__ = sorted([*_LAZY, "ChainsymError", "ChainsymWarning", "SpecError", "BuildError",
                  "SimulationError",
                  "OutputError", "__version__"])


def __getattr__(name: str):
    if name in _LAZY:
        value = getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return __all__
