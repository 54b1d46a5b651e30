"""The public Python API (chainsym/__init__.py, chainsym/pipeline.py): the README's example,
typed errors, dotted-path edits that mean what the same YAML edit means."""

from __future__ import annotations

import re
import subprocess
import sys

import numpy as np
import pytest

import chainsym
from conftest import PAPER, ROOT

SHORT = {"simulation.t_final": 0.2}


def test_dir_lists_the_api():
    for name in ("load_spec", "derive", "build", "simulate", "Result", "Spec", "ChainsymError",
                 "SpecError", "BuildError", "SimulationError", "OutputError"):
        assert name in dir(chainsym)
        assert getattr(chainsym, name) is not None
    assert issubclass(chainsym.SpecError, chainsym.ChainsymError)


@pytest.mark.slow
def test_readme_example_runs_as_written(tmp_path, gen_root):
    text = (ROOT / "README.md").read_text()
    section = re.search(r"## Python API(.*?)\n## ", text, re.S).group(1)
    blocks = re.findall(r"```python\n(.*?)```", section, re.S)
    assert len(blocks) == 3                 # the tour, the failing run, the lossy network
    code = "\n".join(blocks)
    (tmp_path / "specs").mkdir()
    (tmp_path / "specs" / "paper-unicycle.yaml").write_text(PAPER.read_text())
    res = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True,
                         text=True, timeout=300,
                         env={**__import__("os").environ, "CHAINSYM_GENERATED": str(gen_root)})
    assert res.returncode == 0, res.stderr
    lines = res.stdout.splitlines()
    assert lines[0] == "True"
    assert lines[1].startswith("True ['r1', 'r2', 'r3', 'r4', 'r5'] (")
    assert float(lines[2]) >= 0
    assert (tmp_path / "results" / "api-example" / "summary.json").is_file()
    assert float(lines[3]) >= 0             # --check-dt's estimate (the run completes)
    lost, err = (float(v) for v in lines[4].split())
    assert 0.15 < lost < 0.25 and err >= 0


def test_unknown_law_is_a_spec_error(paper_spec):
    with pytest.raises(chainsym.SpecError, match="'pid' is not one of kinematic"):
        chainsym.simulate(paper_spec, law="pid")


def test_form_b_refuses_dynamic_laws(chained4_spec):
    with pytest.raises(chainsym.SpecError, match="form A"):
        chainsym.simulate(chained4_spec, law="adaptive")


def test_bad_threads_and_backend_are_typed_errors(paper_spec):
    with pytest.raises(chainsym.SpecError):
        chainsym.simulate(paper_spec, threads=0)
    with pytest.raises(chainsym.BuildError):
        chainsym.build(paper_spec, backend="gpu")


def test_load_spec_takes_text_or_path(paper_spec):
    assert chainsym.load_spec(PAPER.read_text()).hash == paper_spec.hash
    assert chainsym.load_spec(str(PAPER)).hash == paper_spec.hash
    with pytest.raises(chainsym.SpecError, match="no such file"):
        chainsym.load_spec("does-not-exist.yaml")


def test_with_values_equals_the_edited_yaml(paper_spec):
    """with_values means what editing the YAML means: the same canonical spec."""
    changed = paper_spec.with_values({"controller.eps": 0.4, "simulation.t_final": 5,
                                      "model.parameters.m": 12.0})
    text = PAPER.read_text()
    text = re.sub(r"(?m)^(  eps:) 0\.3$", r"\1 0.4", text)
    text = re.sub(r"(?m)^(  t_final:) .*$", r"\1 5", text)
    text = re.sub(r"m: 10\.0", "m: 12.0", text, count=1)
    edited = chainsym.load_spec(text)
    assert changed.canonical() == edited.canonical()
    assert changed.hash == edited.hash != paper_spec.hash
    assert paper_spec.agents[0].eps == (0.3,)           # the original is unchanged


def test_agent_eps_follows_the_controller_unless_overridden(paper_spec):
    own = paper_spec.with_values({"team.agents.r2.eps": 0.6})
    both = own.with_values({"controller.eps": 0.45})
    eps = {a.name: a.eps for a in both.agents}
    assert eps["r2"] == (0.6,)
    assert all(v == (0.45,) for k, v in eps.items() if k != "r2")


@pytest.mark.parametrize("path, match", [
    ("controller.epss", "unknown key 'epss'"),
    ("team.agents.9.eps", "out of range"),
    ("team.agents.zz.eps", "no entry named 'zz'"),
    ("simulation.dt.x", "single value"),
    ("controller..eps", "not a dotted path"),
])
def test_with_values_bad_paths(paper_spec, path, match):
    with pytest.raises(chainsym.SpecError, match=match):
        paper_spec.with_values({path: 0.5})


def test_with_values_bad_value_names_the_path(paper_spec):
    with pytest.raises(chainsym.SpecError) as err:
        paper_spec.with_values({"simulation.dt": -1})
    assert err.value.path == "simulation.dt"


def test_api_run_equals_the_cli_run(paper_spec, gen_root, tmp_path, monkeypatch):
    """chainsym.simulate and `chainsym simulate` give the same arrays, bitwise."""
    from chainsym import cli
    spec = paper_spec.with_values(SHORT)
    res = chainsym.simulate(spec, law="adaptive", artifact=chainsym.build(spec, root=gen_root))
    assert res.complete and res.law == "adaptive"
    spec_file = tmp_path / "short.yaml"
    spec_file.write_text(re.sub(r"(?m)^(  t_final:) .*$", r"\1 0.2", PAPER.read_text()))
    monkeypatch.setenv("CHAINSYM_GENERATED", str(gen_root))
    out = tmp_path / "cli"
    assert cli.main(["simulate", str(spec_file), "--law", "adaptive", "--out", str(out),
                     "--no-plots", "--quiet"]) == 0
    with np.load(out / "trajectory.npz") as data:
        assert set(data.files) == set(res.data)
        for k in data.files:
            assert np.array_equal(data[k], res.data[k]), k
    saved = res.save(tmp_path / "api", plots=False)
    assert (saved / "summary.json").is_file()


def test_summary_is_a_record_whose_dict_is_summary_json(paper_spec, build, tmp_path):
    """Result.summary has attributes; summary.json holds its to_dict() plus ``files`` and
    ``trajectory_sha256``, with the keys docs/spec.md lists."""
    import json
    spec = paper_spec.with_values(SHORT)
    res = chainsym.simulate(spec, law="kinematic", artifact=build(spec))
    s = res.summary
    assert s.complete and s.reason is None and s.law == "kinematic" and s.m == 5
    assert s.max_final_z_error == max(a.final_z_error for a in s.agents)
    saved = json.loads((res.save(tmp_path / "r", plots=False) / "summary.json").read_text())
    assert saved == {**s.to_dict(), "files": saved["files"],
                     "trajectory_sha256": saved["trajectory_sha256"]}
    doc = (ROOT / "docs" / "spec.md").read_text()
    listed = re.search(r"\*\*`summary.json`\*\* keys:(.*?)Errors are", doc, re.S).group(1)
    per_agent = {"name", "final_x_error", "peak_x_error", "final_z_error", "peak_z_error",
                 "peak_input"}
    nested = {"dt_rate", "rate", "ok", "K", "Gamma", "gamma_a", "a_bar", "a_hat0", "decay",
              "floor", "directed", "edges", "leader",
              # stiffness.closed_loop, transient (per agent), dt_check (with --check-dt only)
              "closed_loop", "peak_dt_rho", "peak_rho", "boundary", "mode", "agent", "t",
              "initial_dt_rho", "initial_mode", "initial_agent", "tau", "u", "beta_dot",
              "V_z", "V_v", "V_a", "V", "dt_check", "max_error_estimate", "error_estimate",
              "t_worst", "agent_worst", "quantities", "dt_half", "half_complete", "rounding",
              "max_change", "sensitive", "note"}
    top = set(re.findall(r"`(\w+)`", listed)) - per_agent - nested
    # keys of a feature the spec uses (paper-unicycle declares model.position)
    featured = {"min_distance", "min_distance_pair", "min_distance_t"} if s.has_position \
        else set()
    assert set(saved) == top | featured
    physical = {"final_position_error", "peak_position_error", "final_heading_error",
                "peak_heading_error"} if s.has_position else set()
    assert set(saved["agents"][0]) == per_agent | physical


@pytest.mark.slow
def test_parameter_plot_is_labelled_with_the_models_inertia_parameters(paper_spec, build,
                                                                      gen_root, tmp_path,
                                                                      monkeypatch):
    """parameters.png names the spec's inertia parameters (m, I), not a_1, a_2: the summary
    carries them and both the API and the CLI pass them to the plots."""
    from chainsym import cli
    from chainsym.report import plots
    spec = paper_spec.with_values(SHORT)
    res = chainsym.simulate(spec, law="adaptive", artifact=build(spec))
    assert res.summary.inertia_parameters == ("m", "I")
    assert res.summary.to_dict()["inertia_parameters"] == ["m", "I"]
    figs = plots.make_figures(res.data, res.summary.inertia_parameters, res.agents,
                              "adaptive", "A")
    labels = [ax.get_ylabel() for ax in figs["parameters.png"].axes]
    assert labels == [r"$\hat a$: $m$", r"$\hat a$: $I$"]
    seen = []
    real = plots.write_plots

    def spy(data, names, *a, **k):
        seen.append(list(names))
        return real(data, names, *a, **k)
    monkeypatch.setattr(plots, "write_plots", spy)
    res.plot(tmp_path / "api-plots")
    spec_file = tmp_path / "short.yaml"
    spec_file.write_text(re.sub(r"(?m)^(  t_final:) .*$", r"\1 0.2", PAPER.read_text()))
    monkeypatch.setenv("CHAINSYM_GENERATED", str(gen_root))
    assert cli.main(["simulate", str(spec_file), "--law", "adaptive", "--quiet",
                     "--out", str(tmp_path / "cli")]) == 0
    assert seen == [["m", "I"], ["m", "I"]]
