"""What chainsym may destroy: results folders it wrote and nothing else; signals, killed
writers and limits around writing results.

Each test checks the exit status, the one-line message, that the user's files are untouched
and that nothing is left behind, then that a normal run works again. The CLI runs in-process
where a monkeypatched function suffices, and in a subprocess when a real signal or SIGKILL
must end the process.
"""

from __future__ import annotations

import errno
import json
import os
import re
import signal
import stat
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from chainsym import cli, fileio
from chainsym.errors import Interruption, SpecError
from chainsym.report import results
from chainsym.runtime import simulate as simmod
from chainsym.runtime.signals import SignalLatch
from conftest import PAPER, ROOT, complete_results
from conftest import one_line as _one_line

SIM = ["--t-final", "0.5", "--no-plots", "--quiet"]
PY = sys.executable


def _hidden(parent: Path) -> list[str]:
    return sorted(p.name for p in parent.iterdir() if p.name.startswith("."))


def _snapshot(root: Path) -> dict[str, bytes | str]:
    """Every entry below root: file contents, link targets, kinds of special files."""
    out = {}
    for p in sorted(root.rglob("*")):
        rel = str(p.relative_to(root))
        if p.is_symlink():
            out[rel] = "-> " + os.readlink(p)
        elif p.is_file():
            out[rel] = p.read_bytes()
        else:
            out[rel] = stat.filemode(p.lstat().st_mode)
    return out




def _run(*args) -> tuple[int, str]:
    import io
    from contextlib import redirect_stderr, redirect_stdout
    err = io.StringIO()
    with redirect_stderr(err), redirect_stdout(io.StringIO()):
        status = cli.main(list(args))
    return status, err.getvalue()


def _simulate(out, *extra) -> tuple[int, str]:
    return _run("simulate", str(PAPER), *SIM, *extra, "--out", str(out))


# ---- --out: only results folders are replaced --------------------------------------------
def test_out_refuses_a_folder_that_is_not_a_results_folder(work):
    proj = work / "proj"
    (proj / "src").mkdir(parents=True)
    (proj / "src" / "main.c").write_text("int main(void) { return 0; }\n")
    (proj / "summary.json").write_text('{"mine": true}\n')     # not a chainsym summary
    before = _snapshot(proj)
    status, err = _simulate(proj)
    assert status == 5, err
    line = _one_line(err)
    assert line.startswith(f"chainsym: output error: cannot write results to {proj}: {proj} "
                           "exists and is not a chainsym results folder"), line
    assert "fix:" in line
    assert _snapshot(proj) == before
    assert sorted(os.listdir(work)) == ["proj"]
    # a new folder next to it works
    assert _simulate(work / "res")[0] == 0
    complete_results(work / "res")
    assert _snapshot(proj) == before


@pytest.mark.parametrize("kind", ["marker", "old summary", "empty"])
def test_out_replaces_results_folders(work, kind):
    out = work / "res"
    if kind == "marker":
        assert _simulate(out)[0] == 0
        (out / "extra.txt").write_text("written by hand into a results folder\n")
    else:
        out.mkdir()
        if kind == "old summary":          # written before the marker file existed
            (out / "summary.json").write_text(json.dumps(
                {"spec_hash": "ab" * 32, "law": "kinematic", "complete": True}))
            (out / "trajectory.npz").write_bytes(b"old")
    status, err = _simulate(out)
    assert status == 0, err
    complete_results(out)
    assert not (out / "extra.txt").exists()
    assert _hidden(work) == []


def test_out_refuses_a_symlink_and_the_current_folder(work):
    real = work / "real"
    assert _simulate(real)[0] == 0
    (work / "link").symlink_to(real)
    before = _snapshot(work)
    for out, why in ((work / "link", "is a symbolic link"),
                     (Path("."), "it is the current folder or one of its parents"),
                     (Path(".."), "it is the current folder or one of its parents"),
                     (work.parent, "it is the current folder or one of its parents")):
        status, err = _simulate(out)
        assert status == 5, (out, err)
        line = _one_line(err)
        assert line.startswith(f"chainsym: output error: cannot write results to {out}: ")
        assert why in line and "fix:" in line, line
    assert _snapshot(work) == before and _hidden(work) == []


def test_a_foreign_folder_arriving_during_the_write_is_not_replaced(work, monkeypatch):
    """Between the check before the run and the rename, someone creates a project folder
    at --out: it is refused then too, and left as it was."""
    out = work / "res"
    real = results.np.savez_compressed

    def savez(fh, **arrays):
        (out / "src").mkdir(parents=True)
        (out / "src" / "main.c").write_text("mine\n")
        return real(fh, **arrays)
    monkeypatch.setattr(results.np, "savez_compressed", savez)
    status, err = _simulate(out)
    assert status == 5, err
    assert "is not a chainsym results folder" in _one_line(err)
    assert sorted(os.listdir(out)) == ["src"] and os.listdir(out / "src") == ["main.c"]
    assert (out / "src" / "main.c").read_text() == "mine\n"
    assert _hidden(work) == []


def test_long_out_name_and_its_temporary_names(work):
    out = work / ("r" * 250)
    for _ in range(2):                          # created, then replaced
        status, err = _simulate(out)
        assert status == 0, err
        complete_results(out)
    assert sorted(p.name for p in work.iterdir()) == [out.name]
    for kind in ("tmp", "old"):
        name = fileio.temp_sibling(work / ("x" * 255), kind).name
        assert len(name.encode()) <= 255 and fileio.LEFTOVER_RE.match(name)


# ---- the swap, and what killed writers leave --------------------------------------------
@pytest.mark.skipif(fileio._exchange is None, reason="no renameat2 in this C library")
def test_previous_folder_is_swapped_in_one_step(work, monkeypatch):
    out = work / "res"
    assert _simulate(out)[0] == 0
    calls, renames = [], []
    real_exchange, real_rename = fileio._exchange, os.rename

    def exchange(a, b):
        calls.append((Path(a).name, Path(b).name))
        assert Path(b).is_dir()                 # the results folder exists at every moment
        real_exchange(a, b)

    def rename(src, dst):
        if Path(src) == out:
            renames.append(dst)                 # the previous folder moved aside: no
        return real_rename(src, dst)
    monkeypatch.setattr(fileio, "_exchange", exchange)
    monkeypatch.setattr(results.os, "rename", rename)
    assert _simulate(out)[0] == 0
    assert len(calls) == 1 and calls[0][1] == "res" and renames == []
    complete_results(out)
    assert _hidden(work) == []


def test_unsupported_exchange_falls_back_to_two_renames(work, monkeypatch):
    out = work / "res"
    assert _simulate(out)[0] == 0

    def exchange(a, b):
        raise OSError(errno.EINVAL, os.strerror(errno.EINVAL))
    monkeypatch.setattr(fileio, "_exchange", exchange)
    assert _simulate(out)[0] == 0
    complete_results(out)
    assert fileio._exchange is None and _hidden(work) == []


def _dead_pid() -> int:
    p = subprocess.run([PY, "-c", "import os; print(os.getpid())"], capture_output=True,
                       text=True, check=True)
    return int(p.stdout)


KILLED_WRITER = textwrap.dedent("""
    import os, signal, sys
    from pathlib import Path
    from chainsym import cli
    from chainsym import fileio
    from chainsym.report import results
    where = sys.argv[1]
    if where == "between renames":             # the two-step replacement, killed midway
        fileio._exchange = None
        real = os.rename
        def rename(src, dst):
            real(src, dst)
            if ".old-" in Path(dst).name:
                os.kill(os.getpid(), signal.SIGKILL)
        results.os.rename = rename
    else:                                      # killed while trajectory.npz is written
        def savez(fh, **arrays):
            fh.write(b"PK half")
            fh.flush()
            os.kill(os.getpid(), signal.SIGKILL)
        results.np.savez_compressed = savez
    sys.exit(cli.main(sys.argv[2:]))
""")


@pytest.mark.parametrize("where", ["between renames", "in the write"])
def test_sigkill_leftovers_are_cleaned_and_no_run_is_lost(work, where):
    out = work / "res"
    assert _simulate(out)[0] == 0
    first = (out / "trajectory.npz").read_bytes()
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), str(ROOT / "tests")]))
    r = subprocess.run([PY, "-c", KILLED_WRITER, where, "simulate", str(PAPER), *SIM,
                        "--out", str(out)], env=env, cwd=work, capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == -signal.SIGKILL, r.stderr
    left = _hidden(work)
    if where == "between renames":      # the previous folder set aside, the new one finished
        assert not out.exists()
        assert [n[:9] for n in left] == [".res.old-", ".res.tmp-"], left
        newer = (work / left[1] / "summary.json").read_text()
    else:                               # the previous folder in place, the new one half-written
        assert [n[:9] for n in left] == [".res.tmp-"], left
        newer = (out / "summary.json").read_text()
    removed = results.clean_leftovers(out)
    assert len(removed) == 1 and _hidden(work) == []
    # the newest finished run is in place: never a run lost without a replacement
    assert (out / "summary.json").read_text() == newer
    if where == "in the write":
        assert (out / "trajectory.npz").read_bytes() == first
    complete_results(out)
    # and the next run replaces it as usual
    assert _simulate(out)[0] == 0
    complete_results(out)
    assert _hidden(work) == []


@pytest.mark.slow
def test_set_aside_previous_run_is_restored_when_the_next_write_fails(work, monkeypatch):
    out = work / "res"
    assert _simulate(out)[0] == 0
    summary = (out / "summary.json").read_text()
    aside = work / f".res.old-{_dead_pid()}-0123abcd"
    os.rename(out, aside)
    junk = work / f".res.tmp-{_dead_pid()}-89abcdef"
    junk.mkdir()
    (junk / "trajectory.npz").write_bytes(b"PK half")
    mine = work / f".res.tmp-{os.getpid()}-fedcba98"        # a live writer's: kept
    mine.mkdir()

    def savez(fh, **arrays):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    monkeypatch.setattr(results.np, "savez_compressed", savez)
    status, err = _simulate(out)
    assert status == 5 and "No space left on device" in _one_line(err)
    assert (out / "summary.json").read_text() == summary        # the previous run is back
    assert _hidden(work) == [mine.name]
    mine.rmdir()
    monkeypatch.undo()
    assert _simulate(out)[0] == 0
    complete_results(out)


def test_set_aside_folder_of_a_missing_sibling_is_kept(work):
    """A dead writer's set-aside folder of another results folder that no longer exists may
    be the only copy of that run: a write next to it leaves it alone."""
    other = work / f".other.old-{_dead_pid()}-0123abcd"
    other.mkdir()
    (other / results.MARKER).write_text("")
    assert _simulate(work / "res")[0] == 0
    assert other.is_dir()


# ---- signals while the results are written ----------------------------------------------
@pytest.mark.parametrize("sig, status", [(signal.SIGINT, 130), pytest.param(signal.SIGTERM, 143, marks=pytest.mark.slow)])
def test_signal_during_the_write_saves_the_run_then_exits(work, monkeypatch, sig, status):
    out = work / "res"
    real = results.np.savez_compressed

    def savez(fh, **arrays):
        os.kill(os.getpid(), sig)
        os.kill(os.getpid(), sig)              # a second Ctrl-C too
        return real(fh, **arrays)
    monkeypatch.setattr(results.np, "savez_compressed", savez)
    # as in a foreground run (a suite started in the background has SIGINT ignored)
    prev = signal.signal(signal.SIGINT, signal.default_int_handler)
    old = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        code, err = _simulate(out)
    finally:
        now = {s: signal.getsignal(s) for s in old}
        signal.signal(signal.SIGINT, prev)
    assert code == status, err
    line = _one_line(err)
    assert line == (f"chainsym: interrupted: {sig.name} arrived at the end of the run; the "
                    f"complete results were saved in {out} first"), line
    complete_results(out)
    assert _hidden(work) == []
    assert now == old                                             # handlers restored


SLOW_WRITE = textwrap.dedent("""
    import sys, time
    from chainsym import cli
    from chainsym.report import results
    real = results.np.savez_compressed
    def savez(fh, **arrays):
        print("WRITING", flush=True)
        time.sleep(1.5)
        return real(fh, **arrays)
    results.np.savez_compressed = savez
    sys.exit(cli.main(sys.argv[1:]))
""")


@pytest.mark.parametrize("sig, status", [pytest.param(signal.SIGTERM, 143, marks=pytest.mark.slow), (signal.SIGINT, 130)])
def test_real_signal_during_the_write_of_a_previous_folder(work, gen_root, sig, status):
    """A real signal from another process, while the results replacing a previous run are
    written: the new run is saved in full, nothing hidden is left."""
    out = work / "res"
    assert _simulate(out)[0] == 0
    env = dict(os.environ, CHAINSYM_GENERATED=str(gen_root),
               PYTHONPATH=os.pathsep.join([str(ROOT), str(ROOT / "tests")]))
    proc = subprocess.Popen([PY, "-c", SLOW_WRITE, "simulate", str(PAPER), "--t-final", "1",
                             "--quiet", "--no-plots", "--out", str(out)], cwd=work, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    assert proc.stdout.readline().strip() == "WRITING"
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == status, err
    assert f"{sig.name} arrived at the end of the run" in _one_line(err)
    assert complete_results(out)["t_final"] == 1.0
    assert _hidden(work) == []


def test_write_results_alone_delivers_a_held_signal_after_the_write(tmp_path, monkeypatch):
    out = tmp_path / "res"
    real = results.np.savez_compressed

    def savez(fh, **arrays):
        os.kill(os.getpid(), signal.SIGINT)
        return real(fh, **arrays)
    monkeypatch.setattr(results.np, "savez_compressed", savez)
    data = {"t": np.zeros(2), "x": np.zeros((2, 1, 3)), "xd": np.zeros((2, 3))}
    prev = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with pytest.raises(KeyboardInterrupt):
            results.write_results(out, data, {"complete": True})
    finally:
        signal.signal(signal.SIGINT, prev)
    assert (out / "trajectory.npz").is_file() and _hidden(tmp_path) == []


# ---- signals during long phases -------------------------------------------------------------
ANNOUNCE = textwrap.dedent("""
    import sys
    from chainsym import cli
    from chainsym.runtime import simulate as s
    real = s.make_engine
    def make_engine(artifact, law, L, graph, *a, **k):
        eng = real(artifact, law, L, graph, *a, **k)
        run = eng.run
        state = {"calls": 0}
        def announced(step0, nsteps, *arrays):
            state["calls"] += 1
            if state["calls"] == 4 and nsteps:
                print("PREPASS" if graph.m == 0 else "LOOP", flush=True)
            return run(step0, nsteps, *arrays)
        eng.run = announced
        return eng
    s.make_engine = make_engine
    sys.exit(cli.main(sys.argv[1:]))
""")


def _signal_at(phase: str, sig, args, cwd: Path, gen_root: Path):
    env = dict(os.environ, CHAINSYM_GENERATED=str(gen_root),
               PYTHONPATH=os.pathsep.join([str(ROOT), str(ROOT / "tests")]))
    proc = subprocess.Popen([PY, "-c", ANNOUNCE, *args], cwd=cwd, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            # a suite started in the background inherits SIGINT ignored
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        for line in proc.stdout:
            if line.strip() == phase:
                break
        else:
            pytest.fail(f"never reached {phase}: {proc.communicate()}")
        time.sleep(0.5)
        t0 = time.monotonic()
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=60)
        return proc.returncode, out, err, time.monotonic() - t0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_sigint_during_the_leader_pre_pass_stops_within_a_second(work, gen_root):
    out = work / "res"
    status, _, err, secs = _signal_at("PREPASS", signal.SIGINT,
                                      ["simulate", str(PAPER), "--t-final", "1e6",
                                       "--record-every", "1000000", "--quiet", "--out",
                                       str(out)], work, gen_root)
    assert status == 130, err
    line = _one_line(err)
    assert re.match(r"chainsym: interrupted: interrupted by SIGINT during the leader pre-pass "
                    r"of delta: auto, at t = [0-9.e+]+ s of 1e\+06 s; nothing was written",
                    line), line
    assert float(re.search(r"at t = ([0-9.e+]+) s", line).group(1)) > 0
    assert secs < 3.0, secs
    assert not out.exists() and _hidden(work) == []


@pytest.mark.parametrize("sig, status", [(signal.SIGINT, 130), pytest.param(signal.SIGTERM, 143, marks=pytest.mark.slow)])
def test_signal_in_the_main_loop_keeps_the_state_reached(work, gen_root, sig, status):
    spec = work / "paper.yaml"
    spec.write_text(PAPER.read_text().replace("delta: auto", "delta: [1.0, 1.5, 1.5]"))
    out = work / "res"
    code, _, err, secs = _signal_at("LOOP", sig, ["simulate", str(spec), "--t-final", "1e6",
                                                  "--record-every", "1000000000", "--quiet",
                                                  "--no-plots", "--out", str(out)],
                                    work, gen_root)
    assert code == status, err
    line = _one_line(err)
    m = re.search(rf"interrupted by {sig.name} at t = ([0-9.e+]+) s; partial results saved",
                  line)
    assert m, line
    assert secs < 3.0, secs
    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"] is False and summary["reason"].endswith(f"{m.group(1)} s")
    with np.load(out / "trajectory.npz") as data:
        # the sample at t = 0 and the state at the step reached (no sample in between)
        assert data["t"].size == 2 and data["t"][-1] > 0
        assert data["t"][-1] == pytest.approx(summary["t_reached"])
        assert f"{data['t'][-1]:.6g}" == m.group(1)
        assert summary["steps"] == round(data["t"][-1] / 1e-3)
        assert np.all(np.isfinite(data["x"])) and np.any(data["x"][1] != data["x"][0])
    assert _hidden(work) == []


def test_chunked_pre_pass_gives_the_one_call_bound(paper_spec, build):
    art = build(paper_spec)
    law = "kinematic"
    L = art.manifest.layout(law)
    glob = np.zeros(L.ng)
    glob[0], glob[1] = paper_spec.controller.decay, paper_spec.controller.floor
    steps, dt = 300_000, 1e-3
    eng = simmod.make_engine(art, law, L, simmod._empty_graph(), np.zeros((0, L.nc)), glob, dt)
    mx = np.zeros(L.n)
    eng.run(0, steps, np.zeros((0, L.ns)), np.array(paper_spec.leader.init, dtype=float),
            np.zeros((0, L.nout)), np.zeros(2 * L.n), mx)
    chunked = simmod.leader_velocity_bound(art, law, L, paper_spec, steps, dt, glob)
    np.testing.assert_array_equal(chunked, mx)


def test_pacer_aims_at_the_call_time():
    pace = simmod._Pacer(100, seconds=0.2)
    pace.update(100, 0.001)                    # fast: grows, at most 8-fold per call
    assert pace.n == 800
    for _ in range(5):
        pace.update(pace.n, pace.n * 1e-5)     # 10 us a step
    assert pace.n == 20_000
    pace.update(20_000, 2.0)                   # slowed down: shrinks at once
    assert pace.n == 2000


def test_signal_latch_nests_and_restores():
    before = signal.getsignal(signal.SIGTERM)
    assert before != signal.SIG_IGN
    with SignalLatch() as outer:
        with SignalLatch() as inner:
            os.kill(os.getpid(), signal.SIGTERM)
            assert inner.pending == "SIGTERM"
        assert outer.take() == "SIGTERM" and outer.pending is None
    assert signal.getsignal(signal.SIGTERM) == before
    # an ignored signal stays ignored
    prev = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        with SignalLatch() as latch:
            assert signal.getsignal(signal.SIGINT) == signal.SIG_IGN
            os.kill(os.getpid(), signal.SIGINT)
            assert latch.pending is None
    finally:
        signal.signal(signal.SIGINT, prev)


# ---- limits of the overrides -------------------------------------------------------------
@pytest.mark.parametrize("args, flag, words", [
    (["--t-final", "1e8"], "--t-final", "steps (more than 2e+09)"),
    (["--t-final", "1e12", "--dt", "1e-9"], "--t-final", "steps (more than 2e+09)"),
    (["--dt", "1e-12"], "--dt", "steps (more than 2e+09)"),
    (["--t-final", "1e6", "--record-every", "1"], "--record-every", "GiB of memory"),
    (["--t-final", "2e5"], "--t-final", "GiB of memory"),
])
def test_overrides_pass_the_spec_limits(tmp_path, monkeypatch, args, flag, words):
    gen = tmp_path / "gen"
    monkeypatch.setenv("CHAINSYM_GENERATED", str(gen))
    monkeypatch.chdir(tmp_path)
    status, err = _run("simulate", str(PAPER), *args, "--out", "res")
    assert status == 2, err
    line = _one_line(err)
    assert line.startswith(f"chainsym: spec error: {flag}: ") and words in line, line
    assert "fix:" in line
    assert sorted(os.listdir(tmp_path)) == []           # nothing built, nothing written


def test_with_simulation_has_the_same_limits(paper_spec):
    with pytest.raises(SpecError) as exc:
        paper_spec.with_simulation(t_final=1e8)
    assert exc.value.path == "simulation.dt" and "steps" in str(exc.value)
    with pytest.raises(SpecError) as exc:
        paper_spec.with_simulation(t_final=1e6, record_every=1)
    assert exc.value.path == "simulation.record_every" and "GiB" in str(exc.value)
    assert paper_spec.with_simulation(t_final=1e6, record_every=1000).simulation.steps == 10 ** 9


def test_memory_error_allocating_the_record_is_one_line(work, monkeypatch):
    real = np.zeros

    def zeros(shape, *a, **k):
        if isinstance(shape, tuple) and len(shape) == 3:
            raise MemoryError("Unable to allocate")
        return real(shape, *a, **k)
    monkeypatch.setattr(simmod.np, "zeros", zeros)
    status, err = _simulate(work / "res")
    assert status == 3, err
    line = _one_line(err)
    assert line.startswith("chainsym: simulation error: cannot allocate the recorded data")
    assert "--record-every" in line and not (work / "res").exists()


def test_memory_error_in_the_plots_is_one_line_and_keeps_the_previous_run(work, monkeypatch):
    out = work / "res"
    assert _simulate(out)[0] == 0
    before = _snapshot(out)
    import chainsym.report.plots as plots

    def write_plots(*a, **k):
        raise MemoryError
    monkeypatch.setattr(plots, "write_plots", write_plots)
    status, err = _run("simulate", str(PAPER), "--t-final", "0.5", "--quiet", "--out", str(out))
    assert status == 5, err
    line = _one_line(err)
    assert line.startswith(f"chainsym: output error: cannot write results to {out}: not "
                           "enough memory") and "--no-plots" in line, line
    assert _snapshot(out) == before and _hidden(work) == []


@pytest.mark.slow
def test_record_size_estimate_covers_the_measured_peak(paper_spec, build, tmp_path):
    """The estimate is not below what simulate and write_results really allocate (numpy's
    allocations, traced)."""
    import tracemalloc
    from chainsym.model.limits import run_memory
    for law in ("kinematic", "robust"):
        spec = paper_spec.with_simulation(t_final=20.0, record_every=1)
        art = build(spec)
        tracemalloc.start()
        try:
            res = simmod.simulate(spec, law, artifact=art)
            results.write_results(tmp_path / law, res.data, res.summary)
            _, peak = tracemalloc.get_traced_memory()
        finally:
            tracemalloc.stop()
        recorded = sum(v.nbytes for v in res.data.values())
        assert peak > recorded                              # the measurement sees them
        assert run_memory(spec.simulation.steps, 1, spec.model, spec.m) >= peak, (law, peak)


# ---- --threads ---------------------------------------------------------------------------
def test_threads_beyond_the_maximum_are_refused(work):
    top = simmod.max_threads()
    assert top == len(os.sched_getaffinity(0)) * simmod.THREADS_PER_CORE
    for value in ("70000", "50000", "4294967296", str(top + 1)):
        status, err = _simulate(work / "res", "--threads", value)
        assert status == 2, (value, err)
        line = _one_line(err)
        assert line.startswith(f"chainsym: spec error: --threads: at most {top} "), line
        assert f"got {value}" in line and "fix:" in line
        assert not (work / "res").exists()
    status, err = _simulate(work / "res", "--threads", str(top))
    assert status == 0, err
    assert complete_results(work / "res")["threads"] == top
    with pytest.raises(SpecError):
        simmod.simulate(None, "kinematic", threads=top + 1)


# ---- latex -o ----------------------------------------------------------------------------
@pytest.fixture
def latex_spec(monkeypatch, tmp_path):
    """latex without the derivation (it is tested elsewhere): a fixed document."""
    import chainsym.report.latex as latex
    import chainsym.derivation.derive as derive

    class D:
        checks, errata = [], []

        @staticmethod
        def quantities():
            return {}
    monkeypatch.setattr(derive, "derive", lambda spec, **k: D())
    monkeypatch.setattr(latex, "latex_document", lambda *a, **k: "\\documentclass{article}\n")
    from chainsym.report import latex_readable, latex_spec
    monkeypatch.setattr(latex_spec, "spec_sections", lambda *a, **k: ("", []))
    monkeypatch.setattr(latex_readable, "readable_quantities", lambda d, **k: d.quantities())
    monkeypatch.setattr(latex_readable, "symbol_names", lambda d: {})
    monkeypatch.setattr(latex_readable, "coordinates_note", lambda d: "")
    monkeypatch.chdir(tmp_path)
    return tmp_path


def _latex(out) -> tuple[int, str]:
    return _run("latex", str(PAPER), "-o", str(out))


def test_latex_refuses_special_files(latex_spec):
    d = latex_spec
    os.mkfifo(d / "fifo")
    (d / "folder").mkdir()
    (d / "to-fifo").symlink_to("fifo")
    (d / "dangling").symlink_to("nothing")
    cases = {"fifo": "a FIFO", "folder": "a folder", "to-fifo": "a FIFO",
             "dangling": "a symbolic link to nothing"}
    if os.geteuid() == 0:
        os.mknod(d / "null", stat.S_IFCHR | 0o644, os.makedev(1, 3))
        cases["null"] = "a character device"
    before = _snapshot(d)
    for name, kind in cases.items():
        status, err = _latex(d / name)
        assert status == 5, (name, err)
        line = _one_line(err)
        assert line == (f"chainsym: output error: cannot write {d / name}: it is {kind}, not a "
                        "regular file (fix: give -o a new file or a regular file to replace)")
    assert _snapshot(d) == before
    assert stat.S_ISFIFO(os.lstat(d / "fifo").st_mode)


@pytest.mark.skipif(os.geteuid() != 0, reason="os.mknod of a character device needs root")
def test_latex_leaves_a_character_device_as_it_was(latex_spec):
    dev = latex_spec / "dev-null"
    os.mknod(dev, stat.S_IFCHR | 0o644, os.makedev(1, 3))
    assert _latex(dev)[0] == 5
    st = os.lstat(dev)
    assert stat.S_ISCHR(st.st_mode) and st.st_rdev == os.makedev(1, 3)


def test_latex_writes_regular_files_and_through_links(latex_spec):
    d = latex_spec
    (d / "old.tex").write_text("old\n")
    os.chmod(d / "old.tex", 0o600)
    (d / "link.tex").symlink_to("old.tex")
    long = d / ("t" * 250)
    for out in (d / "new.tex", d / "old.tex", d / "link.tex", long):
        status, err = _latex(out)
        assert status == 0, (out, err)
    assert (d / "new.tex").read_text() == "\\documentclass{article}\n"
    assert os.readlink(d / "link.tex") == "old.tex"           # the link is kept ...
    assert (d / "old.tex").read_text() == "\\documentclass{article}\n"   # ... target written
    assert stat.S_IMODE(os.stat(d / "old.tex").st_mode) == 0o600
    assert long.read_text() == "\\documentclass{article}\n"
    assert _hidden(d) == []


def test_interruption_error_statuses():
    assert Interruption("SIGINT", "x").exit_status == 130
    assert Interruption("SIGTERM", "x").exit_status == 143
