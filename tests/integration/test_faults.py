"""Faults around a run: failing writes, a failing compiler, concurrent runs, stiff steps and
a robot whose B~ is singular in part of the state space.

The suite runs as root, where a read-only folder (chmod 0o500) is still writable; write
failures are therefore simulated by replacing os.rename, numpy.savez_compressed or
Path.write_text inside chainsym.report.results with functions that raise the OSError a
read-only file system (EROFS) or a full disk (ENOSPC) would.
"""

from __future__ import annotations

import errno
import json
import os
import re
import subprocess
import sys
import types
from pathlib import Path

import numpy as np
import pytest

from chainsym import cli, fileio
from chainsym.report import results
from conftest import CHAINED4, PAPER, complete_results
from conftest import cli_env as _env, cli as _cli, one_line as _one_line

SIM = ["--t-final", "0.5", "--no-plots", "--quiet"]


#: summary.json of a previous results folder written before the marker file existed: chainsym
#: replaces such a folder (it has a chainsym run's keys), and keeps it when a write fails
PREVIOUS = {"previous": True, "spec_hash": "0" * 64, "law": "kinematic", "complete": True}


def _previous(out: Path) -> None:
    out.mkdir()
    (out / "summary.json").write_text(json.dumps(PREVIOUS) + "\n")


def _leftovers(out: Path) -> list[str]:
    """Temporary or set-aside siblings of a results folder (.NAME.tmp-*, .NAME.old-*)."""
    return sorted(p.name for p in out.parent.iterdir() if p.name.startswith(f".{out.name}."))




# ---- write failures -----------------------------------------------------------------------------
def _os_with(rename):
    """``fileio.os`` with ``rename`` replaced (every other attribute is the real os)."""
    proxy = types.SimpleNamespace(**{k: getattr(os, k) for k in dir(os) if not k.startswith("__")})
    proxy.rename = rename
    return proxy


def _fail_rename(err: int):
    def rename(src, dst):
        raise OSError(err, os.strerror(err), str(dst))
    return rename


def _fail_savez(err: int):
    def savez(fh, **arrays):
        fh.write(b"PK\x03\x04 half of a zip file")       # a half-written file first
        raise OSError(err, os.strerror(err))
    return savez


def _fail_write_text(err: int):
    real = Path.write_text

    def write_text(self, text, *args, **kwargs):
        if self.name == "summary.json":
            real(self, text[: len(text) // 2], *args, **kwargs)
            raise OSError(err, os.strerror(err), str(self))
        return real(self, text, *args, **kwargs)
    return write_text


FAILURES = {
    "read-only rename": lambda mp, err=errno.EROFS: mp.setattr(fileio, "os",
                                                               _os_with(_fail_rename(err))),
    "full disk in trajectory.npz": lambda mp, err=errno.ENOSPC: mp.setattr(
        results.np, "savez_compressed", _fail_savez(err)),
    "full disk in summary.json": lambda mp, err=errno.ENOSPC: mp.setattr(
        results.Path, "write_text", _fail_write_text(err)),
    "read-only trajectory.npz": lambda mp, err=errno.EROFS: mp.setattr(
        results.np, "savez_compressed", _fail_savez(err)),
}
STRERROR = {"read-only rename": "Read-only file system",
            "full disk in trajectory.npz": "No space left on device",
            "full disk in summary.json": "No space left on device",
            "read-only trajectory.npz": "Read-only file system"}


@pytest.mark.parametrize("previous", [False, True], ids=["fresh", "over-previous"])
@pytest.mark.parametrize("failure", sorted(FAILURES))
def test_write_failure_is_exit_5_and_leaves_nothing(work, monkeypatch, capsys, failure,
                                                    previous):
    out = work / "res"
    if previous:
        _previous(out)
    FAILURES[failure](monkeypatch)
    status = cli.main(["simulate", str(PAPER), *SIM, "--out", str(out)])
    _, err = capsys.readouterr()
    assert status == 5, err
    line = _one_line(err)
    assert line.startswith(f"chainsym: output error: cannot write results to {out}: "
                           f"{STRERROR[failure]}"), line
    assert "fix:" in line and "--out" in line
    assert _leftovers(out) == []
    if previous:     # the previous results are kept, untouched
        assert sorted(p.name for p in out.iterdir()) == ["summary.json"]
        assert json.loads((out / "summary.json").read_text()) == PREVIOUS
    else:
        assert not out.exists()


def test_failure_after_moving_the_previous_folder_puts_it_back(work, monkeypatch, capsys):
    """Without renameat2: the new folder cannot be renamed in after the previous one was
    moved aside: the previous one is renamed back, nothing else remains."""
    out = work / "res"
    _previous(out)
    monkeypatch.setattr(fileio, "_exchange", None)
    real = os.rename

    def rename(src, dst):
        if ".tmp-" in str(src) and not Path(dst).exists():     # the second attempt
            raise OSError(errno.EROFS, os.strerror(errno.EROFS), str(dst))
        return real(src, dst)
    monkeypatch.setattr(fileio, "os", _os_with(rename))
    status = cli.main(["simulate", str(PAPER), *SIM, "--out", str(out)])
    _, err = capsys.readouterr()
    assert status == 5, err
    assert "Read-only file system" in _one_line(err)
    assert json.loads((out / "summary.json").read_text()) == PREVIOUS
    assert _leftovers(out) == []


def test_out_below_a_file_is_exit_5(work, capsys):
    """A real failure, no monkeypatching: --out below a regular file."""
    blocker = work / "blocker"
    blocker.write_text("not a folder\n")
    out = blocker / "res"
    status = cli.main(["simulate", str(PAPER), *SIM, "--out", str(out)])
    _, err = capsys.readouterr()
    assert status == 5, err
    line = _one_line(err)
    assert line.startswith(f"chainsym: output error: cannot write results to {out}: "
                           f"{blocker} is a file, not a folder"), line
    assert "fix:" in line
    # --out naming the file itself
    status = cli.main(["simulate", str(PAPER), *SIM, "--out", str(blocker)])
    _, err = capsys.readouterr()
    assert status == 5, err
    assert f"{blocker} is a file, not a folder" in _one_line(err)
    assert blocker.read_text() == "not a folder\n"
    assert sorted(p.name for p in work.iterdir()) == ["blocker"]


def test_concurrent_writer_between_renames(tmp_path, monkeypatch):
    """Without renameat2, another run puts its folder in place between our two renames: ours
    still lands, the last writer wins, and no folder is left behind."""
    out = tmp_path / "res"
    out.mkdir()
    (out / "who").write_text("previous")
    (out / results.MARKER).write_text("")
    monkeypatch.setattr(fileio, "_exchange", None)
    real = os.rename
    injected = []

    def rename(src, dst):
        if Path(dst).name.startswith(".res.old-") and not injected:
            real(src, dst)                       # ours moved the previous folder aside ...
            other = tmp_path / "other"
            other.mkdir()
            (other / "who").write_text("other")
            (other / results.MARKER).write_text("")
            real(other, out)                     # ... and another writer's came in
            injected.append(True)
            return None
        return real(src, dst)
    monkeypatch.setattr(fileio, "os", _os_with(rename))
    data = {"t": np.zeros(2), "x": np.zeros((2, 1, 3)), "xd": np.zeros((2, 3))}
    results.write_results(out, data, {"complete": True, "t_reached": 0.0})
    assert injected
    assert sorted(p.name for p in out.iterdir()) == [results.MARKER, "summary.json",
                                                      "trajectory.npz"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["res"]


@pytest.mark.slow
def test_two_concurrent_simulate_runs_into_one_folder(gen_root, paper_spec, build, tmp_path):
    build(paper_spec)
    out = tmp_path / "res"
    cmd = [sys.executable, "-m", "chainsym", "simulate", str(PAPER), "--t-final", "1",
           "--quiet", "--out", str(out)]
    procs = [subprocess.Popen(cmd, env=_env(gen_root), cwd=tmp_path, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for _ in range(2)]
    outs = [p.communicate(timeout=300) for p in procs]
    for p, (stdout, stderr) in zip(procs, outs):
        assert p.returncode == 0, stderr
        assert "Traceback" not in stderr
    summary = complete_results(out)
    assert any(f.endswith(".png") for f in summary["files"])
    assert _leftovers(out) == []
    assert sorted(p.name for p in tmp_path.iterdir()) == ["res"]


# ---- a failing compiler -------------------------------------------------------------------------
FAKE_CC = """#!/bin/sh
case " $* " in
  *" --version "*) echo "fakecc 1.0 (chainsym test)"; exit 0;;
  *" -E "*) exit 0;;
esac
echo "fakecc: error: simulated compiler failure" >&2
exit 1
"""


@pytest.fixture
def failing_cc(tmp_path) -> Path:
    cc = tmp_path / "fakecc"
    cc.write_text(FAKE_CC)
    cc.chmod(0o755)
    return cc


@pytest.mark.slow
def test_failing_compiler_is_exit_4_with_the_kept_source(tmp_path, failing_cc):
    gen = tmp_path / "gen"
    env = _env(gen, CC=str(failing_cc))
    r = _cli("generate", str(CHAINED4), env=env, cwd=tmp_path)
    assert r.returncode == 4, (r.stdout, r.stderr)
    line = _one_line(r.stderr)
    assert line.startswith("chainsym: build error: compiling the generated C failed (exit 1)")
    assert "fakecc: error: simulated compiler failure" in line
    m = re.search(r"source kept in (\S+?)[;) ]", line)
    assert m, line
    kept = Path(m.group(1))
    assert kept.is_dir() and (kept / "chainsym_gen.c").is_file() and kept.parent.parent == gen
    assert "fix:" in line and "--debug" in line and "--backend vm" in line
    # no artifact was published under its key
    assert not [p for p in (gen / "chained4").iterdir() if not p.name.startswith(".")]

    r = _cli("--debug", "generate", str(CHAINED4), env=env, cwd=tmp_path)
    assert r.returncode == 4
    assert f"command: {failing_cc}" in r.stderr and " -c chainsym_gen.c " in r.stderr
    assert "compiler output (tail):\nfakecc: error: simulated compiler failure" in r.stderr
    assert "Traceback" in r.stderr                 # --debug shows it

    res = tmp_path / "res"
    r = _cli("simulate", str(CHAINED4), "--out", str(res), "--no-plots", env=env, cwd=tmp_path)
    assert r.returncode == 4 and "compiling the generated C failed" in _one_line(r.stderr)
    assert not res.exists()


# ---- a step the stiffness estimate flags ------------------------------------------------------
def test_stiff_step_warns_and_suggests_a_dt(gen_root, paper_spec, build, tmp_path):
    build(paper_spec)
    spec = tmp_path / "floor0.yaml"
    spec.write_text(PAPER.read_text().replace("floor: 1.0e-4", "floor: 0.0"))
    r = _cli("simulate", str(spec), "--dt", "5e-3", "--t-final", "2", "--no-plots", "--quiet",
             "--out", str(tmp_path / "res"), env=_env(gen_root), cwd=tmp_path)
    assert r.returncode in (0, 3), r.stderr
    assert "Traceback" not in r.stderr
    warnings = [ln for ln in r.stderr.splitlines() if ln.startswith("warning: stiffness")]
    assert warnings, r.stderr
    suggested = [float(v) for ln in warnings for v in re.findall(r"try --dt ([0-9.e+-]+)", ln)]
    assert suggested and min(suggested) < 5e-3, warnings
    # the suggestion is a step that runs
    r = _cli("simulate", str(spec), "--dt", f"{min(suggested):g}", "--t-final", "2",
             "--no-plots", "--quiet", "--out", str(tmp_path / "res2"), env=_env(gen_root),
             cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    complete_results(tmp_path / "res2")


def test_non_finite_state_names_time_agent_and_what_to_try(gen_root, paper_spec, build,
                                                           tmp_path):
    build(paper_spec)
    out = tmp_path / "res"
    r = _cli("simulate", str(PAPER), "--law", "robust", "--dt", "0.05", "--t-final", "100",
             "--no-plots", "--quiet", "--out", str(out), env=_env(gen_root), cwd=tmp_path)
    assert r.returncode == 3, r.stderr
    errors = [ln for ln in r.stderr.splitlines() if not ln.startswith("warning:")]
    line = _one_line("\n".join(errors))
    assert re.search(r"non-finite state at t = [0-9.e+-]+ s in agent r\d", line), line
    # dt = 0.05 is beyond RK4's boundary for the closed loop: the step is named as the cause
    # (the non-finite state is its symptom) and the fix is one step that divides t_final
    assert "the step is too large for the closed loop at t = " in line
    assert re.search(r"fix: give --dt ([0-9.e+-]+)", line), line
    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"] is False and _leftovers(out) == []


# ---- B~ singular in part of the state space ---------------------------------------------------
SINGULAR_B = ('input_matrix: [["1/R", "1/R"], ["L/R", "-L/R"]]',
              'input_matrix: [["1/R", "1/R"], ["L*cos(theta)/R", "-L*cos(theta)/R"]]')


@pytest.fixture(scope="module")
def singular_spec(tmp_path_factory) -> Path:
    text = PAPER.read_text()
    assert SINGULAR_B[0] in text
    path = tmp_path_factory.mktemp("singular") / "singular-b.yaml"
    path.write_text(text.replace(SINGULAR_B[0], SINGULAR_B[1])
                    .replace("name: paper-unicycle", "name: singular-b"))
    return path


@pytest.mark.slow
def test_check_fails_on_a_singular_b_tilde(singular_spec, gen_root, tmp_path):
    r = _cli("check", str(singular_spec), env=_env(gen_root), cwd=tmp_path)
    assert r.returncode == 2, (r.stdout, r.stderr)
    row = next(ln for ln in r.stdout.splitlines() if ln.startswith("B~, M~ invertible"))
    assert "FAIL" in row and "det B~ changes sign" in row, row
    assert "some checks FAIL" in r.stdout and "Traceback" not in r.stderr


@pytest.mark.slow
def test_dynamic_laws_refuse_a_singular_b_tilde(singular_spec, gen_root, tmp_path):
    for law in ("adaptive", "robust"):
        out = tmp_path / f"res-{law}"
        r = _cli("simulate", str(singular_spec), "--law", law, "--t-final", "1", "--no-plots",
                 "--quiet", "--out", str(out), env=_env(gen_root), cwd=tmp_path)
        assert r.returncode == 2, (law, r.stdout, r.stderr)
        line = _one_line(r.stderr)
        assert line.startswith("chainsym: spec error: model.dynamics.input_matrix: B~ is "
                               "singular"), line
        assert "theta = " in line and f"the {law} law divides by it" in line
        assert "fix:" in line and "--law kinematic" in line and "chainsym check" in line
        assert not out.exists() and _leftovers(out) == []
    # the kinematic law does not use B~: it runs
    out = tmp_path / "res-kinematic"
    r = _cli("simulate", str(singular_spec), "--law", "kinematic", "--t-final", "1",
             "--no-plots", "--quiet", "--out", str(out), env=_env(gen_root), cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    complete_results(out)
