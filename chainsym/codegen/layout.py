"""Positional layouts of the per-agent vectors the emitted functions take.

No user name reaches C: every input is an array and these offsets say what sits where.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

from ..model.spec import FormA, Spec

LAWS_A = ("kinematic", "adaptive", "robust")
LAWS_B = ("kinematic",)


@dataclass(frozen=True)
class Layout:
    form: str
    law: str
    n: int
    nq: int            # configuration size (form A) or n (form B)
    n_params: int      # model parameters
    p: int             # inertia parameters (form A)
    # agent state s = [q | x, u (dynamic), beta, a_hat (adaptive)]
    off_u: int
    off_beta: int
    off_ahat: int
    ns: int
    # agent constants c = [model params, eps, K, Gamma, a_bar, gamma_a]
    off_eps: int
    off_K: int
    off_Gamma: int
    off_abar: int
    off_gamma_a: int
    nc: int
    # globals g = [decay, floor, delta (n)]
    ng: int
    # outputs o = [x, z, eta, (u_cmd, tau, v for form A)]
    nout: int

    @property
    def dynamic(self) -> bool:
        return self.law != "kinematic"

    @property
    def nd(self) -> int:
        """Leader state size."""
        return self.nq

    def as_dict(self) -> dict:
        return asdict(self)


def make_layout(spec: Spec, law: str) -> Layout:
    model = spec.model
    n = spec.n
    if isinstance(model, FormA):
        nq, npar, p = len(model.configuration), len(model.parameters), len(model.inertia_parameters)
        form = "A"
    else:
        nq, npar, p = n, len(model.parameters), 0
        form = "B"
    dynamic = law != "kinematic"
    off_u = nq
    off_beta = nq + (2 if dynamic else 0)
    off_ahat = off_beta + n - 2
    ns = off_ahat + (p if law == "adaptive" else 0)
    off_eps = npar
    off_K = off_eps + n - 2
    off_Gamma = off_K + 2
    off_abar = off_Gamma + p
    off_gamma_a = off_abar + p
    nc = off_gamma_a + 1
    nout = 2 * n + (8 if form == "A" else 2)
    return Layout(form, law, n, nq, npar, p, off_u, off_beta, off_ahat, ns, off_eps, off_K,
                  off_Gamma, off_abar, off_gamma_a, nc, 2 + n, nout)
