"""One derivation of everything the laws need, and the checks that go with it.

``derive(spec)`` returns a frozen ``Derivation``; ``Derivation.quantities()`` maps the names
of ``chainsym show`` to SymPy objects written in chained coordinates where the spec allows.
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass, field

import sympy as sp

from ..errors import SpecError
from ..model.spec import Spec
from ..model.symbols import beta_rate_symbols, chained_symbols, input_symbols, sym
from . import group
from .quantities import DYNAMIC_QUANTITIES, QUANTITIES
from .chained import ChainedTransform, derive_chained, uncertainty_bounds
from .dynamics import ChainedDynamics, derive_dynamics, velocity_to_chained
from .numeric import REL_TOL, max_abs_at_random, numpy_function, simplify_matrix
from .transversality import TransversalityResult, check_transversality
from .transverse import M_z, M_z_inverse, Transverse, derive_transverse, z_map


@dataclass(frozen=True)
class Check:
    name: str
    passed: bool
    figure: str
    detail: str = ""
    fix: str = ""           # what to change when it fails (the field and how)


#: the fix of a transverse function that is not transverse (check and spec error alike)
TRANSVERSE_FIX = ("controller.eps: for n = 4 take eps2 > 4 eps1 / 3; in general spread eps_k "
                  "further apart")


@dataclass(frozen=True)
class Derivation:
    spec: Spec
    n: int
    x: tuple[sp.Symbol, ...]
    transverse: Transverse
    z: sp.ImmutableMatrix                  # z(x, beta) = x . f^{-1}
    M_z: sp.ImmutableMatrix                # in z and beta
    chi: sp.ImmutableMatrix                # M_z G, in x and beta
    phi: sp.ImmutableMatrix                # form A: in q, d; form B: in x, t
    gamma_raw: sp.ImmutableMatrix          # bound on |phi| (form A in q, form B in x, t)
    chained: ChainedTransform | None = None
    dynamics: ChainedDynamics | None = None
    transversality: tuple[TransversalityResult, ...] = ()
    checks: tuple[Check, ...] = ()
    seconds: float = 0.0
    errata: tuple[str, ...] = field(default_factory=tuple)

    @property
    def passed(self) -> bool:
        return all(c.passed for c in self.checks)

    def quantities(self, robot_coordinates: bool = False) -> dict[str, object]:
        """Every quantity of ``chainsym show``, keyed by its name (form B has no dynamics).

        By default the form-A quantities (input map, T, phi and the dynamics) are written
        in chained coordinates x (and x') where the transform can be inverted;
        ``robot_coordinates=True`` keeps them as derived and emitted: in the robot's
        configuration q, its velocities u, the measured rates q' (``d<q>``) and the
        disturbances (the LaTeX report's form, which stays short)."""
        n, x = self.n, self.x
        y = chained_symbols(n, "y")
        tr = self.transverse
        q: dict[str, object] = {}
        ct, dyn = self.chained, self.dynamics
        in_x = ct.to_chained if ct is not None and not robot_coordinates else (lambda e: e)
        if ct is not None:
            q["chained_state"] = ct.state_map
            q["input_map"] = in_x(ct.S)
            q["T"] = in_x(ct.T)
            q["phi"] = in_x(self.phi)
        else:
            q["phi"] = self.phi
        q["group_product"] = sp.ImmutableMatrix(group.product(x, y))
        q["group_inverse"] = sp.ImmutableMatrix(group.inverse(x))
        q["dl"] = sp.ImmutableMatrix(group.dl(x, y))
        q["dr"] = sp.ImmutableMatrix(group.dr(y))
        q["f"] = tr.f
        q["df_dbeta"] = tr.df_dbeta
        q["G"] = tr.G
        if tr.G_inv is not None:
            q["G_inv"] = tr.G_inv
        q["M_z"] = simplify_matrix(self.M_z.subs(dict(zip(chained_symbols(n, "z"), self.z))))
        q["chi"] = self.chi
        if dyn is not None and ct is not None:
            sub = {} if robot_coordinates else velocity_to_chained(ct, dyn)
            for name in (k for k in DYNAMIC_QUANTITIES if k != "inertia_parameters"):
                expr = getattr(dyn, name)
                q[name] = simplify_matrix(expr.subs(sub)) if sub else expr
            q["inertia_parameters"] = sp.ImmutableMatrix(list(dyn.a))
        assert set(q) <= set(QUANTITIES), set(q) - set(QUANTITIES)
        return q

    @functools.cached_property
    def M_z_inv(self) -> sp.ImmutableMatrix:
        """M_z^{-1} in z and beta, closed form (docs/math.md, section 4)."""
        return sp.ImmutableMatrix(M_z_inverse(chained_symbols(self.n, "z"), self.transverse.f))

    def gamma_map(self, f1) -> dict[tuple[int, int], object]:
        """The nonzero entries {(i, j): E_ij} of E = blockdiag(1, e^{-f1 N}), which takes the
        bound on |phi| to the bound on |phi~| in Delta: gamma = |E| gamma_raw (docs/math.md,
        section 4). ``f1`` is the transverse function's first component in whatever algebra
        the caller computes in (a SymPy expression or a CasADi one): the entries are built
        from it by the same operations either way."""
        E: dict[tuple[int, int], object] = {(0, 0): 1}
        for i in range(self.n - 1):
            for j in range(i + 1):
                E[i + 1, j + 1] = (-f1) ** (i - j) / math.factorial(i - j) if i > j else 1
        return E


ERRATA_ALL = (
    "eq. (13) prints '- Delta'; the proof (16) and eq. (44) need '+ Delta' (used here).",
    "delta_k must bound |d x_dk/dt|; the report writes |x_dk|.",
    "eq. (44) drops the pinning term b_j (z_j - x_d); it is kept here.",
    "Property 1 is that dM~/dt - 2 C~ is skew-symmetric; the report writes M~ - 2 C~.",
)
ERRATA_UNICYCLE = (
    "B~ = (1/R)[[x3 - L, x3 + L], [1, 1]]; the report prints [[x3 + L, x3 - L], [1, 1]].",
    "v2d = v_d - x3d v1d; the report prints v1d - x3d v1d.",
)


def derive(spec: Spec, transversality: bool = True) -> Derivation:
    """Derive everything for ``spec``. A model too large for SymPy (one that exhausts
    Python's recursion depth or memory past the size budgets) is a ``SpecError``."""
    try:
        return _derive(spec, transversality)
    except (RecursionError, MemoryError) as exc:
        what = "recursion depth" if isinstance(exc, RecursionError) else "memory"
        raise SpecError("model", f"the model is too large to derive with (SymPy ran out of "
                        f"{what})", "write the kinematics, chained maps and dynamics with "
                        "fewer and smaller terms") from None


def _derive(spec: Spec, transversality: bool) -> Derivation:
    t0 = time.perf_counter()
    n = spec.n
    x = chained_symbols(n)
    tr = derive_transverse(n)
    z = sp.ImmutableMatrix(z_map(x, tr.f))
    zs = chained_symbols(n, "z")
    Mz = sp.ImmutableMatrix(M_z(zs, tr.f))
    chi = simplify_matrix(Mz.subs(dict(zip(zs, z))) * tr.G)
    checks: list[Check] = []
    ct = dyn = None
    errata = list(ERRATA_ALL)
    if spec.is_form_a:
        ct, dyn, phi, gamma_raw = _robot(spec, checks, errata)
    else:
        phi, gamma_raw = _chained_system(spec.model, n)
    checks.append(_z_identity_check(n, tr, z, chi))
    results = _transversality(spec, tr, checks) if transversality else []
    return Derivation(spec, n, x, tr, z, Mz, chi, sp.ImmutableMatrix(phi), gamma_raw, ct, dyn,
                      tuple(results), tuple(checks), time.perf_counter() - t0, tuple(errata))


def _robot(spec: Spec, checks: list[Check], errata: list[str]):
    """Form A: (the chained transform, the dynamics or None, phi, gamma_raw), the rows of
    the transform's checks added to ``checks`` (the dynamics' by ``_dynamics``)."""
    model = spec.model
    ct = derive_chained(model)
    if ct.found is not None:
        checks += search_checks(ct.found)
    elif ct.origin != "given":
        checks.append(Check("chained input v = (x1', x2')", True, "derived",
                            "model.chained.input left out: v1 = x1', v2 = x2' along the "
                            "kinematics with the disturbances at zero"))
    checks.append(Check("chained form", True, f"residual {ct.residual_figure}",
                        "x' - g1 v1 - g2 v2 does not depend on v"))
    checks.append(Check("inverse transform", True,
                        "found" if ct.inverse_map is not None
                        else "not found: chained quantities stay in q",
                        "q = c^-1(x), to write chained quantities in x"))
    gamma_raw = uncertainty_bounds(model, ct) if spec.controller.gamma is None \
        else sp.ImmutableMatrix.zeros(spec.n, 1)
    if not model.dynamics_given:
        checks.append(Check("dynamics", True, "none given: the kinematic law only",
                            "model.dynamics left out; the adaptive and robust laws "
                            "refuse"))
        return ct, None, ct.phi, gamma_raw
    return ct, _dynamics(spec, ct, checks, errata), ct.phi, gamma_raw


def _dynamics(spec: Spec, ct: ChainedTransform, checks: list[Check],
              errata: list[str]) -> ChainedDynamics:
    """The dynamics in chained velocities, with the rows of Properties 1 and 2, the
    disturbance bound and the invertibility of B~ and M~ added to ``checks``."""
    dyn = derive_dynamics(spec.model, ct)
    checks.append(Check("Property 1 (dM~/dt - 2C~ skew)",
                        dyn.property1_residual <= REL_TOL,
                        f"N + N^T: {dyn.property1_figure}",
                        fix="model.dynamics.coriolis_matrix: take C from the "
                            "Christoffel symbols of M(q) (docs/math.md)"))
    checks.append(Check("Property 2 (linear in a)", dyn.property2_residual <= REL_TOL,
                        f"M~xi' + C~xi + G~ - Y a: {dyn.property2_figure}",
                        fix="model.inertia_parameters: list parameters that M, C "
                            "and G depend on linearly"))
    if dyn.disturbance_sup is not None:
        checks.append(_disturbance_check(spec, dyn))
    checks.append(_invertibility(spec, ct, dyn))
    if _is_unicycle_like(dyn):
        errata += ERRATA_UNICYCLE
    return dyn


def _chained_system(model, n: int) -> tuple[sp.ImmutableMatrix, sp.ImmutableMatrix]:
    """Form B: (phi, gamma_raw) from model.uncertainty (zero where none is given)."""
    phi_l = [sp.S(0)] * n
    bounds = [sp.S(0)] * n
    for unc in model.uncertainty:
        phi_l[unc.index] = unc.expr
        bounds[unc.index] = unc.bound
    return sp.ImmutableMatrix(phi_l), sp.ImmutableMatrix(bounds)


def _transversality(spec: Spec, tr: Transverse,
                    checks: list[Check]) -> list[TransversalityResult]:
    """The transversality of f for every distinct eps of the team, a row of ``checks`` each."""
    results: list[TransversalityResult] = []
    for eps in spec.agents.distinct("eps"):
        r = check_transversality(tr, eps)
        results.append(r)
        checks.append(Check(f"transversality eps={list(eps)}", bool(r.transverse),
                            f"min |det G| = {r.min_abs_det:.3e}",
                            f"{r.grid_points} grid points + local refinement"
                            + ("; det G changes sign" if r.sign_change else ""),
                            TRANSVERSE_FIX))
    return results


def search_checks(found) -> list[Check]:
    """The rows of ``chainsym check`` for a transform found by the search."""
    from .chained_search import N_SCORE, _domain_text
    n = len(found.state)
    rows = [Check("chained transform search", True,
                  f"found in {found.seconds:.2f} s, generator {found.generator}, "
                  f"{found.tried} candidate h1 tried"),
            Check("D0 rank (growth vector)", found.growth[-1] == n,
                  f"rank {found.growth[-1]} of n = {n}, growth vector {found.growth}"),
            Check("D1 involutive", not found.d1_figure.startswith("D1 ="), found.d1_figure),
            Check("D2 involutive", not found.d2_figure.startswith("D2 ="), found.d2_figure),
            Check("first integrals h1, h2", True, f"h1 = {found.h1}, h2 = {found.h2}")]
    detail = ""
    if found.proposed_domain:
        detail = (f"warning: the chained transform found is singular where "
                  f"{found.singular.split(' at ', 1)[-1]}; give model.domain, e.g. "
                  f"domain: {_domain_text(found.proposed_domain)}")
    rows.append(Check("transform regular over the domain", True, found.regular_figure,
                      detail))
    del N_SCORE
    return rows


def require_transverse(d: Derivation) -> None:
    """A non-transverse f is an input error (raised by ``load_and_derive``)."""
    for r in d.transversality:
        if not r.transverse:
            import numpy as np
            team = d.spec.agents
            agents = [team.names[int(j)] for j in
                      np.flatnonzero(team.rows_equal("eps", r.eps))[:5]]
            path = "controller.eps"
            hint = TRANSVERSE_FIX.split(": ", 1)[1]
            raise SpecError(path, f"the transverse function is not transverse for eps = "
                            f"{list(r.eps)} (agents {', '.join(agents[:5])}): min |det G| = "
                            f"{r.min_abs_det:.3g} at beta = {[round(b, 4) for b in r.argmin]}"
                            + (", det G changes sign" if r.sign_change else ""), hint)


def domain_box(model, box: float):
    """(lo, hi) arrays over the configuration (form A) or x (form B): model.domain where
    it bounds a variable (an unbounded side cut at +-box), else [-box, box]."""
    import numpy as np
    lo, hi = np.full(model.nq, -box), np.full(model.nq, box)
    for k, a, b, _ in model.domain_indices:
        lo[k], hi[k] = max(a, -box) if b > -box else a, min(b, box) if a < box else b
    return lo, hi


def _is_unicycle_like(dyn: ChainedDynamics) -> bool:
    return dyn.B.shape == (2, 2) and dyn.B[0, 0] == dyn.B[0, 1] and dyn.B[1, 0] == -dyn.B[1, 1]


def _invertibility(spec: Spec, ct: ChainedTransform, dyn: ChainedDynamics) -> Check:
    """min |det B~| and |det M~| over random states, for every distinct agent parameter set.

    A determinant that changes sign between the sampled states vanishes (or has a pole)
    somewhere in between: the laws would divide by zero there, so the check fails."""
    import numpy as np
    worst_b, worst_m = float("inf"), float("inf")
    flips: list[str] = []
    where: list[str] = []
    names = [sym(p) for p in spec.model.parameter_names]
    fB = numpy_function(list(ct.q) + names, dyn.det_B_tilde)
    fM = numpy_function(list(ct.q) + names, dyn.det_M_tilde)
    rng = np.random.default_rng(0)
    lo, hi = domain_box(spec.model, 2.0)
    Q = rng.uniform(lo[:, None], hi[:, None], (len(ct.q), 256))
    for params in spec.agents.distinct("parameters"):
        args = [np.float64(v) for v in params]
        for label, fn in (("B~", fB), ("M~", fM)):
            try:
                with np.errstate(all="ignore"):
                    det = np.asarray(fn(*Q, *args) * np.ones(256), dtype=float)
            except (ZeroDivisionError, OverflowError, ValueError, RecursionError):
                det = np.full(256, np.nan)
            worst = float(np.min(np.abs(det))) if np.all(np.isfinite(det)) else float("nan")
            if label == "B~":
                worst_b = worst if np.isnan(worst) else min(worst_b, worst)
            else:
                worst_m = worst if np.isnan(worst) else min(worst_m, worst)
            if np.any(det > 0) and np.any(det < 0) and label not in flips:
                flips.append(label)
                i = int(np.flatnonzero(np.sign(det) != np.sign(det[0]))[0])
                pts = [", ".join(f"{qn} = {Q[a, k]:.3g}" for a, qn in enumerate(ct.q))
                       for k in (0, i)]
                where.append(f"det {label} changes sign between {pts[0]} and {pts[1]}")
    ok = worst_b > 1e-12 and worst_m > 1e-12 and np.isfinite(worst_b) and np.isfinite(worst_m) \
        and not flips
    detail = f"det B~ = {dyn.det_B_tilde}" + (f"; {where[0]}" if where else "")
    figure = f"min |det B~| = {worst_b:.3g}, min |det M~| = {worst_m:.3g}"
    if flips:
        figure += "; det " + " and det ".join(flips) + (" changes" if len(flips) == 1 else
                                                          " change") + \
            " sign over the sampled states (singular in between)"
    return Check("B~, M~ invertible", bool(ok), figure, detail,
                 "model.dynamics.input_matrix / mass_matrix: make B and M regular over the "
                 "states the robots visit, or narrow model.domain to where they are")


def _disturbance_check(spec: Spec, dyn: ChainedDynamics) -> Check:
    """sup |d~| of model.dynamics.disturbance_force beside rho (a warning, never a failure:
    the laws are designed with rho; a smaller rho voids the robustness guarantee)."""
    import numpy as np
    rho_expr = spec.model.disturbance_bound
    sup = dyn.disturbance_sup
    fixed = {sym(p): v for p, v in spec.model.parameters}
    rho = None
    try:
        rho = float(rho_expr.subs(fixed)) if not (rho_expr.free_symbols - set(fixed)) else None
    except (TypeError, ValueError):
        rho = None
    figure = f"sup |d~| = {sup:.3g} over the domain"
    if rho is not None:
        figure += f", rho = {rho:.3g}"
    detail = ""
    if rho is not None and np.isfinite(sup) and rho < sup:
        detail = (f"warning: rho = {rho:.3g} is smaller than sup |d~| = {sup:.3g}; the "
                  "dynamic laws assume |d~| <= rho")
    return Check("disturbance force vs rho", True, figure, detail)


def _z_identity_check(n: int, tr: Transverse, z, chi) -> Check:
    """z' = chi [v1, v2, -beta'] along the unperturbed chained system (docs/math.md, section 4)."""
    x = chained_symbols(n)
    v = input_symbols()
    db = list(beta_rate_symbols(n))
    xdot = group.g1(list(x)) * v[0] + group.g2(n) * v[1]
    zdot = sp.Matrix(z).jacobian(x) * xdot + sp.Matrix(z).jacobian(tr.beta) * sp.Matrix(db)
    rhs = sp.Matrix(chi) * sp.Matrix([v[0], v[1]] + [-b for b in db])
    eps_vals = {e: 0.3 * (k + 1) for k, e in enumerate(tr.eps)}
    res = max_abs_at_random(zdot - rhs, list(x) + list(v) + db + list(tr.beta), eps_vals)
    return Check("z' = chi [v, -beta']", res < 1e-9, f"residual {res:.1e}",
                 fix="none in the spec: chainsym's transverse derivation is wrong here; "
                     "report it with the spec")
