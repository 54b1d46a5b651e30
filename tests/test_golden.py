"""Golden interface of the emitted code: function names, positional inputs/outputs and the
state/constant layouts the runtime relies on. A change here changes the ABI between the
generated C and the driver, so it must be deliberate: regenerate with
CHAINSYM_UPDATE_GOLDEN=1 pytest tests/test_golden.py and review the diff."""

from __future__ import annotations

import difflib
import json
import os

import pytest

from conftest import CHAINED4, PAPER, ROOT

GOLDEN = ROOT / "tests" / "golden"


def _interface(artifact) -> dict:
    man = artifact.manifest
    return {
        "functions": {name: {"inputs": info["inputs"], "outputs": info["outputs"]}
                      for name, info in sorted(man["functions"].items())},
        "layouts": man["layouts"],
        "stages": man["stages"],
    }


@pytest.mark.parametrize("path", [PAPER, CHAINED4], ids=["paper-unicycle", "chained4"])
def test_emitted_interface_matches_golden(path, build):
    from chainsym.specfile import load_spec
    spec = load_spec(path)
    got = json.dumps(_interface(build(spec, "vm")), indent=1, sort_keys=True) + "\n"
    golden = GOLDEN / f"{spec.name}.interface.json"
    if os.environ.get("CHAINSYM_UPDATE_GOLDEN"):
        golden.write_text(got)
    want = golden.read_text()
    if got != want:
        diff = "".join(difflib.unified_diff(want.splitlines(True), got.splitlines(True),
                                            "golden", "generated", n=2))
        pytest.fail(f"emitted interface changed (update with CHAINSYM_UPDATE_GOLDEN=1):\n{diff}")
