"""Bitwise trajectories of every bundled spec under every law it runs: a SHA-256 of each
recorded array of a short run (the compiled backend, strict flags, one thread) against
tests/golden/trajectories.json. A refactoring that changes one bit of one sample of any
of them fails here; a deliberate change regenerates the file with
CHAINSYM_UPDATE_GOLDEN=1 pytest -m slow tests/golden/test_trajectories.py (and says why).

The hashes hold for the compiler target they were made on (-march=native): on another
target the test is skipped, saying which."""

from __future__ import annotations

import hashlib
import json
import os

import numpy as np
import pytest

from conftest import ROOT

GOLDEN = ROOT / "tests" / "golden" / "trajectories.json"
SPECS = sorted(p.stem for p in (ROOT / "specs").glob("*.yaml"))
#: the short run: long enough for every law's transient to exercise every kernel
T_FINAL = 0.25


def _laws(spec) -> list[str]:
    dynamic = spec.form == "A" and getattr(spec.model, "dynamics_given", True)
    return ["kinematic", "adaptive", "robust"] if dynamic else ["kinematic"]


def _fingerprint(name: str) -> dict:
    import chainsym
    from chainsym.artifacts.compiler import find_compiler
    spec = chainsym.load_spec(ROOT / "specs" / f"{name}.yaml")
    dt = spec.simulation.dt
    switches = [e["t"] for e in ((spec.document or {}).get("network") or {}).get("schedule", [])]
    t_final = round((max(switches, default=0.0) + T_FINAL) / dt) * dt   # past every switch
    spec = spec.with_values({"simulation.t_final": t_final})
    out = {"target": find_compiler().target, "laws": {}}
    for law in _laws(spec):
        res = chainsym.simulate(spec, law=law, backend="compiled", threads=1)
        out["laws"][law] = {k: hashlib.sha256(np.ascontiguousarray(v).tobytes()).hexdigest()
                            for k, v in sorted(res.data.items())}
    return out


@pytest.mark.slow
@pytest.mark.parametrize("name", SPECS)
def test_bundled_trajectories_are_bitwise_the_golden_ones(name, gen_root, monkeypatch):
    monkeypatch.setenv("CHAINSYM_GENERATED", str(gen_root))
    got = _fingerprint(name)
    if os.environ.get("CHAINSYM_UPDATE_GOLDEN"):
        doc = json.loads(GOLDEN.read_text()) if GOLDEN.exists() else {}
        doc[name] = got
        GOLDEN.write_text(json.dumps(doc, indent=1, sort_keys=True) + "\n")
        return
    golden = json.loads(GOLDEN.read_text())
    assert name in golden, (f"no golden hashes for the bundled spec {name}: add them with "
                            "CHAINSYM_UPDATE_GOLDEN=1 (a new spec's first run)")
    want = golden[name]
    if want["target"] != got["target"]:
        pytest.skip(f"golden hashes made for -march {want['target']}, this is {got['target']}")
    for law, arrays in want["laws"].items():
        changed = [k for k in arrays if got["laws"][law].get(k) != arrays[k]]
        assert not changed, f"{name} {law}: {changed} differ bitwise from the golden run"
