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


def law_problem(form: str, law: object) -> tuple[str, str] | None:
    """(message, fix) when ``law`` is not a law, or not one the form allows; else None."""
    if law not in LAWS:
        close = difflib.get_close_matches(str(law), LAWS, n=1)
        fix = f"did you mean '{close[0]}'?" if close else f"choose one of {', '.join(LAWS)}"
        return f"'{law}' is not one of {', '.join(LAWS)}", fix
    if law not in LAWS_BY_FORM[form]:
        return (f"the {law} law needs a form A model (a physical robot with dynamics)",
                "use the kinematic law for a system already in chained form")
    return None


def require_law(form: str, law: object, path: str = "controller.law") -> str:
    """``law`` when the form allows it, else a SpecError naming ``path``."""
    problem = law_problem(form, law)
    if problem is not None:
        raise SpecError(path, *problem)
    return str(law)
