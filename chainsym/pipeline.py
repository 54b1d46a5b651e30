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
    from .runtime.summary import Summary
    from .runtime.outcome import Advice, StopReason

def load_spec(source: str | os.PathLike[str]):
    """Load and validate a chainsym spec.

    Parameters
    ----------
    source : str or os.PathLike
        A path to a YAML spec; the name of a bundled spec (``"paper-unicycle"``, see
        :func:`chainsym.examples`), used when no file of that name exists; or the YAML text
        itself (a string holding a newline, or starting with ``format:``).

    Returns
    -------
    Spec
        The validated, immutable spec. ``spec.with_values({...})`` gives a changed copy.

    Raises
    ------
    SpecError
        For a missing file or unknown name (the message lists the bundled specs) and for
        every problem in the spec, naming its YAML path, line and a fix.

    Examples
    --------
    >>> import chainsym
    >>> spec = chainsym.load_spec("paper-unicycle")
    >>> spec.name, spec.m
    ('paper-unicycle', 5)
    >>> spec.with_values({"simulation.t_final": 5}).simulation.t_final
    5.0
    """
    from .specfile import load_spec as _load_file, load_spec_text
    from .specfile.bundled import resolve
    if isinstance(source, str) and ("\n" in source or source.lstrip().startswith("format:")):
        return load_spec_text(source)
    if not isinstance(source, (str, os.PathLike)):
        raise SpecError("<source>", f"expected a path or YAML text, got "
                        f"{type(source).__name__}", "pass a file name or the spec's text")
    return _load_file(resolve(source))


def derive(spec, transversality: bool = True):
    """Derive every symbolic quantity of ``spec`` and run the derivation's checks.

    Parameters
    ----------
    spec : Spec
        A spec from :func:`load_spec`.
    transversality : bool, default True
        Also run the transversality check over a dense grid of angles (the slowest check).

    Returns
    -------
    Derivation
        The chained form, Lie group, transverse function and dynamics as SymPy matrices
        (``derivation.quantities``, the names of ``chainsym show``) and ``checks``, each
        with ``name``, ``passed`` and its figure (what ``chainsym check`` prints).

    Raises
    ------
    SpecError
        When the derivation refuses the spec (not of chained form, singular matrices,...).

    Examples
    --------
    >>> import chainsym
    >>> d = chainsym.derive(chainsym.load_spec("paper-unicycle"))
    >>> all(c.passed for c in d.checks)
    True
    """
    from .derivation.derive import derive as _derive
    return _derive(spec, transversality=transversality)


def build(spec, backend: str = "compiled", fast_math: bool = False, force: bool = False,
          root: str | os.PathLike[str] | None = None):
    """Generate and compile the controller code of ``spec``, or take it from the cache.

    Derives, emits, compiles and caches on a miss; a hit (the same spec hash, chainsym,
    SymPy, CasADi and compiler) loads the cached artifact.

    Parameters
    ----------
    spec : Spec
        A spec from :func:`load_spec`.
    backend : {"compiled", "vm"}, default "compiled"
        Compiled C kernels, or CasADi's interpreter (no C compiler needed; much slower).
    fast_math : bool, default False
        Compile with -ffast-math (compiled backend only): faster, results differ from the
        strict build in the last digits.
    force : bool, default False
        Rebuild even on a cache hit.
    root : str or os.PathLike, optional
        The cache folder; default ``$CHAINSYM_GENERATED``, or ``generated/`` of the
        current folder when it is unset.

    Returns
    -------
    Artifact
        ``path`` (the cache entry), ``hit`` and ``manifest`` (hash, functions, times); pass
        it to :func:`simulate` as ``artifact=`` to skip the cache lookup.

    Raises
    ------
    SpecError
        For a spec the derivation refuses.
    BuildError
        For an unknown backend or a failing build (no compiler, a compile error: the
        message says where the source was kept).

    Examples
    --------
    >>> import chainsym
    >>> art = chainsym.build(chainsym.load_spec("paper-unicycle"))
    >>> art.path.exists()
    True
    """
    from .artifacts.cache import generate
    return generate(spec, backend=backend, force=force, fast_math=fast_math,
                    root=None if root is None else Path(root))


@dataclass
class Result(Outcome):
    """One simulation, as :func:`simulate` returns it.

    Parameters
    ----------
    spec : Spec
        The spec that ran.
    law : str
        The law it ran under: ``"kinematic"``, ``"adaptive"`` or ``"robust"``.
    data : dict of str to numpy.ndarray
        The recorded arrays, those of trajectory.npz (N samples, m agents in the spec's
        order, n chained states): ``t`` (N,) in s; ``x``, ``z`` (N, m, n) the chained and
        transformed states; ``beta`` (N, m, n-2) the transverse angles in rad; ``eta``
        (N, m, 2) the kinematic command; ``xd``, ``xd_dot`` (N, n) the leader; form A:
        ``q`` (N, m, nq) and ``qd`` (N, nq) the configurations (in m and rad where the spec
        declares ``model.position`` and ``model.heading``); dynamic laws: ``u``, ``tau``
        (N, m, 2) velocities and inputs received, ``a_hat`` (N, m, p) the estimates
        (adaptive) or the constant nominal ``a_bar`` (robust); with limits ``tau_cmd`` /
        ``u_cmd`` the commands before saturation.
    summary : Summary
        The run's figures: ``summary.max_final_z_error``, ``summary.agents`` (per agent),
        ``summary.to_dict()`` (what summary.json holds), ``summary.to_dataframe()``.
    stop : StopReason
        Why the run stopped (kind, time, agent); ``result.complete`` and ``result.reason``.
    advice : list of Advice
        The warnings given before and after the run (``result.warnings`` as text).

    Examples
    --------
    >>> import chainsym
    >>> spec = chainsym.load_spec("paper-unicycle").with_values({"simulation.t_final": 1})
    >>> result = chainsym.simulate(spec, law="kinematic")
    >>> result.complete, result.data["x"].shape
    (True, (51, 5, 3))
    >>> result.to_dataframe().columns.tolist()          # doctest: +SKIP
    ['t', 'agent', 'quantity', 'value', 'unit']
    """

    spec: Any
    law: str
    data: dict                      # the arrays of trajectory.npz (see docs/spec.md)
    summary: Summary                # .to_dict() is what summary.json holds
    stop: StopReason                # why the run stopped: kind, t, agent
    advice: list[Advice] = field(default_factory=list)   # the warnings, with their figures
    #: the artifact it ran on (plot() runs it again, recording every step, for paths.png)
    artifact: Any = field(default=None, repr=False, compare=False)
    #: the step the run's advice proposes (None when it proposes none)
    suggested_dt: float | None = field(default=None, repr=False, compare=False)


    def __repr__(self) -> str:
        s = self.summary
        return (f"Result(spec={self.spec.name!r}, law={self.law!r}, agents={self.spec.m}, "
                f"samples={self.data['t'].size}, complete={self.complete}, "
                f"max_final_z_error={s.max_final_z_error!r})")

    @property
    def agents(self) -> list[str]:
        """The agents' names, in the order of the arrays' agent axis."""
        return list(self.spec.agents.names)

    def to_dataframe(self):
        """The recorded arrays as one long-format pandas DataFrame.

        Returns
        -------
        pandas.DataFrame
            Columns ``t`` (s), ``agent`` (a name, or ``"leader"``), ``quantity`` (``x1``,
            ``z2``, ``beta1``, ``eta1``, the spec's configuration, velocity and input names,
            ``tau1_cmd``, ``a_hat_m``, the leader's ``x1_dot``...), ``value`` and ``unit``
            (``m`` and ``rad`` where the spec declares ``model.position`` and
            ``model.heading``, ``rad`` for beta, ``""`` where it declares none); one row per
            sample, agent and component.

        Raises
        ------
        OutputError
            When pandas is not installed (``pip install 'chainsym[pandas]'``).

        Examples
        --------
        >>> df = result.to_dataframe()                       # doctest: +SKIP
        >>> df[df.quantity == "theta"].pivot(index="t", columns="agent",
        ...                                  values="value")   # doctest: +SKIP
        """
        from .runtime.frames import result_frame
        return result_frame(self.spec, self.law, self.data)

    def plot(self, folder: str | os.PathLike[str]) -> list[Path]:
        """Write the PNG plots (errors, paths, inputs, parameters, ...) into ``folder``.

        Parameters
        ----------
        folder : str or os.PathLike
            Created when missing; files of the same names are replaced.

        Returns
        -------
        list of pathlib.Path
            The PNG files written.
        """
        from dataclasses import replace

        from .errors import ChainsymError
        from .report.plot_context import dense_path
        from .report.plots import plot_context, write_plots
        ctx = plot_context(self.spec, self.law)
        if self.artifact is not None:    # paths.png from every step of the same run
            try:
                ctx = replace(ctx, dense_path=dense_path(self.spec, self.law, self.artifact,
                                                         self.data))
            except ChainsymError:
                pass
        return write_plots(self.data, self.summary.inertia_parameters, Path(folder),
                           self.agents, self.law, self.spec.form, ctx)

    def animate(self, out: str | os.PathLike[str], fps: int = 15, trail: float = 3.0,
                frames: int = 150, size: tuple[float, float] = (6.0, 6.0)) -> Path:
        """Write the animation of this run (as ``chainsym animate`` does).

        Parameters
        ----------
        out : str or os.PathLike
            ``FILE.gif`` (through Pillow) or ``FILE.mp4`` (needs ffmpeg).
        fps : int, default 15
            Frames per second.
        trail : float, default 3.0
            Length of the trail behind each robot in s (0: none).
        frames : int, default 150
            At most this many frames, spread evenly over the recorded samples.
        size : (float, float), default (6.0, 6.0)
            Figure size in inches (at 80 dpi).

        Returns
        -------
        pathlib.Path
            The file written.

        Raises
        ------
        OutputError
            When the file cannot be written or the writer (ffmpeg) is missing.
        """
        import tempfile

        from .report.animate import animate
        with tempfile.TemporaryDirectory(prefix="chainsym-animate-") as tmp:
            folder = self.save(Path(tmp) / "results", plots=False)
            path, _, _ = animate(folder, Path(out).resolve(), fps=fps, trail=trail,
                                 frames=frames, size=size)
        return path

    def save(self, folder: str | os.PathLike[str], plots: bool = True,
             options: dict | None = None) -> Path:
        """Write the results folder ``chainsym simulate`` writes, atomically.

        Parameters
        ----------
        folder : str or os.PathLike
            The results folder: new, or one chainsym wrote before (replaced as a whole).
        plots : bool, default True
            Also draw the PNG plots into it.
        options : dict, optional
            Recorded as summary.json's ``options`` (the command line passes its flags).

        Returns
        -------
        pathlib.Path
            The folder, holding trajectory.npz, summary.json and the plots (docs/spec.md,
            "Results").

        Raises
        ------
        OutputError
            When the folder cannot be written (nothing half-written is left).
        """
        from .report.results import write_results
        draw = self.plot if plots and self.data["t"].size > 1 else None
        doc = self.summary.to_dict()
        if options is not None:
            doc["options"] = dict(options)
        return write_results(Path(folder), self.data, doc, draw,
                             agents=self.summary.agent_arrays())


def simulate(spec, law: str | None = None, backend: str = "compiled", threads: int = 1,
             fast_math: bool = False, artifact=None, *, t_final: float | None = None,
             dt: float | None = None, check_dt: bool = False,
             allow_incomplete: bool = False, progress: bool = False,
             warn: bool = True) -> Result:
    """Build the controller of ``spec`` (unless ``artifact`` is given) and run the team.

    Parameters
    ----------
    spec : Spec
        A spec from :func:`load_spec`; its ``simulation`` block gives t_final, dt and
        record_every (change them with ``spec.with_values({"simulation.t_final": 5})``).
    law : {"kinematic", "adaptive", "robust"}, optional
        The control law (Theorem 1, 2 or 3); default the spec's ``controller.law``. Form B
        specs take ``"kinematic"`` only.
    backend : {"compiled", "vm"}, default "compiled"
        Compiled C kernels, or CasADi's interpreter (no compiler needed; much slower).
    threads : int, default 1
        OpenMP threads over the agents (used from 256 agents on; identical results).
    fast_math : bool, default False
        Use the -ffast-math build (compiled backend only).
    artifact : Artifact, optional
        A built artifact (:func:`build`) to run instead of looking one up.
    t_final, dt : float, optional
        The run's length and step in s (default: the spec's ``simulation``); ``dt`` must
        divide ``t_final``.
    check_dt : bool
        Run again at dt/2 (same recording times) and with the initial state moved by one
        ulp: ``result.summary.dt_check`` holds the step-error estimate per agent and
        whether rounding alone moves the run more than the step does.
    allow_incomplete : bool
        Return a run that did not complete (``result.complete`` False) instead of raising.
    progress : bool
        A progress bar on stderr while the run goes.
    warn : bool
        Issue each of the run's warnings as a ``ChainsymWarning`` (they are in
        ``result.summary.warnings`` either way; the command line prints them itself).

    Returns
    -------
    Result
        ``data`` (the recorded arrays: keys, shapes and units in :class:`Result`),
        ``summary`` (errors per agent), ``stop`` (why it stopped), ``advice``,
        ``complete``, ``reason``, ``warnings``; methods ``save``, ``plot``, ``animate`` and
        ``to_dataframe``. Every warning is also issued as a ``ChainsymWarning``.

    Raises
    ------
    SpecError
        For an unknown law, a law the spec's form does not allow, bad ``threads``,
        ``t_final`` or ``dt``, or a spec the derivation refuses.
    BuildError
        When the controller cannot be built (no C compiler: use ``backend="vm"``).
    SimulationError
        The run did not complete (a non-finite state, an agent outside model.domain, a
        step too large for the closed loop); the partial Result, with the last finite
        state, is the exception's ``result``. Not raised with ``allow_incomplete``.
    Interruption
        SIGINT or SIGTERM stopped the run (its partial Result is ``result``), unless
        ``allow_incomplete``.

    Examples
    --------
    >>> import chainsym
    >>> spec = chainsym.load_spec("paper-unicycle").with_values({"simulation.t_final": 2})
    >>> result = chainsym.simulate(spec, law="kinematic")
    >>> result.complete
    True
    >>> result.summary.max_final_z_error < 1
    True

    Notes
    -----
    The function is long for this reference only: its body checks the law and the run's
    options, runs once (twice with ``check_dt``) and issues the warnings here, so that
    ``stacklevel`` points at the caller.
    """
    import warnings

    from .errors import ChainsymWarning
    from .model.limits import override_run
    from .model.vocabulary import require_law
    from .runtime.simulate import simulate as _run
    law = require_law(spec.form, spec.controller.law if law is None else law, "law",
                      getattr(spec.model, "dynamics_given", True))
    _check_threads(threads)
    spec = override_run(spec, t_final=t_final, dt=dt,
                        names={"t_final": "t_final", "dt": "dt", "record_every": "dt"})
    if artifact is None:
        artifact = build(spec, backend=backend, fast_math=fast_math)
    res = _run(spec, law, artifact=artifact, threads=threads, quiet=not progress,
               check_dt=bool(check_dt))
    result = Result(spec, law, res.data, res.summary, res.stop, list(res.advice), artifact,
                    res.suggested_dt)
    for text in (res.summary.warnings if warn else ()):
        warnings.warn(text, ChainsymWarning, stacklevel=2)
    if not result.complete and not allow_incomplete:
        raise _stopped(result)
    return result


def _check_threads(threads) -> None:
    """A SpecError for ``threads`` that is not a whole number >= 1."""
    if not isinstance(threads, int) or isinstance(threads, bool) or threads < 1:
        raise SpecError("threads", f"must be a whole number >= 1, got {threads!r}",
                        "pass e.g. threads=2")


def _stopped(result: Result) -> Exception:
    """The error of a run that did not complete, carrying its partial ``result``: an
    Interruption for a signal, else a SimulationError saying what to try."""
    from .errors import Interruption, SimulationError
    from .runtime.outcome import stop_hint
    stop, spec = result.stop, result.spec
    message = (f"simulation stopped: {stop.text}; the partial results (up to the last "
               f"finite state, t = {result.summary.t_reached:.6g} s) are this error's "
               "result")
    if stop.kind.signal:
        err = Interruption(stop.kind.value, message)
    else:
        noise = getattr(spec.network, "noise", None)
        err = SimulationError(message, stop_hint(stop, result.advice, result.law,
                                                 spec.simulation.dt, result.suggested_dt,
                                                 api=True, noise=noise)
                              + "; or pass allow_incomplete=True to get it returned")
    err.result = result
    return err


def controller(spec, law: str | None = None, backend: str | None = None, artifact=None):
    """The team's controller, to drive any plant (docs/math.md, section 14).

    Parameters
    ----------
    spec : Spec, str or os.PathLike
        A Spec, or what ``load_spec`` takes (a path, a bundled spec's name, YAML text).
    law : {"kinematic", "adaptive", "robust"}, optional
        Default: the spec's controller.law.
    backend : {"compiled", "vm"}, optional
        The generated library, or CasADi's interpreter; default compiled, and the vm on a
        machine without a C compiler.
    artifact : Artifact, optional
        An artifact of ``spec`` already built (default: ``build`` it, a cache hit when it
        exists).

    Returns
    -------
    Controller
        ``step(t, q, u=None)`` returns the inputs to hold over the next ``period`` (the
        spec's dt): torques (m, 2) for the adaptive and robust laws, velocities u (m, 2)
        for the form-A kinematic law, chained v for form B; ``reset()``, ``state``,
        ``agent(j)`` (one robot fed its neighbours' messages).

    Raises
    ------
    SpecError
        For a law the spec's form does not run.
    BuildError
        When the artifact cannot be built.

    Examples
    --------
    >>> ctrl = chainsym.controller(spec, law="adaptive")     # doctest: +SKIP
    >>> tau = ctrl.step(0.0, q, u)     # (m, 2) torques over ctrl.period  # doctest: +SKIP
    """
    from .model.vocabulary import has_dynamics, require_law
    from .runtime.controller import Controller
    if isinstance(spec, (str, os.PathLike)):
        spec = load_spec(spec)
    law = require_law(spec.form, spec.controller.law if law is None else law, "law",
                      has_dynamics(spec.model))
    if artifact is None:
        if backend is None:
            from .artifacts.compiler import find_compiler
            from .errors import BuildError
            try:
                find_compiler()
                backend = "compiled"
            except BuildError:
                backend = "vm"
        artifact = build(spec, backend=backend)
    return Controller(spec, law, artifact)
