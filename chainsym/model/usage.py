"""Which settings each law uses: a field the law being run does not read is named.

A sweep over ``controller.K`` under the kinematic law gives identical rows, and
``with_values`` of such a field changes nothing; ``unused_by`` says so, with the laws that
do use the field. Paths are the dotted paths of docs/spec.md (``controller.K``,
``team.agents.r2.a_hat0``, ``team.defaults.a_bar``).
"""

from __future__ import annotations

from typing import Iterable

from .vocabulary import LAWS_BY_FORM

#: per law, the fields it never reads (a path whose last named segment is one of these,
#: under the given top-level part)
_UNUSED: dict[str, dict[str, frozenset[str]]] = {
    "kinematic": {"controller": frozenset({"K", "Gamma", "a_hat0", "a_bar", "gamma_a",
                                           "boundary_layer"}),
                  "team": frozenset({"a_hat0", "a_bar"}),
                  "model": frozenset({"dynamics", "input_limits", "inertia_parameters"})},
    # the adaptive law reads a_bar as the default of a_hat0
    "adaptive": {"controller": frozenset({"gamma_a"}),
                 "team": frozenset(),
                 "model": frozenset({"velocity_limits"})},
    "robust": {"controller": frozenset({"Gamma", "a_hat0"}),
               "team": frozenset({"a_hat0"}),
               "model": frozenset({"velocity_limits"})},
}
_ALL = ("kinematic", "adaptive", "robust")


def _field(path: str) -> tuple[str, str | None]:
    """(top-level part, the field a path names: its first segment after the part that is
    not an index or an agent's name, for the fields listed in _UNUSED)."""
    parts = path.split(".")
    top = parts[0]
    names = set().union(*(u.get(top, frozenset()) for u in _UNUSED.values()))
    for p in parts[1:]:
        if p in names:
            return top, p
    return top, None


def users(path: str, laws: Iterable[str] = _ALL) -> list[str]:
    """The laws (of ``laws``) that read the field at ``path``."""
    top, name = _field(path)
    return [law for law in laws if name is None or name not in _UNUSED[law].get(top, ())]


def unused_by(paths: Iterable[str], law: str, form: str = "A") -> list[tuple[str, str]]:
    """(path, why) of every path the law ``law`` does not read; why names the laws that do
    (form B has the kinematic law only)."""
    laws = LAWS_BY_FORM[form]
    out = []
    for path in paths:
        top, name = _field(path)
        if name is None or name not in _UNUSED.get(law, {}).get(top, ()):
            continue
        others = [x for x in users(path, laws) if x != law]
        why = (f"used by the {' and '.join(others)} law{'s' if len(others) > 1 else ''}"
               if others else "used by no law of this spec's form")
        out.append((path, why))
    return out


def unused_message(items: list[tuple[str, str]], law: str) -> str:
    return "; ".join(f"{p} is not used by the {law} law ({why})" for p, why in items)


def warn_unused(paths, law: str, form: str, who: str, stacklevel: int = 3) -> None:
    """A ChainsymWarning naming the paths the law ``law`` does not read (see unused_by)."""
    import warnings

    from ..errors import ChainsymWarning
    items = unused_by(paths, law, form)
    if items:
        warnings.warn(f"{who}: {unused_message(items, law)}; changing it changes nothing "
                      "in a run of that law", ChainsymWarning, stacklevel=stacklevel)
