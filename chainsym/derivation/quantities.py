"""The derived quantities by name: the one list that ``Derivation.quantities()``,
``chainsym show``, the LaTeX report and the README use.

Each has a one-line meaning, its LaTeX left-hand side, and which specs have it.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Quantity:
    name: str
    meaning: str
    latex: str            # left-hand side, math mode
    needs: str = ""       # "" (every spec), "form A", "dynamics" or "n = 3"


QUANTITY_LIST: tuple[Quantity, ...] = (
    Quantity("chained_state", "chained state x(q) (form A)", "x(q)", "form A"),
    Quantity("input_map", "chained input map S, v = S u (form A)", "S", "form A"),
    Quantity("T", "inverse input map T = S^-1, u = T v (form A)", "T", "form A"),
    Quantity("phi", "uncertainty phi in the chained equations", r"\phi"),
    Quantity("group_product", "Lie group product x . y", r"x \cdot y"),
    Quantity("group_inverse", "Lie group inverse x^-1", "x^{-1}"),
    Quantity("dl", "left differential dl_x(y) = d(x . y)/dy", r"\mathrm{dl}_x(y)"),
    Quantity("dr", "right differential dr_y(x) = d(x . y)/dx", r"\mathrm{dr}_y(x)"),
    Quantity("f", "transverse function f(beta)", r"f(\beta)"),
    Quantity("df_dbeta", "Jacobian df/dbeta", r"\partial f / \partial \beta"),
    Quantity("G", "G(beta) = [g1(f), g2(f), df/dbeta]", r"G(\beta)"),
    Quantity("G_inv", "closed-form inverse of G(beta) (n = 3 only)", r"G(\beta)^{-1}", "n = 3"),
    Quantity("M_z", "M_z, with z' = M_z G [v1, v2, -beta']^T + phi~", "M_z"),
    Quantity("chi", "chi = M_z G", r"\chi"),
    Quantity("M_tilde", "inertia matrix in chained velocities, T^T M T", r"\tilde{M}",
             "dynamics"),
    Quantity("C_tilde", "Coriolis matrix in chained velocities, T^T (M T' + C T)",
             r"\tilde{C}", "dynamics"),
    Quantity("G_tilde", "gravity vector in chained velocities, T^T G", r"\tilde{G}",
             "dynamics"),
    Quantity("B_tilde", "input matrix in chained velocities, T^T B", r"\tilde{B}", "dynamics"),
    Quantity("Y", "regressor Y of Property 2 (linear in the inertia parameters)", "Y",
             "dynamics"),
    Quantity("inertia_parameters", "inertia parameters a of Property 2", "a", "dynamics"),
)

QUANTITIES: dict[str, Quantity] = {q.name: q for q in QUANTITY_LIST}
DYNAMIC_QUANTITIES = tuple(q.name for q in QUANTITY_LIST if q.needs == "dynamics")
FORM_A_QUANTITIES = tuple(q.name for q in QUANTITY_LIST if q.needs == "form A")
