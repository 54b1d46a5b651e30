"""The specs that ship with chainsym, reachable by name.

An installed chainsym carries its example specs as package data (``chainsym/examples/``,
copied from the checkout's ``specs/`` when the wheel is built); run from a checkout, the
checkout's ``specs/`` folder is used. Wherever a spec path is taken (every command,
``chainsym.load_spec``), a bundled spec may be given by name: ``paper-unicycle`` or
``paper-unicycle.yaml``. A path that exists always wins over a name.
"""

from __future__ import annotations

import os
from pathlib import Path

from ..errors import SpecError

_PACKAGE = Path(__file__).resolve().parent.parent          # .../chainsym


def bundled_dir() -> Path | None:
    """The folder of the bundled specs: the package's ``examples/`` when installed, the
    checkout's ``specs/`` otherwise; None when neither holds a spec."""
    for folder in (_PACKAGE / "examples", _PACKAGE.parent / "specs"):
        if folder.is_dir() and any(folder.glob("*.yaml")):
            return folder
    return None


def bundled() -> dict[str, Path]:
    """Name -> path of every bundled spec, sorted by name."""
    folder = bundled_dir()
    if folder is None:
        return {}
    return {p.stem: p for p in sorted(folder.glob("*.yaml"), key=lambda p: p.stem)
            if p.is_file()}


def examples() -> list[Path]:
    """The paths of the specs bundled with chainsym, sorted by name.

    Returns
    -------
    list of pathlib.Path
        One ``.yaml`` file per bundled spec (``paper-unicycle.yaml``, ``chained4.yaml``,
        ...); pass one, or its name, to :func:`chainsym.load_spec`.

    Examples
    --------
    >>> import chainsym
    >>> [p.stem for p in chainsym.examples()][:2]
    ['car-like', 'chained4']
    >>> spec = chainsym.load_spec("paper-unicycle")      # the same spec, by name
    """
    return list(bundled().values())


def bundled_path(name: str) -> Path:
    """The path of the bundled spec ``name`` (with or without ``.yaml``), or SpecError
    listing the names."""
    specs = bundled()
    stem = name[:-5] if name.endswith(".yaml") else name
    if stem in specs:
        return specs[stem]
    import difflib
    names = ", ".join(specs) or "none (this installation ships no specs)"
    close = difflib.get_close_matches(stem, list(specs), n=1)
    guess = f"did you mean {close[0]}? Or " if close else ""
    raise SpecError("SPEC", f"no such file: {name}, and no bundled spec of that name",
                    f"{guess}give the path of a chainsym YAML spec, or one of the bundled "
                    f"specs: {names} (chainsym examples lists them)")


def resolve(source: str | os.PathLike[str]) -> str:
    """The file to load for ``source``: itself when it exists, else the bundled spec of
    that name (a plain name without a folder), else SpecError naming the bundled specs."""
    text = os.fspath(source)
    if os.path.exists(text):
        return text
    if text and os.sep not in text and (os.altsep is None or os.altsep not in text):
        return str(bundled_path(text))
    raise SpecError("SPEC", f"no such file: {text}",
                    "give the path of a chainsym YAML spec, or the name of a bundled spec "
                    f"({', '.join(bundled()) or 'none shipped'}; chainsym examples lists them)")
