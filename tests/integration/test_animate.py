"""chainsym animate: a GIF whose frame count, size and frame time follow the options."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from conftest import ROOT, one_line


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


# ---- what animate refuses, and what it bounds (red-team round 2, 7, 8, 12) -------------
def _copy(folder, to):
    to.mkdir()
    for name in ("summary.json", "trajectory.npz"):
        (to / name).write_bytes((folder / name).read_bytes())
    return to


@pytest.mark.parametrize("damage, what", [
    (lambda f: (f / "trajectory.npz").write_bytes((f / "trajectory.npz").read_bytes()[:200]),
     "does not belong"),                                  # truncated: its checksum differs
    (lambda f: (f / "summary.json").write_text("[1, 2, 3]"), "not a chainsym summary"),
])
def test_a_damaged_results_folder_is_one_line_exit_2(results, tmp_path, damage, what):
    _, folder = results
    bad = _copy(folder, tmp_path / "bad")
    damage(bad)
    r = _animate(str(bad), "--frames", "2", "--size", "2", "2")
    assert r.returncode == 2 and what in one_line(r.stderr)
    assert not (bad / "animation.gif").exists()


def test_a_truncated_trajectory_without_a_checksum_is_one_line(results, tmp_path):
    _, folder = results
    bad = _copy(folder, tmp_path / "bad")
    doc = json.loads((bad / "summary.json").read_text())
    doc.pop("trajectory_sha256")
    (bad / "summary.json").write_text(json.dumps(doc))
    (bad / "trajectory.npz").write_bytes((bad / "trajectory.npz").read_bytes()[:300])
    r = _animate(str(bad), "--frames", "2", "--size", "2", "2")
    assert r.returncode == 2 and "damaged" in one_line(r.stderr)


def test_another_runs_summary_is_refused(results, tmp_path, chained4_spec):
    from chainsym.pipeline import simulate
    _, folder = results
    other = simulate(chained4_spec.with_simulation(t_final=0.2, record_every=20),
                     backend="vm").save(tmp_path / "other", plots=False)
    mixed = _copy(folder, tmp_path / "mixed")
    (mixed / "summary.json").write_bytes((other / "summary.json").read_bytes())
    r = _animate(str(mixed), "--frames", "2", "--size", "2", "2")
    assert r.returncode == 2 and "does not belong" in one_line(r.stderr)


def test_a_foreign_gif_is_kept_and_chainsyms_own_is_replaced(results, tmp_path):
    _, folder = results
    foreign = tmp_path / "mine.gif"
    foreign.write_bytes(b"GIF89a someone else's animation")
    r = _animate(str(folder), "--out", str(foreign), "--frames", "2", "--size", "2", "2")
    assert r.returncode == 5 and "did not write it" in one_line(r.stderr)
    assert foreign.read_bytes() == b"GIF89a someone else's animation"
    ours = tmp_path / "ours.gif"
    for _ in range(2):                    # the second run replaces chainsym's own GIF
        r = _animate(str(folder), "--out", str(ours), "--frames", "2", "--size", "2", "2")
        assert r.returncode == 0, r.stderr


def test_animation_memory_is_bounded_before_any_frame(results, tmp_path):
    _, folder = results
    r = _animate(str(folder), "--out", str(tmp_path / "big.gif"), "--size", "40", "40")
    assert r.returncode == 2
    line = one_line(r.stderr)
    assert "--frames" in line and "GiB" in line and "give --frames" in line
    assert not (tmp_path / "big.gif").exists()


def test_a_large_team_draws_a_sample_of_its_agents(tmp_path, monkeypatch):
    """300 agents on a ring: at most MAX_AGENTS glyphs and only their links are drawn."""
    from chainsym.report import animate as an
    import numpy as np

    from chainsym.report.plots import MAX_AGENTS
    m, N = 300, 4
    t = np.linspace(0, 1, N)
    x = np.random.default_rng(0).normal(size=(N, m, 3))
    folder = tmp_path / "big"
    folder.mkdir()
    np.savez(folder / "trajectory.npz", t=t, x=x, xd=x[:, 0, :], z=x,
             beta=np.zeros((N, m, 1)))
    names = [f"a{j}" for j in range(m)]
    edges = [[names[j], names[(j + 1) % m], 1.0] for j in range(m)]
    (folder / "summary.json").write_text(json.dumps(
        {"spec_name": "ring", "law": "kinematic", "agent_names": names,
         "graph": {"edges": edges, "leader": [["a0", 1.0]]}}))
    drawn = []
    real = an._gif_writer

    def spy():
        cls = real()

        class Spy(cls):
            def setup(self, fig, outfile, dpi=None):
                drawn.append(fig)
                return super().setup(fig, outfile, dpi)
        return Spy
    monkeypatch.setattr(an, "_gif_writer", spy)
    an.animate(folder, tmp_path / "r.gif", frames=2, size=(2, 2))
    lines = drawn[0].axes[0].get_lines()
    glyphs = [ln for ln in lines if ln.get_marker() not in ("None", None, "")
              and ln.get_linestyle() == "None"]
    assert len(glyphs) == MAX_AGENTS + 1           # the sampled agents and the leader
    assert len(lines) < 4 * MAX_AGENTS + 10
