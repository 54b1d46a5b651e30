"""Positional layouts of the per-agent vectors the emitted functions take and return.

No user name reaches C: every input is an array, and this module is the one place that says
what sits where in each of them:

  state    s = [q | x, u (dynamic laws), beta, a_hat (adaptive)]
  consts   c = [model parameters, eps, K, Gamma, a_bar, gamma_a, (offsets:) offset]
  globals  g = [decay, floor, delta, (with limits:) tau_lim | u_lim, (boundary layer:) phi]
  outputs  o = [x, z, eta, (form A:) u_cmd, tau, v, u (kinematic) | tau_cmd (dynamic)]

The entries in parentheses have size 0 unless the spec uses the feature, so a spec without
limits, offsets or boundary layer has the layout (and the emitted code) it always had.
``tau_lim`` / ``u_lim`` hold [lo, hi] of each limited input / velocity in model order.

``Layout.slot(part, name)`` gives the slice of a named entry (e.g. ``L.slot("out", "tau")``);
the emitted functions build their vectors in ``Layout.names(part)`` order and the runtime
reads them back through the same slices; ``Layout.recorded()`` says which entries make the
arrays of trajectory.npz.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

from typing import TYPE_CHECKING

if TYPE_CHECKING:               # the Spec records import SymPy; a cache hit reads layouts only
    from ..model.spec import Spec

PARTS = ("state", "consts", "globals", "out")
_FLAG_DEFAULTS = {"n_tau_lim": 0, "n_u_lim": 0, "phi": False, "offsets": False}


def _entries(form_a: bool, law: str, n: int, nq: int, npar: int, p: int, n_tau_lim: int = 0,
             n_u_lim: int = 0, phi: bool = False, offsets: bool = False
             ) -> dict[str, tuple[tuple[str, int], ...]]:
    """(name, size) of every entry of every part, in order: the one description."""
    dynamic = law != "kinematic"
    out = [("x", n), ("z", n), ("eta", 2)]
    if form_a:
        out += [("u_cmd", 2), ("tau", 2), ("v", 2), ("u", 2 if n_u_lim and not dynamic else 0),
                ("tau_cmd", 2 if n_tau_lim and dynamic else 0)]
    return {
        "state": (("q", nq), ("u", 2 if dynamic else 0), ("beta", n - 2),
                  ("a_hat", p if law == "adaptive" else 0)),
        "consts": (("params", npar), ("eps", n - 2), ("K", 2), ("Gamma", p), ("a_bar", p),
                   ("gamma_a", 1), ("offset", n if offsets else 0)),
        "globals": (("decay", 1), ("floor", 1), ("delta", n),
                    # the same for every law (the leader function reads g too)
                    ("tau_lim", 2 * n_tau_lim), ("u_lim", 2 * n_u_lim), ("phi", 1 if phi else 0)),
        "out": tuple(out),
    }


@dataclass(frozen=True)
class Layout:
    form: str
    law: str
    n: int
    nq: int            # configuration size (form A) or n (form B)
    n_params: int      # model parameters
    p: int             # inertia parameters (form A)
    ns: int            # state size (entries: ``slot("state", name)``)
    nc: int            # constants' size (entries: ``slot("consts", name)``)
    ng: int            # globals
    nout: int          # recorded outputs
    n_tau_lim: int = 0     # inputs with limits (model.input_limits)
    n_u_lim: int = 0       # velocities with limits (model.velocity_limits)
    phi: bool = False      # controller.boundary_layer > 0
    offsets: bool = False  # some agent has a formation offset

    @property
    def is_form_a(self) -> bool:
        """Whether the layout is a form-A robot's (``form`` is the manifest's "A" or "B")."""
        return self.form == "A"

    @property
    def dynamic(self) -> bool:
        return self.law != "kinematic"

    @property
    def nd(self) -> int:
        """Leader state size."""
        return self.nq

    def entries(self, part: str) -> tuple[tuple[str, int], ...]:
        return _entries(self.is_form_a, self.law, self.n, self.nq, self.n_params, self.p,
                        self.n_tau_lim, self.n_u_lim, self.phi, self.offsets)[part]

    def names(self, part: str) -> tuple[str, ...]:
        """The entries of ``part`` with a nonzero size, in order."""
        return tuple(name for name, size in self.entries(part) if size)

    def slot(self, part: str, name: str) -> slice:
        """The slice of entry ``name`` in the vector ``part`` (see the module docstring)."""
        at = 0
        for entry, size in self.entries(part):
            if entry == name:
                return slice(at, at + size)
            at += size
        raise KeyError(f"no entry '{name}' in the {part} of the {self.law} layout")

    def recorded(self) -> tuple[tuple[str, str, str], ...]:
        """The per-agent arrays of trajectory.npz and where each sample is read from:
        (array, part, entry), part being "out" (the recorded outputs), "state" or "consts"
        (the robust law records its constant a_bar as a_hat)."""
        rec = [("x", "out", "x"), ("z", "out", "z"), ("eta", "out", "eta"),
               ("beta", "state", "beta")]
        if self.is_form_a:
            rec.append(("q", "state", "q"))
            if not self.dynamic and self.n_u_lim:       # saturated: received and asked
                rec += [("u", "out", "u"), ("u_cmd", "out", "u_cmd")]
        if self.dynamic and self.n_tau_lim:
            rec.append(("tau_cmd", "out", "tau_cmd"))
        if self.dynamic:
            rec += [("u", "state", "u"), ("tau", "out", "tau"),
                    ("a_hat", "state", "a_hat") if self.law == "adaptive"
                    else ("a_hat", "consts", "a_bar")]
        return tuple(rec)

    def as_dict(self) -> dict:
        """The fields; the feature flags only when set (a spec without limits, offsets or
        boundary layer keeps the manifest it always had)."""
        d = asdict(self)
        for key, default in _FLAG_DEFAULTS.items():
            if d[key] == default:
                del d[key]
        return d


def make_layout(spec: Spec, law: str) -> Layout:
    model = spec.model
    n, nq, npar = spec.n, model.nq, len(model.parameters)
    if spec.is_form_a:
        p = len(model.inertia_parameters)
        n_tau_lim = len(model.input_limits or ())
        n_u_lim = len(model.velocity_limits or ())
    else:
        p = n_tau_lim = n_u_lim = 0
    flags = (n_tau_lim, n_u_lim, spec.controller.boundary_layer > 0, spec.has_offsets)
    parts = _entries(spec.is_form_a, law, n, nq, npar, p, *flags)

    ns, nc, ng, nout = (sum(size for _, size in parts[k])
                        for k in ("state", "consts", "globals", "out"))
    return Layout(spec.form, law, n, nq, npar, p, ns, nc, ng, nout, *flags)
