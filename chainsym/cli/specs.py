"""``chainsym examples`` and ``chainsym schema``: the specs that ship with chainsym, and the
JSON Schema of the spec format for editors."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from ..errors import OutputError, SpecError
from .common import atomic_write


def _summary(path: Path) -> str:
    """The first sentence of a bundled spec's description (read with the spec loader's YAML
    reader; nothing is derived)."""
    from ..specfile.yamlsafe import read_yaml_file
    try:
        doc = read_yaml_file(str(path)).data
    except SpecError:
        return "(unreadable)"
    text = " ".join(str(doc.get("description") or "").split()) if isinstance(doc, dict) else ""
    first = text.split(". ")[0].rstrip(".")
    return first if len(first) <= 90 else first[:87].rstrip() + "..."


def _write_new(out: Path, text: str, what: str) -> Path:
    """Write ``text`` to a new file ``out`` (a folder: ``out/<what>``); an existing file is
    never replaced."""
    target = out / what if out.is_dir() else out
    if target.exists() or target.is_symlink():
        raise OutputError(f"{target} exists; chainsym does not replace it",
                          "give --out a new file name, or remove the file first")
    atomic_write(target, text)
    return target


def cmd_examples(args) -> int:
    from ..specfile.bundled import bundled, bundled_dir, bundled_path
    if args.name is None:
        if args.out is not None:
            raise SpecError("NAME", "--out needs the name of a bundled spec",
                            "e.g. chainsym examples paper-unicycle --out my-robot.yaml")
        specs = bundled()
        if not specs:
            raise SpecError("SPEC", "this installation ships no bundled specs",
                            "reinstall chainsym from its wheel or checkout")
        width = max(len(n) for n in specs)
        for name, path in specs.items():
            print(f"{name:<{width}}  {_summary(path)}")
        example = "paper-unicycle" if "paper-unicycle" in specs else next(iter(specs))
        print(f"({len(specs)} specs in {bundled_dir()}; use one by name, e.g. chainsym check "
              f"{example}, or copy it: chainsym examples NAME --out FILE)")
        return 0
    path = bundled_path(args.name)
    text = path.read_text(encoding="utf-8")
    if args.out is None:
        sys.stdout.write(text)
        return 0
    target = _write_new(Path(args.out), text, path.name)
    print(f"wrote {target} (bundled spec {path.stem}); edit it and run chainsym check {target}")
    return 0


def cmd_schema(args) -> int:
    from ..specfile.json_schema import FILE_NAME, spec_schema
    text = json.dumps(spec_schema(), indent=2) + "\n"
    if args.out is None:
        sys.stdout.write(text)
        return 0
    target = Path(args.out)
    atomic_write(target / FILE_NAME if target.is_dir() else target, text)
    print(f"wrote {target / FILE_NAME if target.is_dir() else target}; start a spec with "
          f"'# yaml-language-server: $schema={FILE_NAME}' to use it in an editor")
    return 0
