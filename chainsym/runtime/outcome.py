"""How a run ended and what to try next, as records the runtime makes and the CLI renders.

``StopReason`` says why the loop stopped (its ``kind``, the time, the agent); ``Advice`` is
a pre-run warning with its figures (a step to try, a smoothing floor to try). Their
``text`` is what summary.json's ``reason`` and ``warnings`` hold.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum


class StopKind(str, Enum):
    """Why the main loop stopped."""

    COMPLETE = "complete"
    NONFINITE = "non-finite state"
    EVALUATION = "evaluation failure"
    OUTSIDE = "left the model's domain"
    STEP = "step too large for the closed loop"
    SIGINT = "SIGINT"
    SIGTERM = "SIGTERM"

    @property
    def failure(self) -> bool:
        """The state or the law went wrong (as against a complete run or a signal)."""
        return self in (StopKind.NONFINITE, StopKind.EVALUATION, StopKind.OUTSIDE,
                        StopKind.STEP)

    @property
    def signal(self) -> bool:
        return self in (StopKind.SIGINT, StopKind.SIGTERM)


@dataclass(frozen=True)
class StopReason:
    """Why a run stopped: ``kind``, the time ``t`` (s) it stopped at, and for a failure the
    agent whose state went wrong (``"leader"`` for the leader)."""

    kind: StopKind
    t: float
    agent: str | None = None
    detail: str | None = None        # OUTSIDE: "theta = 1.41 is not in [-1.4, 1.4]"
    #: STEP: the engine's own finding when the closed-loop check explained it (e.g.
    #: "non-finite state at t = 0.004 s"), else None
    symptom: str | None = None

    @property
    def complete(self) -> bool:
        return self.kind is StopKind.COMPLETE

    @property
    def text(self) -> str | None:
        """summary.json's ``reason``: None for a complete run."""
        if self.kind is StopKind.OUTSIDE:
            return (f"agent {self.agent} left the model's domain at t = {self.t:.6g} s: "
                    f"{self.detail}")
        if self.kind is StopKind.STEP:
            text = (f"the step is too large for the closed loop at t = {self.t:.6g} s, "
                    f"agent {self.agent}, mode {self.detail}")
            return text + (f" (then: {self.symptom})" if self.symptom else "")
        if self.kind.failure:
            return f"{self.kind.value} at t = {self.t:.6g} s in agent {self.agent}"
        if self.kind.signal:
            return f"interrupted by {self.kind.value} at t = {self.t:.6g} s"
        return None

    def __str__(self) -> str:
        return self.text or "complete"


@dataclass(frozen=True)
class Advice:
    """A warning from the checks before the loop, with the figures behind it.

    ``cause`` is ``"stiffness"`` (dt times the estimated closed-loop rate is beyond RK4's
    stable range), ``"closed loop"`` (dt times the spectral radius of an agent's closed-loop
    Jacobian is beyond RK4's boundary: ``agent``, ``mode``, ``boundary``), ``"turn rate"``
    (beta' at t = 0 turns too far per step) or ``"transient"`` (the demand or the Lyapunov
    parts at t = 0: ``note`` holds the text); ``figure`` is dt * rate or the radians per
    step, ``rate`` the rate (1/s or rad/s). Every Advice of one run proposes the same
    ``suggested_dt`` (``unify_steps``): a round divisor of t_final."""

    cause: str
    figure: float
    rate: float
    suggested_dt: float
    suggested_floor: float | None = None
    t: float = 0.0                      # turn rate: when beta' was that fast
    agent: str | None = None            # closed loop: the agent and the mode
    mode: str | None = None
    boundary: float | None = None       # closed loop: RK4's boundary on the mode's ray
    note: str | None = None             # transient: the warning's text

    @property
    def shown_dt(self) -> float:
        """The suggested step as the text shows it (six significant digits; the step
        divides t_final)."""
        return float(f"{self.suggested_dt:.6g}")

    @property
    def text(self) -> str:
        if self.cause == "transient":
            return f"transient: {self.note}"
        if self.cause == "closed loop":
            when = "0" if self.t == 0 else f"{self.t:.4g} s"
            return (f"stiffness: the closed loop of agent {self.agent} at t = {when} has dt * "
                    f"rho = {self.figure:.3g} (rho {self.rate:.3g}/s, mode {self.mode}), beyond "
                    f"RK4's stable boundary {self.boundary:.3g}; try --dt "
                    f"{self.suggested_dt:.6g}")
        if self.cause == "stiffness":
            text = (f"stiffness: dt * rate = {self.figure:.2f} (rate {self.rate:.3g}/s) is "
                    f"beyond RK4's stable range (~2.5); try --dt {self.suggested_dt:.6g}")
            if self.suggested_floor is not None:
                text += f" or controller.smoothing.floor >= {self.suggested_floor:.2g}"
            return text
        when = "0" if self.t == 0 else f"{self.t:.4g} s"
        return (f"stiffness: beta' reaches {self.rate:.3g} rad/s at t = {when}, {self.figure:.2g} "
                f"rad per step; try --dt {self.suggested_dt:.6g} or a larger eps (G^-1 grows "
                "like 1/eps^2)")

    def __str__(self) -> str:
        return self.text


def unify_steps(advice: list[Advice], dt: float, t_final: float,
                extra: tuple[float, ...] = ()) -> tuple[list[Advice], float | None]:
    """One step for every warning and error of a run: the largest round divisor of t_final
    (model.limits.nice_step) not above the smallest step any check proposes (``extra``:
    steps from checks that are not Advice, e.g. the closed loop at the stop); the advice
    with that step, and the step (None when no check proposes one below dt)."""
    from dataclasses import replace

    from ..model.limits import nice_step
    want = [a.suggested_dt for a in advice if a.cause != "transient" and
            0 < a.suggested_dt < dt] + [s for s in extra if 0 < s < dt]
    if not want:
        return advice, None
    step = nice_step(t_final, min(want))
    return [replace(a, suggested_dt=step) if a.cause != "transient" else a
            for a in advice], step


class Outcome:
    """What a finished run says of itself, from its ``stop`` (a StopReason) and ``advice``
    (a list of Advice): shared by the runtime's result and the API's Result."""

    @property
    def complete(self) -> bool:
        return self.stop.complete

    @property
    def reason(self) -> str | None:
        """Why the run stopped (None when complete), as summary.json says it."""
        return self.stop.text

    @property
    def warnings(self) -> list[str]:
        return [a.text for a in self.advice]


#: network noise at or above this (in the states' units) is named first when a run fails
LOUD_NOISE = 1.0


def stop_hint(stop: StopReason, advice: list[Advice], law: str, dt: float,
              suggested: float | None = None, api: bool = False,
              noise: float | None = None) -> str:
    """The fix for a run that stopped: for a step too large, the one step the run proposes
    (``suggested``, a divisor of t_final); for an agent outside model.domain, where to
    start; else the divergence hint (the advice's step, or a quarter of dt)."""
    flag = "dt=" if api else "--dt "
    if stop.kind is StopKind.STEP:
        step = suggested if suggested is not None else dt / 4
        return (f"give {flag}{step:.6g} (a divisor of t_final at which the mode sits inside "
                "RK4's stable range where it first left it; the mode grows with the gains, "
                "Gamma and 1/eps)")
    if stop.kind is StopKind.OUTSIDE:
        text = ("the model holds inside model.domain only: start the agents nearer the "
                "leader, keep the leader inside the domain, or use gains and eps that keep "
                "the transient smaller")
        if suggested is not None:
            text += f"; the checks also propose {flag}{suggested:.6g}"
        return text
    text = divergence_hint(advice, law, dt, api)
    if noise is not None and noise >= LOUD_NOISE:
        # a smaller step cannot help when every received value carries that much noise
        text = (f"network.noise = {noise:g} is added to every value an agent hears, far "
                f"beyond the states' scale: lower it (e.g. 1e-3); otherwise {text}")
    return text


def divergence_hint(advice: list[Advice], law: str, dt: float, api: bool = False) -> str:
    """What to try after a failure: the smallest step the advice suggests (as its warning
    showed it) when below dt, else a quarter of dt; more smoothing; and for the dynamic laws
    an invertible B~ and M~."""
    flag = "dt=" if api else "--dt "
    suggested = [a.shown_dt for a in advice if a.cause != "transient" and 0 < a.shown_dt < dt]
    if suggested:
        text = f"try {flag}{min(suggested):.6g} (the stiffness estimate)"
    else:
        text = f"try a smaller {'dt' if api else '--dt'} (e.g. {dt / 4:.6g})"
    text += " or a larger controller.smoothing.floor"
    if law != "kinematic":
        text += (f"; the {law} law also needs B~ and M~ to stay invertible along the path "
                 "(`chainsym check SPEC` shows min |det B~| and |det M~|)")
    return text
