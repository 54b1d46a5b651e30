"""External tools under their limits: pdflatex missing, hanging (stopped with the child it
started, within CHAINSYM_PDFLATEX_TIMEOUT) and the C compiler on a full disk."""

from __future__ import annotations

import os
import time

import pytest

from conftest import CHAINED4, PAPER, cli, cli_env, one_line

HANGING_PDFLATEX = """#!/bin/sh
sleep 300 &
echo $! > "{pidfile}"
sleep 300
"""

FULL_DISK_CC = """#!/bin/sh
case " $* " in
  *" --version "*) echo "fakecc 1.0 (chainsym test)"; exit 0;;
  *" -E "*) exit 0;;
esac
echo "fakecc: fatal error: error writing to kernel_kin.o: No space left on device" >&2
exit 1
"""


def _tool(folder, name, text):
    folder.mkdir(exist_ok=True)
    path = folder / name
    path.write_text(text)
    path.chmod(0o755)
    return path


def test_latex_pdf_without_pdflatex_is_exit_4_and_writes_nothing(tmp_path):
    bin_ = tmp_path / "bin"
    bin_.mkdir()
    r = cli("latex", PAPER, "-o", tmp_path / "r.tex", "--pdf",
            env=cli_env(PATH=str(bin_)))            # no pdflatex anywhere on PATH
    assert r.returncode == 4, r.stderr
    assert "pdflatex" in one_line(r.stderr) and "drop --pdf" in r.stderr
    assert not (tmp_path / "r.tex").exists()


def test_a_hanging_pdflatex_is_stopped_with_its_child_in_the_time_limit(tmp_path):
    from chainsym.errors import OutputError
    from chainsym.report.latex import compile_pdf
    pidfile = tmp_path / "child.pid"
    bin_ = tmp_path / "bin"
    _tool(bin_, "pdflatex", HANGING_PDFLATEX.format(pidfile=pidfile))
    tex = tmp_path / "r.tex"
    tex.write_text("\\documentclass{article}\\begin{document}x\\end{document}\n")
    old = dict(os.environ)
    os.environ["PATH"] = str(bin_) + os.pathsep + old["PATH"]
    os.environ["CHAINSYM_PDFLATEX_TIMEOUT"] = "1"
    t0 = time.monotonic()
    try:
        with pytest.raises(OutputError, match="within 1 s") as err:
            compile_pdf(tex)
    finally:
        os.environ.clear()
        os.environ.update(old)
    assert time.monotonic() - t0 < 30
    assert "CHAINSYM_PDFLATEX_TIMEOUT" in str(err.value)
    child = int(pidfile.read_text())
    for _ in range(50):                             # the group was SIGKILLed: reaped soon
        try:
            os.kill(child, 0)
        except ProcessLookupError:
            break
        time.sleep(0.1)
    else:
        pytest.fail(f"pdflatex's child {child} is still running")
    assert not tex.with_suffix(".pdf").exists()


def test_a_bad_pdflatex_time_limit_is_named(monkeypatch):
    from chainsym.errors import OutputError
    from chainsym.tools import seconds_from
    monkeypatch.setenv("CHAINSYM_PDFLATEX_TIMEOUT", "soon")
    with pytest.raises(OutputError, match="CHAINSYM_PDFLATEX_TIMEOUT must be a positive"):
        seconds_from("CHAINSYM_PDFLATEX_TIMEOUT", 180.0, OutputError)


def test_a_full_disk_while_compiling_is_named_and_keeps_no_source(tmp_path):
    cc = _tool(tmp_path / "bin", "fakecc", FULL_DISK_CC)
    gen = tmp_path / "gen"
    r = cli("generate", CHAINED4, env=cli_env(gen, CC=str(cc)), cwd=tmp_path)
    assert r.returncode == 4, r.stderr
    line = one_line(r.stderr)
    assert "the disk is full" in line and "free some space" in line
    assert "source kept" not in line
    assert not [p for p in (gen / "chained4").iterdir() if not p.name.startswith(".lock")]


def _chained4_with(tmp_path, **simulation):
    import yaml
    doc = yaml.safe_load(CHAINED4.read_text())
    doc["simulation"].update(simulation)
    path = tmp_path / "c4.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def test_a_command_line_t_final_rescues_a_spec_whose_own_run_is_too_large(tmp_path, gen_root):
    spec = _chained4_with(tmp_path, t_final=100000.0, record_every=1)
    r = cli("check", spec)
    assert r.returncode == 2 and "GiB" in one_line(r.stderr)     # the file alone: refused
    out = tmp_path / "res"
    r = cli("simulate", spec, "--t-final", "0.2", "--no-plots", "--quiet", "--out", out,
            env=cli_env(gen_root))
    assert r.returncode == 0, r.stderr
    r = cli("simulate", spec, "--t-final", "0.2", "--dt", "0.0003", "--out", tmp_path / "b",
            env=cli_env(gen_root))
    assert r.returncode == 2 and one_line(r.stderr).startswith("chainsym: spec error: --dt")


def test_a_run_drowned_in_network_noise_names_the_noise_not_the_step(tmp_path, gen_root):
    import yaml
    doc = yaml.safe_load(CHAINED4.read_text())
    doc["simulation"].update(t_final=2.0)
    doc["network"] = {"noise": 1.0e10, "seed": 1}
    path = tmp_path / "noisy.yaml"
    path.write_text(yaml.safe_dump(doc))
    r = cli("simulate", path, "--no-plots", "--quiet", "--out", tmp_path / "r",
            env=cli_env(gen_root))
    assert r.returncode == 3, r.stderr
    line = [ln for ln in r.stderr.splitlines() if ln.startswith("chainsym:")][0]
    assert "network.noise = 1e+10" in line and "lower it" in line
