"""The stage sequence, stated once, and the public Python API built on it.

    load      YAML -> plain document (specfile.yamlsafe)
    validate  document -> immutable Spec (specfile.schema)
    derive    Spec -> Derivation: chained form, Lie group, transverse function, dynamics,
              and their checks (derivation)
    emit      Derivation -> per-agent CasADi functions and layouts (codegen.functions)
    compile   CasADi functions -> C kernels + driver -> shared library (codegen.kernel, cprint,
              artifacts.compiler); or serialized functions for the vm backend
    cache     the artifact under its content key (artifacts.cache)
    simulate  artifact + Spec -> recorded trajectories and a summary (runtime)
    report    results folder, plots, show, LaTeX (report)

``build`` runs derive -> emit -> compile -> cache (a cache hit skips all four); ``simulate``
builds first and then runs. No later stage calls an earlier one behind its caller's back.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .errors import SpecError
from .runtime.outcome import Outcome

if TYPE_CHECKING:
    from .report.summary import Summary
    from .runtime.outcome import Advice, StopReason

BACKENDS = ("compiled", "vm")


def load_spec(source: str | os.PathLike[str]):
    """Load and validate a spec from a file path or from YAML text (a string holding a
    newline, or starting with ``format:``). Raises SpecError."""
    from .specfile import load_spec as _load_file, load_spec_text
    if isinstance(source, str) and ("\n" in source or source.lstrip().startswith("format:")):
        return load_spec_text(source)
    if not isinstance(source, (str, os.PathLike)):
        raise SpecError("<source>", f"expected a path or YAML text, got "
                        f"{type(source).__name__}", "pass a file name or the spec's text")
    if not os.path.exists(source):
        raise SpecError("SPEC", f"no such file: {os.fspath(source)}",
                        "give the path of a chainsym YAML spec, or its text")
    return _load_file(source)


def derive(spec, transversality: bool = True):
    """Every derived quantity of ``spec`` with its checks (a ``Derivation``)."""
    from .derivation.derive import derive as _derive
    return _derive(spec, transversality=transversality)


def _backend(backend: str, fast_math: bool) -> None:
    from .errors import BuildError
    if backend not in BACKENDS:
        raise BuildError(f"unknown backend '{backend}'", "use backend='compiled' or 'vm'")
    if fast_math and backend != "compiled":
        raise BuildError("fast_math applies to the compiled backend only",
                         "drop fast_math or use backend='compiled'")


def build(spec, backend: str = "compiled", fast_math: bool = False, force: bool = False,
          root: str | os.PathLike[str] | None = None):
    """The artifact of ``spec`` (derive, emit, compile and cache on a miss). Raises
    SpecError for a spec the derivation refuses and BuildError for a failing build."""
    from .artifacts.cache import generate
    _backend(backend, fast_math)
    return generate(spec, backend=backend, force=force, fast_math=fast_math,
                    root=None if root is None else Path(root))


@dataclass
class Result(Outcome):
    """One simulation: the recorded arrays, the summary, why it stopped and the advice
    given before it ran."""

    spec: Any
    law: str
    data: dict                      # the arrays of trajectory.npz (see docs/spec.md)
    summary: Summary                # .to_dict() is what summary.json holds
    stop: StopReason                # why the run stopped: kind, t, agent
    advice: list[Advice] = field(default_factory=list)   # the warnings, with their figures


    @property
    def agents(self) -> list[str]:
        return list(self.spec.agents.names)

    def plot(self, folder: str | os.PathLike[str]) -> list[Path]:
        """Write the PNG plots into ``folder``; returns their paths."""
        from .report.plots import plot_context, write_plots
        return write_plots(self.data, self.summary.inertia_parameters, Path(folder),
                           self.agents, self.law, self.spec.form,
                           plot_context(self.spec, self.law))

    def animate(self, out: str | os.PathLike[str], fps: int = 15, trail: float = 3.0,
                frames: int = 150, size: tuple[float, float] = (6.0, 6.0)) -> Path:
        """Write the animation of this run (``chainsym animate``) to ``out`` (.gif through
        Pillow, .mp4 through ffmpeg); returns its path."""
        import tempfile

        from .report.animate import animate
        with tempfile.TemporaryDirectory(prefix="chainsym-animate-") as tmp:
            folder = self.save(Path(tmp) / "results", plots=False)
            path, _, _ = animate(folder, Path(out).resolve(), fps=fps, trail=trail,
                                 frames=frames, size=size)
        return path

    def save(self, folder: str | os.PathLike[str], plots: bool = True) -> Path:
        """Write trajectory.npz, summary.json (and plots) into ``folder``, atomically."""
        from .report.results import write_results
        draw = self.plot if plots and self.data["t"].size > 1 else None
        return write_results(Path(folder), self.data, self.summary, draw)


def simulate(spec, law: str | None = None, backend: str = "compiled", threads: int = 1,
             fast_math: bool = False, artifact=None) -> Result:
    """Build (unless ``artifact`` is given) and run ``spec`` under ``law`` (default: the
    spec's). A run that stops early (non-finite state, interruption) returns a Result with
    ``complete`` False and the data up to that point."""
    from .model.vocabulary import require_law
    from .runtime.simulate import simulate as _run
    law = require_law(spec.form, spec.controller.law if law is None else law, "law",
                      getattr(spec.model, "dynamics_given", True))
    if not isinstance(threads, int) or isinstance(threads, bool) or threads < 1:
        raise SpecError("threads", f"must be a whole number >= 1, got {threads!r}",
                        "pass e.g. threads=2")
    if artifact is None:
        artifact = build(spec, backend=backend, fast_math=fast_math)
    res = _run(spec, law, artifact=artifact, threads=threads, quiet=True)
    return Result(spec, law, res.data, res.summary, res.stop, list(res.advice))
