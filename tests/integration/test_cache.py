"""The hash-keyed artifact cache: hits, misses, integrity, concurrency and the CLI.

Shared artifacts come from conftest's run-wide temporary cache root; every test that
changes or tampers with an entry works on a copy in its own tmp_path.
"""

from __future__ import annotations

import hashlib
import json
import re
import shutil
import subprocess
import sys
import time
import uuid
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
import sympy

import chainsym
from chainsym.artifacts import keys
from chainsym.artifacts.cache import generate
from chainsym.artifacts.keys import cache_key, code_fingerprint
from chainsym.artifacts.manifest import Manifest, validate
from chainsym.artifacts.names import tag_root
from chainsym.artifacts.compiler import STRICT_FLAGS, find_compiler
from chainsym.runtime.engine import load_functions
from chainsym.specfile import load_spec_text

# the run-wide fixtures (specs, artifacts in the shared temporary cache root)
from conftest import SPEC_FILES
from conftest import cli as _cli, cli_env as _env

EXPECTED_FILES = {"compiled": {"chainsym_gen.c", "chainsym_gen.h", "driver.c", "kernel_common.h",
                               "libchainsym.so", "closed_loop.casadi"},
                  "vm": {"functions.casadi", "closed_loop.casadi"}}


def expected_files(man: dict) -> set[str]:
    """The files of an artifact: for a compiled one also one kernel source per law."""
    extra = {k["source"] for k in man.get("kernels", {}).values()}
    return EXPECTED_FILES[man["backend"]] | extra


def _clone(art, root: Path) -> Path:
    """Copy an artifact into cache root ``root`` at the place generate() looks for it."""
    dest = Path(root) / art.path.parent.name / art.path.name
    dest.parent.mkdir(parents=True, exist_ok=True)
    shutil.copytree(art.path, dest)
    return dest


def _key(spec, backend: str) -> str:
    if backend == "compiled":
        return cache_key(spec, "compiled", find_compiler(), STRICT_FLAGS)
    return cache_key(spec, "vm", None, ())


def _works(art) -> None:
    """One function of the artifact, called through load_functions, gives sane numbers."""
    fns = load_functions(art)
    n = art.manifest.layout("kinematic").n
    eps = [0.3] if n == 3 else [0.15, 0.3]
    f, z, G = (np.asarray(o.full()).ravel() for o in
               fns["transverse"](np.zeros(n), np.full(n - 2, 0.4), eps))
    assert np.isclose(f[0], sum(eps) * np.sin(0.4), rtol=0, atol=1e-15)   # f1 = sum eps_k sin b_k
    assert np.allclose(z[:2], -f[:2], rtol=0, atol=1e-15)        # z = 0 . f^{-1}
    assert np.all(np.isfinite(z)) and np.all(np.isfinite(G))
    assert abs(np.linalg.det(G.reshape(n, n, order="F"))) > 1e-6


# ---- hits and misses --------------------------------------------------------------------
@pytest.mark.parametrize("backend", ["compiled", "vm"])
def test_second_generate_is_a_fast_hit(specs, artifact, cache_root, backend):
    spec = specs("paper-unicycle")
    first = artifact("paper-unicycle", backend)
    t0 = time.perf_counter()
    again = generate(spec, backend=backend, root=cache_root)
    seconds = time.perf_counter() - t0
    assert again.hit and again.path == first.path
    assert seconds < 1.0, f"a cache hit took {seconds:.2f} s"
    assert again.manifest == first.manifest


def test_model_change_misses_team_change_hits(specs, artifact, tmp_path):
    text = SPEC_FILES["paper-unicycle"].read_text()
    base = artifact("paper-unicycle", "vm")
    root = tmp_path / "gen"
    _clone(base, root)
    same = generate(load_spec_text(text), backend="vm", root=root)
    assert same.hit and same.path.name == base.path.name

    # the disturbance expression is part of the model: a new artifact
    changed = text.replace('"0.2*sin(t)"', '"0.3*sin(t)"')
    assert changed != text
    spec_c = load_spec_text(changed)
    assert spec_c.model_hash() != specs("paper-unicycle").model_hash()
    miss = generate(spec_c, backend="vm", root=root)
    assert not miss.hit and miss.path != same.path
    assert validate(miss.path, miss.manifest.key) is not None
    assert miss.manifest.model_hash == spec_c.model_hash()

    # initial states, agent count, graph and horizon are not: the same artifact
    team = (text.replace("q0: [-1.0, 0.5, 0.3]", "q0: [-1.5, 0.7, 0.1]")
                .replace("    - {name: r5, q0: [0.3, 1.4, 0.1], parameters: {m: 8.0, I: 4.0}}\n",
                         "    - {name: r5, q0: [0.3, 1.4, 0.1], parameters: {m: 8.0, I: 4.0}}\n"
                         "    - {name: r6, q0: [0.9, 0.2, 0.0]}\n")
                .replace("[r4, r5], [r1, r4, 0.5]", "[r4, r5], [r5, r6], [r1, r4, 0.5]")
                .replace("t_final: 20.0", "t_final: 7.0"))
    spec_t = load_spec_text(team)
    assert spec_t.m == 6 and spec_t.agents[0].init == (-1.5, 0.7, 0.1)
    assert spec_t.hash != specs("paper-unicycle").hash
    assert spec_t.model_hash() == specs("paper-unicycle").model_hash()
    hit = generate(spec_t, backend="vm", root=root)
    assert hit.hit and hit.path == same.path


def test_version_change_is_a_miss(specs, artifact, tmp_path, monkeypatch):
    spec = specs("chained4")
    base = artifact("chained4", "vm")
    root = tmp_path / "gen"
    _clone(base, root)
    k0, kc0 = _key(spec, "vm"), _key(spec, "compiled")
    assert k0 == base.manifest.key
    assert generate(spec, backend="vm", root=root).hit

    for module in (sympy, ca):          # library versions are in the key too
        with monkeypatch.context() as m:
            m.setattr(module, "__version__", module.__version__ + ".post999")
            assert _key(spec, "vm") != k0
    with monkeypatch.context() as m:    # and chainsym's own code
        m.setattr(keys, "code_fingerprint", lambda: code_fingerprint() + "0")
        assert _key(spec, "vm") != k0
    assert _key(spec, "vm") == k0

    monkeypatch.setattr(keys, "__version__", chainsym.__version__ + "+test")
    k1 = _key(spec, "vm")
    assert k1 != k0 and _key(spec, "compiled") != kc0
    rebuilt = generate(spec, backend="vm", root=root)
    assert not rebuilt.hit
    assert rebuilt.path != root / spec.name / base.path.name
    assert rebuilt.path.name == k1[:12]
    assert rebuilt.manifest.key == k1
    assert rebuilt.manifest.versions["chainsym"] == chainsym.__version__ + "+test"
    assert (root / spec.name / base.path.name).is_dir()      # the old entry is left alone
    _works(rebuilt)


# ---- the manifest -----------------------------------------------------------------------
@pytest.mark.parametrize("name, backend", [("paper-unicycle", "compiled"),
                                           ("paper-unicycle", "vm"), ("chained4", "compiled")])
def test_manifest_contents(specs, artifact, name, backend):
    spec, art = specs(name), artifact(name, backend)
    man = art.manifest.to_dict()
    text = (art.path / "manifest.json").read_text()
    assert json.loads(text) == man and text == json.dumps(man, indent=2, sort_keys=True)
    assert Manifest.from_dict(json.loads(text)) == art.manifest
    assert man["key"] == _key(spec, backend) and art.path.name == man["key"][:12]
    assert man["model_hash"] == spec.model_hash()
    assert "spec_hash" not in man        # one artifact serves every team: no spec's hash
    assert man["spec_name"] == spec.name and man["backend"] == backend
    v = man["versions"]
    assert (v["chainsym"], v["sympy"], v["casadi"]) == (chainsym.__version__,
                                                         sympy.__version__, ca.__version__)
    if backend == "compiled":
        comp = find_compiler()
        assert v["compiler"] == comp.version and v["compiler"]
        assert man["compiler"]["path"] == comp.path
        assert man["compiler"]["target"] == comp.target
        # the key holds what -march=native resolves to (e.g. "cooperlake"), not the
        # option echoed back ("native'" from gcc's COLLECT_GCC_OPTIONS line)
        assert re.fullmatch(r"[\w.+-]+", comp.target) and comp.target != "native"
        q = subprocess.run([comp.path, "-march=native", "-Q", "--help=target"],
                           capture_output=True, text=True)
        m = re.search(r"^\s*-march=\s+(\S+)\s*$", q.stdout, re.M) if q.returncode == 0 else None
        if m:                                          # gcc can say it directly
            assert comp.target == m.group(1)
        assert man["flags"] == list(STRICT_FLAGS)
    else:
        assert v["compiler"] is None and man["flags"] == []
    # every function: name, inputs, outputs (with sizes) and an operation count
    fns = load_functions(art)
    assert set(man["functions"]) == set(fns) == set(man["function_order"])
    assert {"law_core", "transverse", "eta_dot", "leader", "pre_kin", "mid_kin",
            "out_kin"} <= set(fns)
    for fname, info in man["functions"].items():
        f = fns[fname]
        assert info["symbol"] == man["prefix"] + fname
        assert [(i["name"], i["size"]) for i in info["inputs"]] == \
            [(f.name_in(i), f.numel_in(i)) for i in range(f.n_in())]
        assert [(o["name"], o["size"]) for o in info["outputs"]] == \
            [(f.name_out(i), f.numel_out(i)) for i in range(f.n_out())]
        assert isinstance(info["ops"], int) and info["ops"] > 0
        if backend == "vm":
            assert info["ops"] == f.n_instructions()
    # build times
    t = man["times"]
    assert set(t) >= {"derive_s", "emit_s", "codegen_s", "compile_s"}
    assert all(isinstance(x, float) and x >= 0 for x in t.values())
    assert (t["compile_s"] > 0) == (backend == "compiled")
    # artifact checksums
    assert set(man["artifacts"]) == expected_files(man)
    if backend == "compiled":
        tags = {"kinematic": "kin", "adaptive": "ada", "robust": "rob"}
        assert {k["source"] for k in man["kernels"].values()} == \
            {f"kernel_{tags[law]}.c" for law in man["stages"]}
    for fname, digest in man["artifacts"].items():
        assert hashlib.sha256((art.path / fname).read_bytes()).hexdigest() == digest


# ---- integrity --------------------------------------------------------------------------
def _truncate(path: Path) -> None:
    lib = path / "libchainsym.so"
    data = lib.read_bytes()
    lib.write_bytes(data[: len(data) // 2])


def _overwrite(path: Path) -> None:
    lib = path / "libchainsym.so"
    data = bytearray(lib.read_bytes())
    at = len(data) // 3
    data[at:at + 16] = bytes((b ^ 0xFF) for b in data[at:at + 16])
    lib.write_bytes(bytes(data))


def _manifest_bytes(path: Path) -> None:
    mf = path / "manifest.json"
    data = bytearray(mf.read_bytes())
    data[10:20] = b"\x00garbage\xff\x01"
    mf.write_bytes(bytes(data))


def _manifest_edit(path: Path) -> None:
    """Valid JSON, key and checksums intact: a layout size and a symbol edited."""
    mf = path / "manifest.json"
    man = json.loads(mf.read_text())
    man["layouts"]["kinematic"]["ns"] += 1
    man["functions"]["transverse"]["symbol"] = man["functions"]["law_core"]["symbol"]
    mf.write_text(json.dumps(man, indent=2, sort_keys=True))


def _manifest_not_an_object(path: Path) -> None:
    (path / "manifest.json").write_text("[1, 2, 3]")


def _manifest_checksum(path: Path) -> None:
    mf = path / "manifest.json"
    man = json.loads(mf.read_text())
    name = sorted(man["artifacts"])[0]
    man["artifacts"][name] = "0" * 64
    mf.write_text(json.dumps(man, indent=2, sort_keys=True))


@pytest.mark.parametrize("how, backend", [
    (_truncate, "compiled"), (_overwrite, "compiled"), (_manifest_bytes, "vm"),
    (_manifest_edit, "compiled"), (_manifest_checksum, "vm"), (_manifest_not_an_object, "vm")],
    ids=["truncated-lib", "overwritten-lib", "manifest-bytes", "manifest-edited",
         "manifest-checksum", "manifest-not-an-object"])
def test_tampered_entry_is_detected_and_rebuilt(specs, artifact, tmp_path, how, backend):
    spec, base = specs("chained4"), artifact("chained4", backend)
    key = base.manifest.key
    root = tmp_path / "gen"
    path = _clone(base, root)
    assert validate(path, key) is not None
    how(path)
    assert validate(path, key) is None
    art = generate(spec, backend=backend, root=root)
    assert not art.hit and art.path == path
    assert validate(path, key) is not None and art.manifest.key == key
    assert art.manifest.functions == base.manifest.functions
    assert art.manifest.layouts == base.manifest.layouts
    _works(art)
    assert not [p.name for p in path.parent.iterdir() if p.name.startswith((".tmp-", ".old-"))]
    assert generate(spec, backend=backend, root=root).hit


def _signed_edit(path: Path, edit) -> None:
    """Edit an entry's manifest dict and re-sign it (the digest matches the edited content)."""
    from chainsym.artifacts.manifest import digest
    mf = path / "manifest.json"
    man = json.loads(mf.read_text())
    edit(man)
    man["manifest_sha256"] = digest(man)
    mf.write_text(json.dumps(man, indent=2, sort_keys=True))


@pytest.mark.parametrize("edit", [
    lambda m: m.pop("stages"),
    lambda m: m.update(extra=1),
    lambda m: m["layouts"]["kinematic"].pop("ns"),
    lambda m: m["function_order"].pop(),
    lambda m: m.update(functions=[1, 2])],
    ids=["missing-field", "unknown-field", "layout-field", "order-vs-functions", "wrong-type"])
def test_signed_manifest_that_is_not_a_chainsym_manifest_is_rebuilt(specs, artifact, tmp_path,
                                                                    edit):
    """A manifest whose digest matches but whose content does not read back as the typed
    record is not trusted: the entry is rebuilt."""
    spec, base = specs("chained4"), artifact("chained4", "vm")
    path = _clone(base, tmp_path / "gen")
    _signed_edit(path, edit)
    assert validate(path, base.manifest.key) is None
    art = generate(spec, backend="vm", root=tmp_path / "gen")
    assert not art.hit and art.path == path
    assert art.manifest.functions == base.manifest.functions
    assert validate(path, base.manifest.key) == art.manifest


def test_manifest_accessors(artifact):
    from chainsym.errors import BuildError
    man = artifact("chained4", "vm").manifest
    assert man.layout("kinematic").law == "kinematic"
    assert set(man.stage_functions("kinematic")) >= {"pre", "mid", "out", "gam"}
    assert all(name in man.functions for name in man.stage_functions("kinematic").values())
    assert man.function("leader").symbol == man.prefix + "leader"
    with pytest.raises(BuildError, match="has no layout for the adaptive law") as exc:
        man.layout("adaptive")
    assert "\n" not in str(exc.value)
    assert Manifest.from_dict(man.to_dict()) == man


# ---- concurrency and the command line -----------------------------------------------------
@pytest.mark.slow
def test_concurrent_generate_processes(specs, tmp_path):
    spec = specs("chained4")
    root = tmp_path / "gen"
    cmd = [sys.executable, "-m", "chainsym", "generate", str(SPEC_FILES["chained4"])]
    procs = [subprocess.Popen(cmd, env=_env(root), cwd=tmp_path, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for _ in range(2)]
    outs = [p.communicate(timeout=300) for p in procs]
    for p, (out, err) in zip(procs, outs):
        assert p.returncode == 0, err
    key = _key(spec, "compiled")
    entries = list((root / spec.name).iterdir())
    folders = [e for e in entries if e.is_dir() and not e.name.startswith(".")]
    assert [f.name for f in folders] == [key[:12]]
    assert validate(folders[0], key) is not None
    assert not [e.name for e in entries if e.name.startswith((".tmp-", ".old-"))]
    # the lock made one process build and the other wait for it and hit
    assert sorted("built in" in out for out, _ in outs) == [False, True], outs
    assert sum("cache hit" in out for out, _ in outs) == 1


def test_generate_without_a_compiler(tmp_path):
    root = tmp_path / "gen"
    spec = str(SPEC_FILES["chained4"])
    env = _env(root, CC="chainsym-no-such-compiler")
    r = _cli("generate", spec, env=env, cwd=tmp_path)
    assert r.returncode == 4, (r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert "--backend vm" in lines[0] and "Traceback" not in r.stderr
    assert not root.exists() or not [p for p in root.rglob(".tmp-*")]
    r = _cli("generate", spec, "--backend", "vm", env=env, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "backend vm" in r.stdout and "Traceback" not in r.stderr
    folders = [p for p in (root / "chained4").iterdir() if not p.name.startswith(".")]
    assert len(folders) == 1 and (folders[0] / "functions.casadi").is_file()


def test_doctor(tmp_path):
    r = _cli("doctor", env=_env(tmp_path / "gen"), cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "compiler" in r.stdout and find_compiler().path in r.stdout
    assert "vector libm: " in r.stdout and "usable" in r.stdout


def _restamp(path: Path, **changes) -> None:
    """Edit a cloned entry's manifest and re-sign it (a consistent entry of other origin)."""
    from chainsym.artifacts.manifest import digest
    man = json.loads((path / "manifest.json").read_text())
    man.update(changes)
    man["manifest_sha256"] = digest(man)
    (path / "manifest.json").write_text(json.dumps(man))


def test_prune_removes_only_what_can_never_be_used(specs, artifact, tmp_path):
    import fcntl
    from chainsym.artifacts.prune import prune
    base = artifact("chained4", "vm")
    root = tmp_path / "gen"
    keep = _clone(base, root)                              # current: kept
    tag_root(root)                   # prune works only in a root chainsym has marked
    sdir = keep.parent
    stale = sdir / "0123456789ab"
    shutil.copytree(keep, stale)
    _restamp(stale, builder="an older chainsym",
             versions={**base.manifest.versions, "casadi": "3.6.0"})
    broken = sdir / "ba9876543210"
    shutil.copytree(keep, broken)
    (broken / "manifest.json").write_text("{}")          # digest does not match
    leftover = sdir / ".tmp-aaaaaaaaaaaa-123-abcdef"
    leftover.mkdir()
    (leftover / "chainsym_gen.c").write_text("/* a failed build */")
    building = sdir / ".tmp-bbbbbbbbbbbb-456-abcdef"
    building.mkdir()
    lock = sdir / ".lock-bbbbbbbbbbbb"
    with open(lock, "a+") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)                   # a build in progress
        listed = prune(root, dry_run=True)
        assert {p.path for p in listed} == {stale, broken, leftover}
        assert stale.exists() and broken.exists() and leftover.exists()    # dry run
        removed = prune(root)
        fcntl.flock(fh, fcntl.LOCK_UN)
    reasons = {p.path.name: p.reason for p in removed}
    assert "casadi 3.6.0 -> " in reasons[stale.name]
    assert reasons[broken.name] == "no valid manifest"
    assert "interrupted or failed build" in reasons[leftover.name]
    assert all(p.bytes > 0 for p in removed)
    assert keep.is_dir() and building.is_dir() and lock.exists()
    assert not stale.exists() and not broken.exists() and not leftover.exists()
    # the kept entry still hits
    from chainsym.artifacts.cache import generate
    assert generate(specs("chained4"), backend="vm", root=root).hit


def test_prune_command(tmp_path):
    root = tmp_path / "gen"
    (root / "x" / ".tmp-cccccccccccc-1-abcdef").mkdir(parents=True)
    tag_root(root)                   # prune works only in a root chainsym has marked
    r = _cli("prune", "--root", str(root), env=_env(root), cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "removed 1 entry" in r.stdout and "interrupted or failed build" in r.stdout
    assert not (root / "x").exists()
    r = _cli("prune", "--root", str(tmp_path / "none"), env=_env(root), cwd=tmp_path)
    assert r.returncode == 0 and "removed 0 entries" in r.stdout


# ---- a cache hit of `chainsym generate` without SymPy (artifacts/documents.py) -------------

_HIT_DRIVER = """
import json, sys
from chainsym.cli import main
code = main(["generate", sys.argv[1]])
print(json.dumps({"code": code, "loaded": sorted(m for m in ("sympy", "numpy", "scipy",
                  "casadi", "yaml") if m in sys.modules)}))
"""


def _generate_in_child(spec: Path, root: Path) -> tuple[dict, str, str]:
    r = subprocess.run([sys.executable, "-c", _HIT_DRIVER, str(spec)], capture_output=True,
                       text=True, env=_env(root), timeout=600)
    assert r.returncode == 0, r.stderr
    *lines, last = r.stdout.strip().splitlines()
    return json.loads(last), "\n".join(lines), r.stderr


def test_generate_cache_hit_imports_no_sympy(gen_root, tmp_path):
    spec = tmp_path / "paper.yaml"
    # bytes of its own (a record is of the bytes, and the cache root is the run's)
    spec.write_text(SPEC_FILES["paper-unicycle"].read_text() + f"\n# {uuid.uuid4().hex}\n")
    first, out1, _ = _generate_in_child(spec, gen_root)       # reads the spec (SymPy)
    assert first["code"] == 0 and "sympy" in first["loaded"]
    second, out2, _ = _generate_in_child(spec, gen_root)
    assert second["code"] == 0 and "cache hit" in out2.splitlines()[0]
    assert second["loaded"] == [], second                   # no SymPy, NumPy, SciPy, CasADi
    # the same entry, and the same report of it
    assert out1.splitlines()[1:] == out2.splitlines()[1:]
    # the record is of the file's bytes: a changed file is read again (same model: a hit)
    spec.write_text(spec.read_text() + "\n# a comment\n")
    third, out3, _ = _generate_in_child(spec, gen_root)
    assert "sympy" in third["loaded"] and "cache hit" in out3.splitlines()[0]
    assert out3.splitlines()[1:3] == out2.splitlines()[1:3]


def test_generate_of_a_spec_that_warns_reads_it_every_time(gen_root, tmp_path):
    spec = tmp_path / "chained4-k.yaml"
    text = SPEC_FILES["chained4"].read_text()
    assert "\ncontroller:\n" in text
    spec.write_text(text.replace("\ncontroller:\n", "\ncontroller:\n  K: [1.0, 1.0]\n", 1)
                    + f"\n# {uuid.uuid4().hex}\n")
    for _ in range(2):
        got, out, err = _generate_in_child(spec, gen_root)
        assert got["code"] == 0 and "sympy" in got["loaded"]
        assert "warning:" in err and "controller.K" in err, err


def test_prune_removes_the_records_no_builder_reads(tmp_path):
    from chainsym.artifacts.documents import FOLDER
    from chainsym.artifacts.prune import prune
    root = tmp_path / "root"
    root.mkdir()
    tag_root(root)
    folder = root / FOLDER
    folder.mkdir()
    current = keys.builder()
    own = folder / ("a" * 40 + ".json")
    own.write_text(json.dumps({"name": "x", "model_hash": "0" * 64, "builder": current}))
    old = folder / ("b" * 40 + ".json")
    old.write_text(json.dumps({"name": "x", "model_hash": "0" * 64, "builder": "f" * 64}))
    foreign = folder / "notes.txt"
    foreign.write_text("kept")
    kept = []
    gone = prune(root, kept=kept)
    assert [p.path for p in gone] == [old] and not old.exists()
    assert own.exists() and foreign.exists()
    assert not any(p == folder for p, _ in kept)       # the records' folder is chainsym's


@pytest.mark.parametrize("name", ["sympy", "casadi", "numpy", "PyYAML"])
def test_versions_read_without_importlib_metadata_are_its_versions(name):
    from importlib.metadata import version
    assert keys._metadata_version(name) == version(name)


def test_a_record_keeps_the_compiler_probe_only_for_the_same_program_and_cpu(gen_root,
                                                                          tmp_path):
    from chainsym.artifacts import documents
    spec = tmp_path / "paper.yaml"
    spec.write_text(SPEC_FILES["paper-unicycle"].read_text() + f"\n# {uuid.uuid4().hex}\n")
    _generate_in_child(spec, gen_root)
    recs = [json.loads(p.read_text()) for p in (gen_root / documents.FOLDER).glob("*.json")]
    rec = next(r for r in recs if r.get("compiler") and r["name"] == "paper-unicycle")
    comp = find_compiler()
    assert documents._known_compiler(rec) == comp
    for field, value in (("size", -1), ("mtime_ns", 0), ("cpu", "0" * 64), ("real", "/x")):
        other = json.loads(json.dumps(rec))
        other["compiler"]["signature"][field] = value
        assert documents._known_compiler(other) is None, field
    assert documents._known_compiler({"name": "x"}) is None
