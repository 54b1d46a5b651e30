"""What a researcher reaches without the checkout: the bundled specs by name (chainsym
examples, load_spec), the JSON Schema of the spec format (chainsym schema) checked against the
loader, so the two cannot drift apart unnoticed."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

import chainsym
from chainsym.cli import main
from chainsym.specfile import schema_base
from chainsym.specfile.json_schema import spec_schema
from chainsym.specfile.yamlsafe import read_yaml_file

from conftest import PAPER, ROOT

SPECS = sorted((ROOT / "specs").glob("*.yaml"))
CATALOGUE = sorted((ROOT / "tests" / "catalogue").glob("*.yaml"))


# ------------------------------------------------------------------------- bundled specs

def test_examples_are_the_bundled_specs():
    paths = chainsym.examples()
    assert sorted(p.name for p in paths) == sorted(p.name for p in SPECS)
    assert [p.stem for p in paths] == sorted(p.stem for p in paths)
    assert "paper-unicycle" in [p.stem for p in paths]


def test_load_spec_by_name_and_a_path_wins(tmp_path, monkeypatch, paper_spec):
    assert chainsym.load_spec("paper-unicycle").hash == paper_spec.hash
    assert chainsym.load_spec("paper-unicycle.yaml").hash == paper_spec.hash
    # a file of that name in the current folder wins over the bundled spec
    text = PAPER.read_text().replace("name: paper-unicycle", "name: my-copy")
    (tmp_path / "paper-unicycle").write_text(text)
    monkeypatch.chdir(tmp_path)
    assert chainsym.load_spec("paper-unicycle").name == "my-copy"


def test_unknown_name_is_one_line_listing_the_names(capsys):
    with pytest.raises(chainsym.SpecError, match="paper-unicycle") as err:
        chainsym.load_spec("paper-unicyle")
    assert err.value.path == "SPEC"
    assert main(["check", "paper-unicyle"]) == 2
    out = capsys.readouterr()
    lines = out.err.strip().splitlines()
    assert len(lines) == 1 and "chained4" in lines[0] and "chainsym examples" in lines[0]


def test_examples_command_lists_prints_and_copies(tmp_path, capsys):
    assert main(["examples"]) == 0
    listing = capsys.readouterr().out
    assert re.search(r"^paper-unicycle\s", listing, re.M)
    assert main(["examples", "chained4"]) == 0
    assert capsys.readouterr().out == (ROOT / "specs" / "chained4.yaml").read_text()
    out = tmp_path / "mine.yaml"
    assert main(["examples", "paper-unicycle", "--out", str(out)]) == 0
    assert out.read_text() == PAPER.read_text()
    capsys.readouterr()
    # never replaces a file; --out alone names no spec
    out.write_text("mine")
    assert main(["examples", "paper-unicycle", "--out", str(out)]) == 5
    assert out.read_text() == "mine"
    assert main(["examples", "--out", str(tmp_path / "x.yaml")]) == 2
    assert not (tmp_path / "x.yaml").exists()
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all(line.startswith("chainsym: ") for line in err)


def test_help_and_doctor_name_the_cache(capsys):
    from chainsym.cli.parser import build_parser
    text = build_parser().format_help()
    assert "CHAINSYM_GENERATED" in text and "chainsym check paper-unicycle" in text
    main(["doctor"])
    out = capsys.readouterr().out
    assert re.search(r"^cache: +/", out, re.M)
    assert re.search(rf"^specs: +{len(SPECS)} bundled", out, re.M)


# ---------------------------------------------------------------------------- the schema

@pytest.fixture(scope="module")
def validator():
    jsonschema = pytest.importorskip("jsonschema")
    schema = spec_schema()
    jsonschema.Draft202012Validator.check_schema(schema)
    return jsonschema.Draft202012Validator(schema)


@pytest.mark.parametrize("path", SPECS, ids=lambda p: p.stem)
def test_every_bundled_spec_validates(validator, path):
    errors = [f"{'.'.join(map(str, e.absolute_path))}: {e.message}"
              for e in validator.iter_errors(read_yaml_file(str(path)).data)]
    assert not errors, errors


def test_schema_refuses_what_the_loader_refuses(validator):
    doc = read_yaml_file(str(PAPER)).data
    for change in ({"controller": {**doc["controller"], "smothing": {"decay": 1}}},
                   {"simulation": {**doc["simulation"], "method": "euler"}},
                   {"format": "chainsym/2"}, {"name": "Paper Unicycle"}):
        assert not validator.is_valid({**doc, **change}), change


def test_schema_command_prints_the_schema(tmp_path, capsys):
    assert main(["schema"]) == 0
    assert json.loads(capsys.readouterr().out) == spec_schema()
    assert main(["schema", "--out", str(tmp_path)]) == 0
    written = json.loads((tmp_path / "chainsym-spec.schema.json").read_text())
    assert written["$schema"] == "https://json-schema.org/draft/2020-12/schema"


def _parts(path: str) -> list[str]:
    """'team.agents[2].q0' -> ['team', 'agents', '[]', 'q0']."""
    out: list[str] = []
    for piece in path.split(".") if path else []:
        name, *idx = re.split(r"\[", piece)
        if name:
            out.append(name)
        out += ["[]"] * len(idx)
    return out


def _branches(schema: dict, node: dict) -> list[dict]:
    """``node`` with its $ref resolved and its anyOf/oneOf alternatives spread out."""
    if "$ref" in node:
        node = schema["$defs"][node["$ref"].rsplit("/", 1)[1]]
    out = [node]
    for key in ("anyOf", "oneOf"):
        for alt in node.get(key, []):
            out += _branches(schema, alt)
    return out


def _at(schema: dict, parts: list[str]) -> list[dict]:
    nodes = _branches(schema, schema)
    for part in parts:
        nxt: list[dict] = []
        for node in nodes:
            if part == "[]":
                if isinstance(node.get("items"), dict):
                    nxt += _branches(schema, node["items"])
            elif part in node.get("properties", {}):
                nxt += _branches(schema, node["properties"][part])
            elif isinstance(node.get("additionalProperties"), dict):
                nxt += _branches(schema, node["additionalProperties"])
        nodes = nxt
    return nodes


#: keys the loader reads before its closed-mapping check (team pops them first)
_READ_BEFORE = {"team": {"formation", "safety_distance"}}


def test_schema_matches_the_loaders_mappings_and_choices(monkeypatch):
    """Every mapping the loader reads in the bundled specs and the catalogue: each key it
    allows is a property in the schema, and each closed schema mapping allows no key the
    loader never allows there; each choice the loader makes has the schema's enum."""
    allowed: dict[tuple, set] = {}
    choices: dict[tuple, set] = {}
    mapping, choice = schema_base.Reader.mapping, schema_base.Reader.choice

    def spy_mapping(self, value, path, required=(), optional=(), hints=None, what="a mapping"):
        allowed.setdefault(tuple(_parts(path)), set()).update(required, optional)
        return mapping(self, value, path, required, optional, hints, what)

    def spy_choice(self, value, path, options):
        choices.setdefault(tuple(_parts(path)), set()).update(options)
        return choice(self, value, path, options)

    monkeypatch.setattr(schema_base.Reader, "mapping", spy_mapping)
    monkeypatch.setattr(schema_base.Reader, "choice", spy_choice)
    for path in SPECS + CATALOGUE:
        try:
            chainsym.load_spec(path)
        except chainsym.SpecError:
            pass
    paper = chainsym.load_spec(PAPER)          # what no bundled spec writes
    paper.with_values({"graph": {"kind": "random", "degree": 2, "seed": 1, "directed": False,
                                 "leader": {"r1": 1.0}}})
    schema = spec_schema()
    assert len(allowed) > 15
    problems = []
    for parts, keys in allowed.items():
        nodes = _at(schema, list(parts))
        objects = [n for n in nodes if "properties" in n]
        where = ".".join(parts) or "<top>"
        if any(isinstance(n.get("additionalProperties"), dict) for n in nodes):
            continue                  # a mapping of names: any key the loader allows
        if not objects:
            problems.append(f"{where}: no mapping in the schema")
            continue
        known = set().union(*(n["properties"] for n in objects))
        if keys - known:
            problems.append(f"{where}: the loader allows {sorted(keys - known)}, the schema "
                            "does not")
        extra = known - keys - _READ_BEFORE.get(where, set())
        # a form A and a form B branch share a path: judge each closed branch on its own
        for n in objects:
            mine = set(n["properties"]) - keys - _READ_BEFORE.get(where, set())
            if n.get("additionalProperties") is False and mine and mine == extra and \
                    len(objects) == 1:
                problems.append(f"{where}: the schema allows {sorted(mine)}, the loader "
                                "does not")
    for parts, options in choices.items():
        enums = [set(n["enum"]) for n in _at(schema, list(parts)) if "enum" in n]
        if options not in enums:
            problems.append(f"{'.'.join(parts)}: the loader's choices {sorted(options)}, the "
                            f"schema's {enums}")
    assert not problems, "chainsym/specfile/json_schema.py drifted from the loader:\n" + \
        "\n".join(problems)


# ------------------------------------------------------------- docstrings and DataFrames

PUBLIC = [name for name in chainsym._LAZY if name != "LAWS"]


@pytest.mark.parametrize("name", PUBLIC)
def test_public_names_have_numpydoc_docstrings(name):
    doc = getattr(chainsym, name).__doc__ or ""
    assert "Examples\n" in doc, f"chainsym.{name}: no Examples section"
    if callable(getattr(chainsym, name)) and not isinstance(getattr(chainsym, name), type):
        assert "Returns\n" in doc, f"chainsym.{name}: no Returns section"
    if name in ("load_spec", "derive", "build", "simulate", "sweep"):
        assert "Parameters\n" in doc and "Raises\n" in doc, name


@pytest.fixture(scope="module")
def short_run(build):
    spec = chainsym.load_spec("paper-unicycle").with_values({"simulation.t_final": 0.2})
    return chainsym.simulate(spec, law="kinematic", artifact=build(spec, "vm"))   # no compile


def test_result_to_dataframe_is_long_with_units(short_run):
    pd = pytest.importorskip("pandas")
    df = short_run.to_dataframe()
    assert list(df.columns) == ["t", "agent", "quantity", "value", "unit"]
    data = short_run.data
    N, m, n = data["x"].shape
    rows = df[(df.agent == "r2") & (df.quantity == "x3")]
    assert rows.value.tolist() == data["x"][:, 1, 2].tolist()
    assert rows.t.tolist() == data["t"].tolist()
    theta = df[(df.agent == "r1") & (df.quantity == "theta")]
    assert theta.unit.unique().tolist() == ["rad"]
    assert df[df.quantity == "X"].unit.unique().tolist() == ["m"]
    assert df[df.quantity == "x1"].unit.unique().tolist() == [""]
    assert set(df[df.agent == "leader"].quantity) >= {"x1", "x1_dot", "theta"}
    wide = theta.pivot(index="t", columns="agent", values="value")
    assert isinstance(wide, pd.DataFrame) and wide.shape == (N, 1)


def test_result_repr_is_one_short_line(short_run):
    text = repr(short_run)
    assert text.startswith("Result(spec='paper-unicycle', law='kinematic', agents=5")
    assert len(text) < 200 and "\n" not in text


def test_summary_to_dataframe_has_one_row_per_agent(short_run):
    pytest.importorskip("pandas")
    df = short_run.summary.to_dataframe()
    assert df.index.name == "agent" and list(df.index) == short_run.agents
    first = short_run.summary.agents[0]
    assert df.loc["r1", "final_z_error"] == first.final_z_error
    assert "final_heading_error" in df.columns or first.final_heading_error is None


def test_to_dataframe_without_pandas_is_a_chainsym_error(short_run, monkeypatch):
    import sys
    monkeypatch.setitem(sys.modules, "pandas", None)
    with pytest.raises(chainsym.OutputError, match=r"chainsym\[pandas\]"):
        short_run.to_dataframe()
    with pytest.raises(chainsym.OutputError, match="pandas"):
        short_run.summary.to_dataframe()


# ------------------------------------------------------------------------------- sweeps

@pytest.mark.slow                  # a Dask cluster (about 20 s on a busy machine)
def test_sweep_returns_the_swept_values_as_numbers(tmp_path, gen_root, monkeypatch):
    from dask.distributed import Client, LocalCluster
    monkeypatch.setenv("CHAINSYM_GENERATED", str(gen_root))
    spec = chainsym.load_spec("paper-unicycle").with_values({"simulation.t_final": 0.1})
    with LocalCluster(n_workers=1, processes=False, threads_per_worker=1,
                      dashboard_address=None) as cluster, Client(cluster) as client:
        table = chainsym.sweep(spec, {"controller.eps": [0.3, 0.5],
                                      "controller.K": [[20, 20]]}, client=client,
                               law="kinematic", allow_unused=True)   # K: a list value
    assert [r["controller.eps"] for r in table] == [0.3, 0.5]
    assert all(r["controller.K"] == [20, 20] for r in table)
    assert all(isinstance(r["max_final_z_error"], float) for r in table)


def test_a_sweep_script_without_a_main_guard_is_one_line(tmp_path, gen_root):
    import os
    import subprocess
    import sys
    script = tmp_path / "my_sweep.py"
    script.write_text("import chainsym\n"
                      "spec = chainsym.load_spec('paper-unicycle')\n"
                      "rows = chainsym.sweep(spec, {'controller.eps': [0.3, 0.5]}, workers=1)\n")
    env = {**os.environ, "CHAINSYM_GENERATED": str(gen_root)}
    r = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                       cwd=tmp_path, env=env, timeout=120)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 1 and len(lines) == 1, r.stderr
    assert lines[0].startswith("chainsym: spec error: client: ")
    assert 'if __name__ == "__main__":' in lines[0] and "line 3" in lines[0]
    # under the guard the check passes (nothing is started here: the grid is refused first)
    script.write_text("import chainsym\n"
                      "if __name__ == '__main__':\n"
                      "    spec = chainsym.load_spec('paper-unicycle')\n"
                      "    chainsym.sweep(spec, {'controller.epz': [0.3]}, workers=1)\n")
    r = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                       cwd=tmp_path, env=env, timeout=120)
    assert "__main__" not in r.stderr and "controller.epz" in r.stderr


# ------------------------------------------------------------------ pictures and tables

def test_dense_paths_are_the_recorded_run_at_every_step(short_run, build):
    from chainsym.report.plot_context import dense_path
    spec = short_run.spec
    t, q, qd = dense_path(spec, "kinematic", build(spec, "vm"), short_run.data)
    every = spec.simulation.record_every
    assert every > 1 and q.shape[0] == (t.size) and t.size == spec.simulation.steps + 1
    recorded = short_run.data["q"][:, :, list(spec.model.position)]
    assert np.array_equal(q[::every], recorded)               # bitwise the same run
    assert np.array_equal(qd[::every], short_run.data["qd"][:, list(spec.model.position)])


def test_pictures_carry_offsets_units_and_nominal_parameters(paper_spec):
    from chainsym.report.plots import make_figures, plot_context
    from conftest import names, synthetic
    form = paper_spec.with_values({"team.agents.r2.offset": [0.0, -0.3, 0.3]})
    ctx = plot_context(form, "robust")
    assert ctx.offsets is not None and ctx.units == {"X": "m", "Y": "m", "theta": "rad"}
    data = synthetic(5, 3, "A", "robust")
    figs = make_figures(data, ("m", "I"), names(5), "robust", "A", ctx)
    err = figs["errors.png"].axes
    assert err[1].get_ylabel() == r"$\|z_j - x_d - c_j\|$" and "offsets" in err[0].get_title()
    assert len(err) == 4 and "[m]" in err[2].get_ylabel() and "[rad]" in err[3].get_ylabel()
    par = figs["parameters.png"].axes
    assert "nominal" in par[0].get_title() and par[0].get_ylabel().startswith(r"$\bar a$")
    # the plotted error is the summary's: with the offset subtracted
    z = np.asarray(data["z"])
    want = np.linalg.norm(z[:, 1] - data["xd"] - ctx.offsets[1], axis=1)
    line = err[1].get_lines()[1]
    assert np.allclose(line.get_ydata(), np.where(want > 0, want, np.nan), equal_nan=True)


def test_saturation_is_drawn_as_the_demand_against_its_limits():
    from chainsym.report.plots import PlotContext, make_figures
    from conftest import names, synthetic
    data = synthetic(3, 3, "A", "adaptive")
    data["tau_cmd"] = np.asarray(data["tau"]) * 1e3
    data["tau"] = np.clip(data["tau_cmd"], -5.0, 5.0)
    ctx = PlotContext(input_limits={0: (-5.0, 5.0), 1: (-5.0, 5.0)},
                      input_names=("tau1", "tau2"))
    ax = make_figures(data, ("m", "I"), names(3), "adaptive", "A", ctx)["inputs.png"].axes[0]
    assert "demanded" in ax.get_ylabel() and ax.get_yscale() == "log"
    assert any(ln.get_color() == "red" and ln.get_ydata()[0] == 5.0 for ln in ax.get_lines())


def test_latex_text_is_typeset_as_mathematics():
    from chainsym.report.latex import prose
    assert prose("T = S^-1") == "T = S$^{-1}$"
    assert prose("det B~ = -2*L/R**2") == r"det $\tilde B$ = -2$\,$L/$R^{2}$"
    assert prose("theta_d = 2.4 sin(t)") == r"$\theta_{d}$ = 2.4 sin(t)"
    assert "textasciicircum" not in prose("I = 5 kg m^2")


def test_check_prints_a_fix_for_every_fail_row(tmp_path, capsys):
    text = (ROOT / "specs" / "chained4.yaml").read_text()
    bad = tmp_path / "bad.yaml"
    bad.write_text(text.replace("eps: [0.15, 0.3]", "eps: [0.15, 0.18]"))
    assert main(["check", str(bad)]) == 2
    out = capsys.readouterr().out
    fails = [ln for ln in out.splitlines() if "  FAIL  " in ln]
    fixes = [ln for ln in out.splitlines() if ln.startswith("FAIL ") and ": fix: " in ln]
    assert fails and len(fixes) == len(fails) and "eps2 > 4 eps1 / 3" in fixes[0]
