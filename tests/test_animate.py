"""chainsym animate: a GIF whose frame count, size and frame time follow the options."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from conftest import ROOT


@pytest.fixture(scope="module")
def results(tmp_path_factory, paper_spec):
    from chainsym.pipeline import simulate
    spec = paper_spec.with_simulation(t_final=2.0, record_every=50)
    res = simulate(spec, backend="vm")
    return res, res.save(tmp_path_factory.mktemp("anim") / "run", plots=False)


def _animate(*args):
    return subprocess.run([sys.executable, "-m", "chainsym", "animate", *args],
                          capture_output=True, text=True, cwd=ROOT, timeout=300)


def test_animate_gif_frames_and_size(results, tmp_path):
    from PIL import Image
    _, folder = results
    out = tmp_path / "a.gif"
    r = _animate(str(folder), "--out", str(out), "--fps", "5", "--frames", "12",
                 "--size", "4", "3", "--trail", "1")
    assert r.returncode == 0, r.stderr
    assert "12 frames" in r.stdout and "Pillow" in r.stdout
    with Image.open(out) as im:
        assert im.format == "GIF" and im.size == (320, 240)
        assert im.n_frames == 12
        assert im.info["duration"] == 200
        first = im.convert("RGB").tobytes()
        im.seek(11)
        assert im.convert("RGB").tobytes() != first        # the robots move


def test_animate_reads_results_without_the_new_keys(results, tmp_path):
    from PIL import Image
    _, folder = results
    old = tmp_path / "old"
    old.mkdir()
    doc = json.loads((folder / "summary.json").read_text())
    for key in ("graph", "agent_names", "position", "heading", "configuration"):
        doc.pop(key)
    (old / "summary.json").write_text(json.dumps(doc))
    (old / "trajectory.npz").write_bytes((folder / "trajectory.npz").read_bytes())
    r = _animate(str(old), "--frames", "3", "--size", "2", "2")
    assert r.returncode == 0, r.stderr
    with Image.open(old / "animation.gif") as im:
        assert im.n_frames == 3 and im.size == (160, 160)


def test_result_animate(results, tmp_path):
    from PIL import Image
    res, _ = results
    path = res.animate(tmp_path / "r.gif", frames=4, size=(2, 2))
    with Image.open(path) as im:
        assert im.n_frames == 4


@pytest.mark.parametrize("args, kind", [(["--fps", "0"], "spec error: --fps"),
                                        (["--out", "x.avi"], "output error"),
                                        (["--trail", "-1"], "spec error: --trail")])
def test_animate_user_errors_are_one_line(results, args, kind, tmp_path):
    _, folder = results
    r = _animate(str(folder), *args)
    lines = r.stderr.strip().splitlines()
    assert r.returncode in (2, 5) and len(lines) == 1 and kind in lines[0]
    assert "fix:" in lines[0]


def test_animate_not_a_results_folder(tmp_path):
    r = _animate(str(tmp_path))
    assert r.returncode == 2 and "not a chainsym results folder" in r.stderr


def test_simulate_then_animate_from_the_command_line(tmp_path):
    import os

    from PIL import Image

    from conftest import CHAINED4
    env = dict(os.environ, CHAINSYM_GENERATED=str(tmp_path / "gen"))
    out = tmp_path / "res"
    r = subprocess.run([sys.executable, "-m", "chainsym", "simulate", str(CHAINED4),
                        "--backend", "vm", "--t-final", "1", "--record-every", "25",
                        "--no-plots", "--quiet", "--out", str(out)], capture_output=True,
                       text=True, cwd=ROOT, env=env, timeout=300)
    assert r.returncode == 0, r.stderr
    doc = json.loads((out / "summary.json").read_text())
    from chainsym import __version__
    assert doc["chainsym_version"] == __version__
    assert doc["eps"]["c1"] == [0.15, 0.3] and doc["smoothing"]["floor"] == 1e-4
    assert doc["options"]["t_final"] == 1.0 and doc["options"]["backend"] == "vm"
    assert doc["graph"]["edges"][0] == ["c1", "c2", 1.0] and doc["heading"] is None
    r = _animate(str(out), "--frames", "5", "--size", "3", "3", "--fps", "4")
    assert r.returncode == 0, r.stderr
    with Image.open(out / "animation.gif") as im:
        assert im.n_frames == 5 and im.size == (240, 240) and im.info["duration"] == 250
