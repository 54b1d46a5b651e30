"""A catalogue of malformed specs (tests/catalogue/NN-name.yaml), each refused with one line.

Every file is a bundled spec (paper-unicycle or chained4) with one fault, and starts with
``# expect: <path fragment> | <message fragment>``. ``chainsym generate FILE`` must exit with
status 2 and print exactly one line on stderr: ``chainsym: spec error: <path> ...: <message>
(fix: <hint>)``, no traceback; nothing may be created under the cache root, in the working
folder (no marker file of an "executed" payload) or as a results folder. Faults that only a
derivation detects (not of chained form, not transverse, ...) must be refused by generate
too. Loader-level cases run in-process through ``chainsym.cli.main``; the cases in
``SUBPROCESS`` (all derivation-level ones among them) run the real command line, and those in
``SIMULATE`` also ``chainsym simulate --out``.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from chainsym import cli
from chainsym.errors import SpecError
from chainsym.specfile import load_spec

HERE = Path(__file__).resolve().parents[1]
CATALOGUE = HERE / "catalogue"
FILES = sorted(CATALOGUE.glob("*.yaml"))
NAME_RE = re.compile(r"^\d\d-[a-z0-9-]+\.yaml$")
EXPECT_RE = re.compile(r"^# expect: (?P<path>.+?) \| (?P<message>.+)$")

#: Faults that only the derivation finds (the loader accepts the file).
DERIVATION = {"34-not-chained-form", "35-chained-input-singular", "36-nonlinear-inertia",
              "37-non-transverse-eps", "90-chained-input-not-derivative",
              "91-chained-search-not-controllable", "92-chained-search-singular-in-domain"}
#: Cases run through a real `python -m chainsym generate` subprocess.
SUBPROCESS = DERIVATION | {"01-yaml-syntax", "03-unsafe-python-tag", "04-alias-bomb",
                           "14-zero-mass", "24-expr-import-call", "09-unsafe-name",
                           "45-expr-conditional"}   # "1if" made Python warn on stderr
#: Cases also run through `python -m chainsym simulate --out`.
SIMULATE = {"03-unsafe-python-tag", "14-zero-mass", "24-expr-import-call",
            "34-not-chained-form", "37-non-transverse-eps"}
#: Marker files the "payloads" in the catalogue would create if anything executed them.
MARKERS = ("chainsym-marker-unsafe-tag", "chainsym-marker-expr")


def _expect(path: Path) -> tuple[str, str]:
    first = path.read_text().splitlines()[0]
    m = EXPECT_RE.match(first)
    assert m, f"{path.name}: first line must be '# expect: <path> | <message>', got {first!r}"
    return m["path"].strip(), m["message"].strip()


def _ids(files):
    return [f.stem for f in files]


def _assert_one_line_spec_error(stderr: str, path_fragment: str, message_fragment: str,
                                name: str) -> None:
    assert "Traceback" not in stderr, f"{name}: {stderr}"
    lines = stderr.splitlines()
    assert len(lines) == 1, f"{name}: expected one line on stderr, got {stderr!r}"
    line = lines[0]
    assert line.startswith("chainsym: spec error:"), f"{name}: {line}"
    assert path_fragment in line, f"{name}: path {path_fragment!r} not in {line!r}"
    assert message_fragment in line, f"{name}: message {message_fragment!r} not in {line!r}"
    assert "fix:" in line, f"{name}: no hint in {line!r}"
    # the path comes first, right after the prefix
    where = line[len("chainsym: spec error:"):].lstrip()
    assert where.startswith(path_fragment.split(".")[0].split("[")[0]), f"{name}: {line}"


def _assert_nothing_written(work: Path, gen: Path, name: str) -> None:
    assert not gen.exists(), f"{name}: created {sorted(str(p) for p in gen.rglob('*'))}"
    left = sorted(p.name for p in work.iterdir())
    assert left == [], f"{name}: files appeared in the working folder: {left}"
    for marker in MARKERS:
        assert not (work / marker).exists() and not Path(marker).exists(), name


@pytest.fixture
def sandbox(tmp_path):
    """(work, gen, env): an empty working folder, a cache root that must stay absent."""
    work = tmp_path / "work"
    work.mkdir()
    gen = tmp_path / "gen"
    env = dict(os.environ, CHAINSYM_GENERATED=str(gen))
    return work, gen, env


# ---- the catalogue itself ----------------------------------------------------------------
def test_catalogue_is_complete_and_well_formed():
    assert len(FILES) >= 32, f"only {len(FILES)} catalogue files"
    expectations = set()
    for f in FILES:
        assert NAME_RE.match(f.name), f.name
        expectations.add(_expect(f))
    assert len(expectations) == len(FILES), "two catalogue files expect the same error"
    names = {f.stem for f in FILES}
    assert SUBPROCESS <= names and SIMULATE <= names and DERIVATION <= names
    assert len(SUBPROCESS) >= 8


@pytest.mark.parametrize("path", FILES, ids=_ids(FILES))
def test_loader_level_is_as_declared(path):
    """The loader refuses exactly the files not listed as derivation-level."""
    if path.stem in DERIVATION:
        load_spec(path)          # accepted: only the derivation can find the fault
    else:
        with pytest.raises(SpecError):
            load_spec(path)


# ---- generate: in-process for loader-level cases, a subprocess for the others ----------------
IN_PROCESS = [f for f in FILES if f.stem not in SUBPROCESS]
SUB = [f for f in FILES if f.stem in SUBPROCESS]


@pytest.mark.parametrize("path", IN_PROCESS, ids=_ids(IN_PROCESS))
def test_generate_refuses_in_process(path, sandbox, monkeypatch, capsys):
    work, gen, env = sandbox
    path_fragment, message_fragment = _expect(path)
    monkeypatch.setenv("CHAINSYM_GENERATED", str(gen))
    monkeypatch.chdir(work)
    status = cli.main(["generate", str(path)])
    out, err = capsys.readouterr()
    assert status == 2, (path.name, out, err)
    assert out == "", (path.name, out)
    _assert_one_line_spec_error(err, path_fragment, message_fragment, path.name)
    _assert_nothing_written(work, gen, path.name)


@pytest.mark.parametrize("path", SUB, ids=_ids(SUB))
def test_generate_refuses_subprocess(path, sandbox):
    work, gen, env = sandbox
    path_fragment, message_fragment = _expect(path)
    r = subprocess.run([sys.executable, "-m", "chainsym", "generate", str(path)], cwd=work,
                       env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, (path.name, r.stdout, r.stderr)
    assert r.stdout == "", (path.name, r.stdout)
    _assert_one_line_spec_error(r.stderr, path_fragment, message_fragment, path.name)
    _assert_nothing_written(work, gen, path.name)


SIM = [f for f in FILES if f.stem in SIMULATE]


@pytest.mark.parametrize("path", SIM, ids=_ids(SIM))
def test_simulate_refuses_and_writes_no_results(path, sandbox, tmp_path):
    work, gen, env = sandbox
    path_fragment, message_fragment = _expect(path)
    res = tmp_path / "res"
    r = subprocess.run([sys.executable, "-m", "chainsym", "simulate", str(path), "--out",
                        str(res), "--no-plots", "--quiet"], cwd=work, env=env,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, (path.name, r.stdout, r.stderr)
    _assert_one_line_spec_error(r.stderr, path_fragment, message_fragment, path.name)
    assert not res.exists(), f"{path.name}: a results folder was made"
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".res")], path.name
    _assert_nothing_written(work, gen, path.name)


def test_check_refuses_derivation_level_faults(sandbox, monkeypatch, capsys):
    """`chainsym check` reports a derivation-level fault as a one-line spec error (status 2),
    or, for a non-transverse eps, as a FAIL row in its table (status 2)."""
    work, gen, _ = sandbox
    monkeypatch.setenv("CHAINSYM_GENERATED", str(gen))
    monkeypatch.chdir(work)
    for name in ("34-not-chained-form", "37-non-transverse-eps"):
        status = cli.main(["check", str(CATALOGUE / f"{name}.yaml")])
        out, err = capsys.readouterr()
        assert status == 2, (name, out, err)
        assert "Traceback" not in err
        if err:
            _assert_one_line_spec_error(err, *_expect(CATALOGUE / f"{name}.yaml"), name)
        else:
            assert "FAIL" in out and "some checks FAIL" in out, out
    _assert_nothing_written(work, gen, "check")
