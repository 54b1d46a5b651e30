"""The words every stage shares: the laws, the model forms, and which laws a form allows.

This module is their one home: the schema, the code generator, the cache, the runtime and
the command line all read the law list and the form rule from here.
"""

from __future__ import annotations

import difflib

from ..errors import SpecError

#: the three control laws, in the order artifacts hold them: Theorem 1 (kinematic),
#: Theorem 2 (adaptive), Theorem 3 (robust)
LAWS = ("kinematic", "adaptive", "robust")
#: laws that need the robot's dynamics (torques as inputs)
DYNAMIC_LAWS = ("adaptive", "robust")
#: short tags used in the names of emitted functions and kernel files
LAW_TAGS = {"kinematic": "kin", "adaptive": "ada", "robust": "rob"}

#: form A: a physical robot with its transform to chained form; form B: a system already in
#: chained form, which has no dynamics and so allows the kinematic law only
FORMS = ("A", "B")
LAWS_BY_FORM = {"A": LAWS, "B": ("kinematic",)}


def law_problem(form: str, law: object, dynamics: bool = True) -> tuple[str, str] | None:
    """(message, fix) when ``law`` is not a law, or not one the form allows (a form-A model
    without ``model.dynamics`` allows the kinematic law only); else None."""
    if law not in LAWS:
        close = difflib.get_close_matches(str(law), LAWS, n=1)
        fix = f"did you mean '{close[0]}'?" if close else f"choose one of {', '.join(LAWS)}"
        return f"'{law}' is not one of {', '.join(LAWS)}", fix
    if law not in LAWS_BY_FORM[form]:
        return (f"the {law} law needs a form A model (a physical robot with dynamics)",
                "use the kinematic law for a system already in chained form")
    if law in DYNAMIC_LAWS and not dynamics:
        return (f"the {law} law needs the robot's dynamics, and this spec gives no "
                "model.dynamics", "use the kinematic law, or give model.dynamics "
                "(mass_matrix, input_matrix, ...) and model.inertia_parameters")
    return None


def has_dynamics(model) -> bool:
    """Whether the model gives dynamics (form B never does; form A unless left out)."""
    return getattr(model, "dynamics_given", True)


def require_law(form: str, law: object, path: str = "controller.law",
                dynamics: bool = True) -> str:
    """``law`` when the form (and the model's dynamics) allow it, else a SpecError naming
    ``path``."""
    problem = law_problem(form, law, dynamics)
    if problem is not None:
        raise SpecError(path, *problem)
    return str(law)
