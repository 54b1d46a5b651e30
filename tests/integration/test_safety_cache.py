"""What chainsym deletes, publishes and trusts in its cache root, and how it reports a
broken environment.

prune removes only what chainsym provably wrote (a root marked with chainsym's
CACHEDIR.TAG, spec folders, key-named entries, build leftovers and locks; never through a
symbolic link). Every artifact is loaded and checked before it is published, and a
published entry that no longer loads is rebuilt. Failing writes under the cache root, a
broken CasADi and misbehaving compilers are one-line errors with distinct exit statuses.

The suite runs as root, where a read-only folder is still writable: read-only file systems
and full disks are simulated by making the file-system call raise the OSError the kernel
would; the file size limit is real (RLIMIT_FSIZE in a child process).
"""

from __future__ import annotations

import errno
import json
import os
import resource
import shutil
import threading
import time
from pathlib import Path

import pytest

from chainsym import cli
from chainsym.artifacts import cache, keys, manifest, names
from chainsym.artifacts.cache import Artifact, generate
from chainsym.artifacts.manifest import validate
from chainsym.artifacts.backends import verify
from chainsym.errors import BuildError
from chainsym.fileio import locked
from conftest import CHAINED4, PAPER, ROOT
from conftest import cli_env as _env, cli as _cli
from conftest import one_line

WORKTREE = str(ROOT)


def _one_line(stderr: str) -> str:
    return one_line(stderr, warnings_ok=True)


def _clone(art: Artifact, root: Path) -> Path:
    dest = root / art.path.parent.name / art.path.name
    dest.parent.mkdir(parents=True, exist_ok=True)
    shutil.copytree(art.path, dest)
    return dest


def _tree(path: Path) -> dict:
    """Every path below ``path`` (links not followed) with its content or link target."""
    out = {}
    for dirpath, dirs, files in os.walk(path):
        for name in dirs + files:
            p = Path(dirpath) / name
            rel = str(p.relative_to(path))
            if p.is_symlink():
                out[rel] = "-> " + os.readlink(p)
            elif p.is_file():
                out[rel] = p.read_bytes()
            else:
                out[rel] = "dir"
    return out


def _published(root: Path, name: str) -> list[str]:
    d = root / name
    return sorted(p.name for p in d.iterdir() if names.KEY_RE.fullmatch(p.name)) \
        if d.is_dir() else []


def _leftovers(root: Path) -> list[str]:
    return sorted(str(p.relative_to(root)) for p in root.rglob(".*")
                  if p.name.startswith((".tmp-", ".old-", ".lock-")))


def _resign(path: Path) -> None:
    """Recompute an entry's checksums and manifest digest over its current files (an
    entry that was published with a checksum of a broken file)."""
    mf = path / "manifest.json"
    man = json.loads(mf.read_text())
    man["artifacts"] = {n: manifest.file_sha256(path / n) for n in man["artifacts"]}
    man["manifest_sha256"] = manifest.digest(man)
    mf.write_text(json.dumps(man, indent=2, sort_keys=True))


# ---- prune deletes only what chainsym wrote ---------------------------------------------
def test_prune_refuses_a_root_without_chainsyms_tag(tmp_path):
    root = tmp_path / "project"
    (root / "protobuf" / "foo_pb2").mkdir(parents=True)
    (root / "protobuf" / "foo_pb2" / "x").write_text("user data\n")
    (root / "src" / "0123456789ab").mkdir(parents=True)        # a key-like name
    before = _tree(root)
    for extra in ([], ["--dry-run"]):
        r = _cli("prune", "--root", str(root), *extra, env=_env(tmp_path / "gen"),
                 cwd=tmp_path)
        assert r.returncode == 5, (r.stdout, r.stderr)
        line = _one_line(r.stderr)
        assert line.startswith(f"chainsym: output error: {root} is not a chainsym cache root")
        assert "CACHEDIR.TAG" in line and "fix:" in line
        assert _tree(root) == before
    r = _cli("prune", "--root", "/etc", "--dry-run", env=_env(tmp_path / "gen"), cwd=tmp_path)
    assert r.returncode == 5 and "would remove" not in r.stdout
    assert "/etc is not a chainsym cache root" in _one_line(r.stderr)


def test_prune_keeps_everything_that_is_not_provably_chainsyms(build, chained4_spec,
                                                               tmp_path):
    root = tmp_path / "gen"
    entry = _clone(build(chained4_spec, "vm"), root)               # current: kept
    names.tag_root(root)
    sdir = entry.parent
    outside = tmp_path / "outside"
    (outside / "aaaaaaaaaaaa").mkdir(parents=True)                 # chainsym-looking, outside
    (outside / "aaaaaaaaaaaa" / "chainsym_gen.c").write_text("/* outside */\n")
    (root / "protobuf" / "foo_pb2").mkdir(parents=True)
    (root / "protobuf" / "foo_pb2" / "x").write_text("user data\n")
    (root / "Notes").mkdir()                                       # not a spec-folder name
    (root / "Notes" / "0123456789ab").mkdir()
    (root / "linked").symlink_to(outside)                          # a spec-named link
    (sdir / "bbbbbbbbbbbb").symlink_to(outside / "aaaaaaaaaaaa")   # a key-named link
    (sdir / "cccccccccccc").mkdir()                                # key name, user's files
    (sdir / "cccccccccccc" / "thesis.tex").write_text("mine\n")
    (sdir / ".tmp-dddddddddddd-1-abcdef").mkdir()                  # leftover with a subfolder
    (sdir / ".tmp-dddddddddddd-1-abcdef" / "sub").mkdir()
    (sdir / ".lock-eeeeeeeeeeee").mkdir()                          # lock name, not a file
    (sdir / "readme.txt").write_text("mine\n")
    ours = sdir / "ffffffffffff"                                   # chainsym's, no manifest
    ours.mkdir()
    (ours / "chainsym_gen.c").write_text("/* a failed build */\n")
    (ours / "chainsym_gen.o").write_bytes(b"\x7fELF")
    leftover = sdir / ".tmp-999999999999-42-abcdef"
    leftover.mkdir()
    (leftover / "kernel_kin.c").write_text("/* interrupted */\n")
    theirs = {p: _tree(p) for p in (outside, root / "protobuf", root / "Notes",
                                    sdir / "cccccccccccc", sdir / ".tmp-dddddddddddd-1-abcdef")}

    r = _cli("prune", "--dry-run", env=_env(root), cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    would = sorted(ln for ln in r.stdout.splitlines() if ln.startswith("would remove /"))
    assert len(would) == 2 and str(ours) in would[0] + would[1] and str(leftover) in \
        would[0] + would[1], r.stdout
    kept = [ln for ln in r.stdout.splitlines() if ln.startswith("kept ")]
    for p in (root / "protobuf" / "foo_pb2", root / "Notes", root / "linked",
              sdir / "bbbbbbbbbbbb", sdir / "cccccccccccc", sdir / "readme.txt",
              sdir / ".tmp-dddddddddddd-1-abcdef", sdir / ".lock-eeeeeeeeeeee"):
        assert any(ln.startswith(f"kept {p}: not chainsym's") for ln in kept), (p, r.stdout)
    assert ours.exists() and leftover.exists()

    r = _cli("prune", env=_env(root), cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "removed 2 entries" in r.stdout
    assert not ours.exists() and not leftover.exists()
    for p, tree in theirs.items():
        assert _tree(p) == tree, p
    assert (root / "linked").is_symlink() and (sdir / "bbbbbbbbbbbb").is_symlink()
    assert (sdir / "readme.txt").read_text() == "mine\n"
    assert (sdir / ".lock-eeeeeeeeeeee").is_dir()
    assert generate(chained4_spec, backend="vm", root=root).hit


def test_empty_chainsym_generated_means_generated(monkeypatch, tmp_path):
    monkeypatch.setenv("CHAINSYM_GENERATED", "")
    assert names.default_root() == Path("generated")
    proj = tmp_path / "proj"
    for d in ("src/abcdefabcdef", "docs", "build"):
        (proj / d).mkdir(parents=True)
    (proj / "src" / "abcdefabcdef" / "main.c").write_text("int main(void){return 0;}\n")
    before = _tree(proj)
    r = _cli("prune", env=_env(proj, CHAINSYM_GENERATED=""), cwd=proj)
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("generated: removed 0 entries")
    assert _tree(proj) == before


def test_generate_tags_its_root_and_leaves_no_lock(chained4_spec, tmp_path):
    root = tmp_path / "gen"
    art = generate(chained4_spec, backend="vm", root=root)
    assert not art.hit and names.is_tagged(root)
    tag = (root / "CACHEDIR.TAG").read_text()
    assert tag.startswith("Signature: 8a477f597d28d172789f06886806bc55\n") and "chainsym" in tag
    assert _leftovers(root) == []
    assert generate(chained4_spec, backend="vm", root=root).hit
    assert _leftovers(root) == []
    # a root used by an earlier chainsym (no tag) is marked on its next use
    (root / "CACHEDIR.TAG").unlink()
    assert generate(chained4_spec, backend="vm", root=root).hit and names.is_tagged(root)


def test_the_lock_excludes_and_is_removed(tmp_path):
    """Threads taking one key's lock (each with its own open file) never overlap, although
    every holder removes the lock file before releasing it."""
    lock = tmp_path / "spec" / ".lock-0123456789ab"
    inside, overlaps, done = [0], [], []

    def worker():
        for _ in range(40):
            with locked(lock):
                inside[0] += 1
                if inside[0] != 1:
                    overlaps.append(inside[0])
                time.sleep(0.0005)
                inside[0] -= 1
        done.append(True)
    threads = [threading.Thread(target=worker) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    assert len(done) == 4 and overlaps == []
    assert not lock.exists()


def test_code_fingerprint_covers_every_shipped_source(tmp_path):
    pkg = tmp_path / "chainsym"
    shutil.copytree(Path(keys.__file__).parent.parent, pkg,
                    ignore=shutil.ignore_patterns("__pycache__"))
    base = keys.code_fingerprint(pkg)
    assert base == keys.code_fingerprint()
    for rel in ("codegen/c/kernel_common.h", "codegen/c/driver.c", "codegen/kernel.py",
                "specfile/expr.py", "model/spec.py"):
        f = pkg / rel
        text = f.read_text()
        f.write_text(text + "\n/* */\n" if rel.endswith((".c", ".h")) else text + "\n#\n")
        assert keys.code_fingerprint(pkg) != base, rel
        f.write_text(text)
    assert keys.code_fingerprint(pkg) == base


# ---- nothing broken is published, and a broken entry is never trusted ------------------------
@pytest.mark.slow
def test_file_size_limit_publishes_nothing(tmp_path):
    """A real file size limit truncates functions.casadi (CasADi's serialiser does not say
    so): the build is refused, nothing is left, and the next run without the limit works."""
    root = tmp_path / "gen"
    limit = 100 * 1024

    def small_files():
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, resource.RLIM_INFINITY))
    r = _cli("generate", str(PAPER), "--backend", "vm", env=_env(root), cwd=tmp_path,
             preexec_fn=small_files)
    assert r.returncode == 4, (r.stdout, r.stderr)
    line = _one_line(r.stderr)
    assert line.startswith("chainsym: build error: file size limit reached while writing ")
    assert "functions.casadi" in line and "ulimit -f" in line
    assert "built" not in r.stdout
    assert _published(root, "paper-unicycle") == [] and _leftovers(root) == []
    r = _cli("generate", str(PAPER), "--backend", "vm", env=_env(root), cwd=tmp_path)
    assert r.returncode == 0 and "built in" in r.stdout, r.stderr
    r = _cli("generate", str(PAPER), "--backend", "vm", env=_env(root), cwd=tmp_path)
    assert r.returncode == 0 and "cache hit" in r.stdout, r.stderr


@pytest.mark.slow
def test_file_size_limit_stopping_the_compiler(tmp_path):
    root = tmp_path / "gen"

    def small_files():
        resource.setrlimit(resource.RLIMIT_FSIZE, (100 * 1024, resource.RLIM_INFINITY))
    r = _cli("generate", str(PAPER), env=_env(root), cwd=tmp_path, preexec_fn=small_files)
    assert r.returncode == 4, (r.stdout, r.stderr)
    line = _one_line(r.stderr)
    assert "the C compiler was stopped by the file size limit compiling " in line, line
    assert "ulimit -f" in line
    assert _published(root, "paper-unicycle") == []


def _fake_cc(tmp_path: Path, name: str, body: str) -> Path:
    cc = tmp_path / name
    cc.write_text("#!/bin/sh\ncase \" $* \" in\n  *\" --version \"*) echo \"" + name +
                  " 1.0 (chainsym test)\"; exit 0;;\n  *\" -E \"*) exit 0;;\nesac\n" + body)
    cc.chmod(0o755)
    return cc


JUNK_BODY = """out=""; prev=""
for a in "$@"; do [ "$prev" = "-o" ] && out="$a"; prev="$a"; done
[ -n "$out" ] && echo "not an object file" > "$out"
exit 0
"""


@pytest.mark.slow
def test_compiler_writing_junk_publishes_nothing(tmp_path):
    root = tmp_path / "gen"
    cc = _fake_cc(tmp_path, "junkcc", JUNK_BODY)
    r = _cli("generate", str(CHAINED4), env=_env(root, CC=str(cc)), cwd=tmp_path)
    assert r.returncode == 4, (r.stdout, r.stderr)
    line = _one_line(r.stderr)
    assert line.startswith("chainsym: build error: the built artifact does not load: ")
    assert "libchainsym.so does not load" in line and "fix:" in line
    assert _published(root, "chained4") == []
    r = _cli("generate", str(CHAINED4), env=_env(root, CC=str(cc)), cwd=tmp_path)
    assert r.returncode == 4 and "cache hit" not in r.stdout       # not trusted later either
    r = _cli("generate", str(CHAINED4), env=_env(root), cwd=tmp_path)    # the real compiler
    assert r.returncode == 0 and "built in" in r.stdout, r.stderr


def test_compiler_exiting_0_without_output_is_a_build_error(tmp_path):
    root = tmp_path / "gen"
    cc = _fake_cc(tmp_path, "nullcc", "exit 0\n")
    r = _cli("generate", str(CHAINED4), env=_env(root, CC=str(cc)), cwd=tmp_path)
    assert r.returncode == 4, (r.stdout, r.stderr)
    line = _one_line(r.stderr)
    assert "the C compiler exited 0 without writing chainsym_gen.o" in line, line
    assert _published(root, "chained4") == []


@pytest.mark.slow
def test_hanging_compiler_is_stopped_by_the_time_limit(tmp_path):
    root = tmp_path / "gen"
    pids = tmp_path / "pids"
    cc = _fake_cc(tmp_path, "hangcc", f"""case " $* " in *" -c "*)
  echo $$ >> {pids}; sleep 300 & echo $! >> {pids}; wait;;
esac
exit 1
""")
    t0 = time.perf_counter()
    r = _cli("generate", str(CHAINED4), env=_env(root, CC=str(cc), CHAINSYM_CC_TIMEOUT="1"),
             cwd=tmp_path, timeout=120)
    assert r.returncode == 4, (r.stdout, r.stderr)
    assert time.perf_counter() - t0 < 60
    line = _one_line(r.stderr)
    assert "the C compiler did not finish" in line and "within 1 s" in line, line
    assert ".c within" in line and "CHAINSYM_CC_TIMEOUT" in line
    # the compiler and what it started are stopped
    started = [int(p) for p in pids.read_text().split()]
    assert started
    deadline = time.time() + 10
    while time.time() < deadline and any(_alive(p) for p in started):
        time.sleep(0.1)
    assert not any(_alive(p) for p in started)
    r = _cli("generate", str(CHAINED4), env=_env(root, CC=str(cc), CHAINSYM_CC_TIMEOUT="soon"),
             cwd=tmp_path)
    assert r.returncode == 4
    assert "CHAINSYM_CC_TIMEOUT must be a positive number of seconds" in _one_line(r.stderr)


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().split(") ")[-1][:1] != "Z"
    except OSError:
        return False


def test_compiler_time_limit_scales_with_the_source(tmp_path, monkeypatch):
    from chainsym.artifacts import compiler
    monkeypatch.delenv("CHAINSYM_CC_TIMEOUT", raising=False)
    (tmp_path / "small.c").write_text("x" * 1024)
    (tmp_path / "big.c").write_text("x" * 1024 * 1000)
    small = compiler.timeout_for(["small.c"], str(tmp_path))
    big = compiler.timeout_for(["big.c"], str(tmp_path))
    assert small == pytest.approx(compiler.TIMEOUT_BASE_S + compiler.TIMEOUT_PER_KB_S)
    assert big == pytest.approx(compiler.TIMEOUT_BASE_S + 1000 * compiler.TIMEOUT_PER_KB_S)
    monkeypatch.setenv("CHAINSYM_CC_TIMEOUT", "42.5")
    assert compiler.timeout_for(["big.c"], str(tmp_path)) == 42.5
    for bad in ("0", "-3", "nan", "inf", "ten"):
        monkeypatch.setenv("CHAINSYM_CC_TIMEOUT", bad)
        with pytest.raises(BuildError, match="CHAINSYM_CC_TIMEOUT must be a positive"):
            compiler.timeout_for(["big.c"], str(tmp_path))


def _truncate_lib(path: Path) -> None:
    lib = path / "libchainsym.so"
    lib.write_bytes(lib.read_bytes()[:4096])


def _truncate_vm(path: Path) -> None:
    f = path / "functions.casadi"
    f.write_bytes(f.read_bytes()[: f.stat().st_size // 2])


@pytest.mark.parametrize("backend, damage", [("vm", _truncate_vm),
                                             ("compiled", _truncate_lib)])
def test_published_entry_that_does_not_load_is_rebuilt_once(build, chained4_spec, tmp_path,
                                                            monkeypatch, capsys, backend,
                                                            damage):
    """An entry whose checksums match broken files (as a build that was not verified could
    publish) is not a cache hit: it is rebuilt, and the CLI says so."""
    root = tmp_path / "gen"
    path = _clone(build(chained4_spec, backend), root)
    damage(path)
    _resign(path)
    key = json.loads((path / "manifest.json").read_text())["key"]
    assert validate(path, key) is not None                # the checksums alone trust it
    monkeypatch.setenv("CHAINSYM_GENERATED", str(root))
    status = cli.main(["generate", str(CHAINED4), "--backend", backend])
    out, err = capsys.readouterr()
    assert status == 0, err
    assert "built in" in out and "cache hit" not in out
    warning = err.strip().splitlines()
    assert len(warning) == 1 and warning[0].startswith(f"warning: the cached entry {path} "
                                                       "did not load (")
    assert warning[0].endswith("rebuilt it")
    assert verify(path, validate(path, key)) is None
    art = generate(chained4_spec, backend=backend, root=root)
    assert art.hit and art.note is None and art.path == path
    assert _leftovers(root) == []


@pytest.mark.parametrize("backend, damage", [("vm", _truncate_vm),
                                             ("compiled", _truncate_lib)])
def test_engine_reports_a_damaged_entry_as_a_build_error(build, chained4_spec, tmp_path,
                                                         backend, damage):
    from chainsym.runtime.engine import CompiledEngine, load_functions
    base = build(chained4_spec, backend)
    path = _clone(base, tmp_path / "gen")
    damage(path)
    art = Artifact(path, base.manifest, True)
    with pytest.raises(BuildError, match=f"the cache entry {path} is damaged") as exc:
        if backend == "vm":
            load_functions(art)
        else:
            L = base.manifest.layout("kinematic")
            from chainsym.runtime.simulate import _empty_graph
            import numpy as np
            CompiledEngine(art, "kinematic", L, _empty_graph(), np.zeros((0, L.nc)),
                           np.zeros(L.ng), 0.01)
    assert "generate" in str(exc.value) and "--force" in str(exc.value)
    assert "\n" not in str(exc.value)


# ---- file-system faults under the cache root ---------------------------------------------
def _raise_for(path_part: str, err: int, real):
    def fake(self, *args, **kwargs):
        if path_part in str(self):
            raise OSError(err, os.strerror(err), str(self))
        return real(self, *args, **kwargs)
    return fake


FAULTS = {
    "read-only root": ("mkdir", "gen", errno.EROFS,
                       "chainsym: build error: cache root {root} is not writable (read-only "
                       "file system)"),
    "full disk": ("write_text", "manifest.json.part", errno.ENOSPC,
                  "chainsym: build error: no space left on device while writing {root}/"),
    "file size limit": ("write_text", "manifest.json.part", errno.EFBIG,
                        "chainsym: build error: file size limit reached while writing {root}/"),
}


@pytest.mark.parametrize("fault", sorted(FAULTS))
def test_cache_write_failure_is_a_one_line_build_error(fault, tmp_path, monkeypatch, capsys):
    method, part, err, start = FAULTS[fault]
    root = tmp_path / "gen"
    if method == "mkdir":
        root.mkdir()                      # exists, but nothing can be created in it
        part = str(root / "chained4")
    monkeypatch.setenv("CHAINSYM_GENERATED", str(root))
    with monkeypatch.context() as m:
        m.setattr(Path, method, _raise_for(part, err, getattr(Path, method)))
        status = cli.main(["generate", str(CHAINED4), "--backend", "vm"])
    _, stderr = capsys.readouterr()
    assert status == 4, stderr
    line = _one_line(stderr)
    assert line.startswith(start.format(root=root)), line
    assert "fix:" in line
    assert _published(root, "chained4") == [] and _leftovers(root) == []
    status = cli.main(["generate", str(CHAINED4), "--backend", "vm"])
    out, stderr = capsys.readouterr()
    assert status == 0 and "built in" in out, stderr


@pytest.mark.slow
def test_cache_root_that_is_a_file(tmp_path):
    blocker = tmp_path / "blocker"
    blocker.write_text("user data\n")
    for gen in (blocker, blocker / "sub"):
        r = _cli("generate", str(CHAINED4), "--backend", "vm", env=_env(gen), cwd=tmp_path)
        assert r.returncode == 4, (r.stdout, r.stderr)
        assert _one_line(r.stderr).startswith(f"chainsym: build error: {blocker} is a file, "
                                              "not a folder")
    r = _cli("prune", env=_env(blocker), cwd=tmp_path)
    assert r.returncode == 5
    assert _one_line(r.stderr).startswith(f"chainsym: output error: {blocker} is a file")
    assert blocker.read_text() == "user data\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["blocker"]


def test_prune_on_a_read_only_root_is_an_output_error(build, chained4_spec, tmp_path,
                                                      monkeypatch, capsys):
    root = tmp_path / "gen"
    entry = _clone(build(chained4_spec, "vm"), root)
    names.tag_root(root)
    stale = entry.parent / "0123456789ab"
    shutil.copytree(entry, stale)
    man = json.loads((stale / "manifest.json").read_text())
    man["builder"] = "an older chainsym"
    man["manifest_sha256"] = manifest.digest(man)
    (stale / "manifest.json").write_text(json.dumps(man))
    before = _tree(root)

    def rename(src, dst):
        raise OSError(errno.EROFS, os.strerror(errno.EROFS), str(src))
    with monkeypatch.context() as m:
        m.setattr(cache.os, "rename", rename)
        status = cli.main(["prune", "--root", str(root)])
    _, err = capsys.readouterr()
    assert status == 5, err
    line = _one_line(err)
    assert line.startswith(f"chainsym: output error: cache root {root} is not writable "
                           "(read-only file system)"), line
    assert "fix:" in line
    assert _tree(root) == before
    assert cli.main(["prune", "--root", str(root)]) == 0
    assert not stale.exists() and entry.is_dir()


def test_link_or_file_at_an_entry_path(build, chained4_spec, tmp_path):
    """A symbolic link at an entry path is never trusted: it is replaced by a real entry
    (the link is removed, never what it points to). A file there is refused."""
    base = build(chained4_spec, "vm")
    root = tmp_path / "gen"
    final = root / chained4_spec.name / base.path.name
    final.parent.mkdir(parents=True)
    final.symlink_to(tmp_path / "nowhere")                          # dangling
    art = generate(chained4_spec, backend="vm", root=root)
    assert not art.hit and final.is_dir() and not final.is_symlink()
    assert generate(chained4_spec, backend="vm", root=root).hit
    assert not (tmp_path / "nowhere").exists()

    elsewhere = tmp_path / "copy"                                   # a valid entry, linked
    shutil.copytree(base.path, elsewhere)
    shutil.rmtree(final)
    final.symlink_to(elsewhere)
    before = _tree(elsewhere)
    art = generate(chained4_spec, backend="vm", root=root)
    assert not art.hit and final.is_dir() and not final.is_symlink()
    assert _tree(elsewhere) == before

    shutil.rmtree(final)
    final.write_text("user data\n")
    r = _cli("generate", str(CHAINED4), "--backend", "vm", env=_env(root), cwd=tmp_path)
    assert r.returncode == 4
    line = _one_line(r.stderr)
    assert f"{final} is a file, not a cache entry folder" in line and "fix:" in line
    assert final.read_text() == "user data\n" and _leftovers(root) == []


# ---- a broken environment ---------------------------------------------------------------
@pytest.fixture
def shadowed_casadi(tmp_path) -> str:
    shadow = tmp_path / "shadow" / "casadi"
    shadow.mkdir(parents=True)
    (shadow / "__init__.py").write_text(
        'raise ImportError("libcasadi.so: cannot open shared object file\\n'
        + "\\n".join(f"detail {i}" for i in range(20)) + '")\n')
    return os.pathsep.join([str(shadow.parent), WORKTREE])


def test_broken_casadi_is_a_one_line_build_error(shadowed_casadi, gen_root, paper_spec, build,
                                                 tmp_path):
    build(paper_spec)
    root = tmp_path / "gen"
    env = _env(root, PYTHONPATH=shadowed_casadi)
    r = _cli("generate", str(CHAINED4), "--backend", "vm", env=env, cwd=tmp_path)
    assert r.returncode == 4, (r.stdout, r.stderr)
    line = _one_line(r.stderr)
    assert line.startswith("chainsym: build error: CasADi cannot be imported")
    assert "libcasadi.so: cannot open shared object file" in line and "detail" not in line
    assert "shadow" in line and "fix:" in line
    assert _published(root, "chained4") == [] and _leftovers(root) == []
    # a cached compiled artifact: simulate still cannot load it without CasADi
    out = tmp_path / "res"
    r = _cli("simulate", str(PAPER), "--t-final", "0.1", "--no-plots", "--quiet", "--out",
             str(out), env=_env(gen_root, PYTHONPATH=shadowed_casadi), cwd=tmp_path)
    assert r.returncode == 4, (r.stdout, r.stderr)
    assert "CasADi cannot be imported" in _one_line(r.stderr) and not out.exists()


def test_doctor_reports_a_broken_environment_without_crashing(shadowed_casadi, tmp_path):
    r = _cli("doctor", env=_env(tmp_path / "gen", PYTHONPATH=shadowed_casadi), cwd=tmp_path)
    assert r.returncode == 4, (r.stdout, r.stderr)
    assert "Traceback" not in r.stderr and r.stderr == ""
    assert "casadi BROKEN: ImportError: libcasadi.so" in r.stdout
    assert "sympy " in r.stdout and "compiler: " in r.stdout and "cores:" in r.stdout
    r = _cli("doctor", env=_env(tmp_path / "gen", CC="chainsym-no-such-cc"), cwd=tmp_path)
    assert r.returncode == 4 and "Traceback" not in r.stderr
    assert "compiler: MISSING" in r.stdout and "cores:" in r.stdout
