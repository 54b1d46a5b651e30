"""chainsym sweep: --set/--seeds parsing, validation before any run, a LocalCluster sweep
whose rows equal the same runs done alone, resume after an interruption, and (slow) a real
`dask scheduler` with two `dask worker` processes on their own cache folder, one killed
mid-sweep."""

from __future__ import annotations

import contextlib
import csv
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from conftest import PAPER, ROOT

from chainsym.errors import OutputError, SpecError
from chainsym.sweeps.grid import combinations, parse_seeds, parse_set, split_values
from conftest import cli as _cli, cli_env as _env, one_line as _one_line

SETS = {"controller.eps": [0.3, 0.5], "controller.K": [[20, 20], [50, 50], [80, 80]]}
CLI_SETS = ["--set", "controller.eps=0.3,0.5", "--set", "controller.K=[20,20],[50,50],[80,80]"]
#: metrics that must be bitwise equal between a sweep's row and the run done alone
EXACT = ("max_final_z_error", "max_final_x_error", "t_reached", "steps")


def _rows(path: Path) -> list[dict]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


@pytest.fixture
def short(paper_spec):
    return paper_spec.with_values({"simulation.t_final": 0.2})


def test_values_split_at_bracket_depth_zero_and_parse_as_yaml():
    assert split_values("[20,20],[50,50]") == ["[20,20]", "[50,50]"]
    assert split_values("{a: 1, b: 2},'x,y',3") == ["{a: 1, b: 2}", "'x,y'", "3"]
    assert parse_set("controller.K=[20,20],[50,50]") == ("controller.K", [[20, 20], [50, 50]])
    assert parse_set("controller.eps=0.3, 0.5") == ("controller.eps", [0.3, 0.5])
    assert parse_set("simulation.dt=1e-3,[2E+1, 'x']") == ("simulation.dt", [1e-3, [20.0, "x"]])
    assert parse_seeds("4") == [0, 1, 2, 3]
    assert parse_seeds("3..5") == [3, 4, 5]
    for bad in ("x", "5..3", "0", "-1..2"):
        with pytest.raises(SpecError, match="--seeds"):
            parse_seeds(bad)
    for bad in ("controller.eps", "=1,2", "controller.eps=1,,2", "controller.K=[1,2"):
        with pytest.raises(SpecError, match="--set"):
            parse_set(bad)


def test_seed_perturbs_listed_agents_and_sets_a_counted_teams_seed(short):
    import copy

    from chainsym.specfile import build_document
    runs = combinations(short, {}, [0, 1])
    q = [[a["q0"] for a in r.spec.document["team"]["agents"]] for r in runs]
    base = [a["q0"] for a in short.document["team"]["agents"]]
    assert q[0] != q[1] and q[0] != base
    for qs in q:
        for a, b in zip(qs, base):
            assert all(abs(x - y) <= 0.05 for x, y in zip(a, b))
    again = combinations(short, {}, [0])
    assert again[0].spec.document["team"]["agents"][0]["q0"] == q[0][0]
    doc = copy.deepcopy(short.document)
    doc["team"] = {"count": 5, "initial": {"seed": 9, "box": [[-1, 1]] * 3}}
    counted = build_document(doc)
    runs = combinations(counted, {}, [3, 4])
    assert [r.spec.document["team"]["initial"]["seed"] for r in runs] == [3, 4]


@pytest.mark.slow
def test_a_bad_combination_is_one_line_exit_2_and_nothing_runs(tmp_path, gen_root):
    out = tmp_path / "sw"
    r = _cli("sweep", str(PAPER), "--set", "controller.eps=0.3,-1", "--out", str(out),
             env=_env(gen_root))
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("chainsym: spec error: ")
    assert "controller.eps=-1" in lines[0] and "Traceback" not in r.stderr
    assert not out.exists()
    r = _cli("sweep", str(PAPER), "--seeds", "2..1", env=_env(gen_root))
    assert r.returncode == 2 and "--seeds" in r.stderr
    other = tmp_path / "mine"
    other.mkdir()
    (other / "notes.txt").write_text("keep")
    r = _cli("sweep", str(PAPER), "--set", "controller.eps=0.3", "--out", str(other),
             env=_env(gen_root))
    assert r.returncode == 5 and r.stderr.startswith("chainsym: output error: ")
    assert sorted(os.listdir(other)) == ["notes.txt"]


@pytest.mark.slow
def test_local_cluster_sweep_rows_equal_the_runs_done_alone(short, tmp_path, gen_root,
                                                           monkeypatch):
    import chainsym
    from dask.distributed import Client, LocalCluster
    monkeypatch.setenv("CHAINSYM_GENERATED", str(gen_root))
    out = tmp_path / "sweep"
    with LocalCluster(n_workers=2, processes=False, threads_per_worker=1,
                      dashboard_address=None) as cluster, Client(cluster) as client:
        table = chainsym.sweep(short, SETS, seeds=4, client=client, law="kinematic", out=out,
                               allow_unused=True)
    assert len(table) == 24 and len({r["run_id"] for r in table}) == 24
    assert all(r["status"] == "complete" for r in table)
    rows = _rows(out / "runs.csv")
    assert len(rows) == 24 and {r["run_id"] for r in rows} == {r["run_id"] for r in table}
    assert {r["controller.K"] for r in rows} == {"[20, 20]", "[50, 50]", "[80, 80]"}
    settings = json.loads((out / "sweep.json").read_text())
    assert settings["runs"] == 24 and settings["seeds"] == [0, 1, 2, 3]
    assert (out / "heatmap.png").stat().st_size > 0 and (out / "errors.png").exists()
    # each row against the same run done alone (bitwise), through the API
    for run, row in zip(combinations(short, SETS, [0, 1, 2, 3]), table):
        res = chainsym.simulate(run.spec, law="kinematic")
        for k in EXACT:
            assert row[k] == getattr(res.summary, k), (run.label, k)
    csv_row = next(r for r in rows if r["run_id"] == table[5]["run_id"])
    assert float(csv_row["max_final_z_error"]) == table[5]["max_final_z_error"]
    # and one through `chainsym simulate` on the combination written as YAML
    run = combinations(short, SETS, [0, 1, 2, 3])[5]
    (tmp_path / "one.yaml").write_text(yaml.safe_dump(run.spec.document))
    r = _cli("simulate", str(tmp_path / "one.yaml"), "--law", "kinematic", "--no-plots",
             "--quiet", "--out", str(tmp_path / "one"), env=_env(gen_root))
    assert r.returncode == 0, r.stderr
    alone = json.loads((tmp_path / "one" / "summary.json").read_text())
    for k in EXACT:
        assert alone[k] == table[5][k]


def test_resume_runs_only_the_missing_rows_and_never_duplicates(short, tmp_path, gen_root,
                                                                monkeypatch):
    import chainsym
    from dask.distributed import Client, LocalCluster
    monkeypatch.setenv("CHAINSYM_GENERATED", str(gen_root))
    out = tmp_path / "sweep"
    sets = {"controller.eps": [0.3, 0.5]}
    with LocalCluster(n_workers=1, processes=False, threads_per_worker=1,
                      dashboard_address=None) as cluster, Client(cluster) as client:
        full = chainsym.sweep(short, sets, seeds=3, client=client, out=out)
        text = (out / "runs.csv").read_text().splitlines(keepends=True)
        # an interrupted sweep: 2 rows written, the third cut in the middle of its line
        (out / "runs.csv").write_text("".join(text[:3]) + text[3][:20])
        with pytest.raises(OutputError, match="--resume"):
            chainsym.sweep(short, sets, seeds=3, client=client, out=out)
        calls = []
        import chainsym.sweeps.execute as ex
        real = ex._row
        monkeypatch.setattr(ex, "_row", lambda run, res: calls.append(run) or real(run, res))
        again = chainsym.sweep(short, sets, seeds=3, client=client, out=out, resume=True)
    assert len(calls) == 4
    rows = _rows(out / "runs.csv")
    assert len(rows) == 6 and len({r["run_id"] for r in rows}) == 6
    assert [r["run_id"] for r in again] == [r["run_id"] for r in full]
    assert [r["max_final_z_error"] for r in again] == [r["max_final_z_error"] for r in full]


def test_sweep_help_shows_the_worked_example():
    r = _cli("sweep", "--help")
    assert r.returncode == 0
    assert "--set" in r.stdout and "--resume" in r.stdout and "controller.K=" in r.stdout


# ---- a real scheduler and two worker processes ---------------------------------------------
def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_rows(path: Path, n: int, proc, timeout: float = 120) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if path.exists() and len(path.read_text().splitlines()) - 1 >= n:
            return
        if proc.poll() is not None:
            raise AssertionError(f"the sweep ended early: {proc.communicate()}")
        time.sleep(0.05)
    raise AssertionError(f"fewer than {n} rows in {path} after {timeout} s")


@pytest.mark.slow
def test_real_cluster_with_its_own_cache_a_killed_worker_and_resume(tmp_path, gen_root):
    dask = Path(sys.executable).with_name("dask")
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    wcache = tmp_path / "worker-cache"
    procs = []
    spec_args = [str(PAPER), *CLI_SETS, "--set", "simulation.t_final=3", "--seeds", "4",
                 "--law", "kinematic", "--allow-unused", "--quiet"]
    try:
        procs.append(subprocess.Popen([str(dask), "scheduler", "--host", "127.0.0.1",
                                       "--port", str(port), "--no-dashboard"],
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        workers = []
        for i in range(2):
            w = subprocess.Popen([str(dask), "worker", address, "--nthreads", "1",
                                  "--nworkers", "1", "--no-nanny", "--no-dashboard"],
                                 env=_env(wcache / str(i)), cwd=tmp_path,
                                 stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            workers.append(w)
            procs.append(w)
        local = tmp_path / "local"
        r = _cli("sweep", *spec_args, "--workers", "2", "--out", str(local),
                 env=_env(gen_root))
        assert r.returncode == 0, r.stderr
        remote = tmp_path / "remote"
        client = subprocess.Popen([sys.executable, "-m", "chainsym", "sweep", *spec_args,
                                   "--scheduler", address, "--out", str(remote)],
                                  env=_env(gen_root), cwd=ROOT, stdout=subprocess.PIPE,
                                  stderr=subprocess.PIPE, text=True)
        procs.append(client)
        _wait_rows(remote / "runs.csv", 3, client)
        workers[0].kill()                              # a worker dies mid-sweep
        out, err = client.communicate(timeout=300)
        assert client.returncode == 0, err
        # the artifact reached the workers' own cache folders (not the client's)
        assert list(wcache.glob("1/paper-unicycle/*/manifest.json"))
        _same_table(local / "runs.csv", remote / "runs.csv")
        # interrupt the client, then --resume
        again = tmp_path / "again"
        client = subprocess.Popen([sys.executable, "-m", "chainsym", "sweep", *spec_args,
                                   "--scheduler", address, "--out", str(again)],
                                  env=_env(gen_root), cwd=ROOT, stdout=subprocess.PIPE,
                                  stderr=subprocess.PIPE, text=True)
        procs.append(client)
        _wait_rows(again / "runs.csv", 2, client)
        client.send_signal(signal.SIGINT)
        out, err = client.communicate(timeout=120)
        assert client.returncode == 130, err
        assert "--resume" in _one_line(err, warnings_ok=True)   # K: allowed, warned
        kept = len(_rows(again / "runs.csv"))
        assert 2 <= kept < 24
        r = _cli("sweep", *spec_args, "--scheduler", address, "--out", str(again),
                 "--resume", env=_env(gen_root))
        assert r.returncode == 0, r.stderr
        _same_table(local / "runs.csv", again / "runs.csv")
    finally:
        for p in reversed(procs):
            if p.poll() is None:
                p.terminate()
                try:
                    p.wait(10)
                except subprocess.TimeoutExpired:
                    p.kill()


def _same_table(a: Path, b: Path) -> None:
    ra, rb = _rows(a), _rows(b)
    assert len(ra) == len(rb) == 24
    assert len({r["run_id"] for r in rb}) == 24
    by_id = {r["run_id"]: r for r in rb}
    for row in ra:
        other = by_id[row["run_id"]]
        for k, v in row.items():
            if k != "wall_time_s":
                assert other[k] == v, (row["run_id"], k)


@pytest.mark.slow
def test_a_diverging_run_is_a_failed_row_not_an_aborted_sweep(short, tmp_path, gen_root):
    out = tmp_path / "sw"
    r = _cli("sweep", str(PAPER), "--set", "simulation.t_final=1", "--set",
             "simulation.dt=1e-3,0.05", "--law", "kinematic", "--workers", "1", "--quiet",
             "--out", str(out), env=_env(gen_root))
    assert r.returncode == 3, r.stderr
    assert r.stderr.strip().startswith("chainsym: simulation error: 1 of 2 runs")
    rows = {row["simulation.dt"]: row for row in _rows(out / "runs.csv")}
    assert set(rows) == {"0.001", "0.05"}
    assert rows["0.001"]["status"] == "complete" and rows["0.001"]["reason"] == ""
    assert rows["0.05"]["status"] == "failed"
    # the closed-loop check names the step as the cause, the non-finite state its symptom
    assert rows["0.05"]["reason"].startswith("the step is too large for the closed loop")
    assert "non-finite state at t = " in rows["0.05"]["reason"]
    assert "simulation.dt=0.05" in (out / "failures.txt").read_text()


def test_runs_parquet_holds_the_table_where_pyarrow_is_installed(short, tmp_path, gen_root,
                                                                monkeypatch):
    pq = pytest.importorskip("pyarrow.parquet")
    import chainsym
    from dask.distributed import Client, LocalCluster
    monkeypatch.setenv("CHAINSYM_GENERATED", str(gen_root))
    with LocalCluster(n_workers=1, processes=False, threads_per_worker=1,
                      dashboard_address=None) as cluster, Client(cluster) as client:
        table = chainsym.sweep(short, {"controller.eps": [0.3, 0.5]}, client=client,
                               out=tmp_path / "sw")
    got = pq.read_table(tmp_path / "sw" / "runs.parquet").to_pydict()
    assert sorted(got["run_id"]) == sorted(r["run_id"] for r in table)


def test_a_lossy_networks_seeds_are_realisations_of_its_losses(tmp_path, gen_root,
                                                               monkeypatch):
    """--seeds also sets network.seed of a network that loses messages (unless the sweep
    sets network.seed), and the rows carry the engine's message counts."""
    import chainsym
    from dask.distributed import Client, LocalCluster
    spec = chainsym.load_spec(ROOT / "specs" / "chained4-network.yaml").with_simulation(t_final=1.0)
    runs = combinations(spec, {"network.loss": [0.3]}, [0, 1])
    assert [r.spec.network.seed for r in runs] == [0, 1]
    fixed = combinations(spec, {"network.seed": [7]}, [0, 1])
    assert [r.spec.network.seed for r in fixed] == [7, 7]
    monkeypatch.setenv("CHAINSYM_GENERATED", str(gen_root))
    with LocalCluster(n_workers=1, processes=False, threads_per_worker=1,
                      dashboard_address=None) as cluster, Client(cluster) as client:
        table = chainsym.sweep(spec, {"network.loss": [0.3]}, seeds=2, client=client,
                               out=tmp_path / "sweep")
    for run, row in zip(runs, table):
        res = chainsym.simulate(run.spec)
        assert row["messages"] == res.summary.messages > 0
        assert row["messages_lost"] == res.summary.messages_lost
    assert table[0]["messages_lost"] != table[1]["messages_lost"]


# --- the sweep folder is the sweep's alone (red-team round 2, reproductions 1, 2, 8, 9, 11)

def _store(folder, resume=False, law="kinematic", spec_hash="h1", seeds=None):
    from chainsym.sweeps.store import RunsFile, identity
    return RunsFile(folder, ["controller.eps"], resume,
                    identity(spec_hash, law, ["controller.eps"], [["0.3"]], seeds))


def _tree(folder: Path) -> dict:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


def test_resume_on_a_foreign_runs_csv_refuses_and_changes_no_byte(tmp_path):
    u = tmp_path / "u"
    u.mkdir()
    (u / "runs.csv").write_bytes(b"name,score\nalice,10\nbob,20")      # no final newline
    before = _tree(u)
    r = _cli("sweep", str(PAPER), "--set", "controller.eps=0.3", "--out", str(u), "--resume")
    assert r.returncode == 5, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "marker" in r.stderr
    assert _tree(u) == before


@pytest.mark.parametrize("names", [["failures.txt", "heatmap.png", "errors.png", "sweep.json",
                                    "runs.parquet"], ["runs.csv"], ["notes.txt"]])
def test_out_refuses_a_folder_of_files_named_like_a_sweeps(tmp_path, names):
    u = tmp_path / "u"
    u.mkdir()
    for n in names:
        (u / n).write_bytes(b"the user's own " + n.encode())
    before = _tree(u)
    for resume in (False, True):
        with pytest.raises(OutputError, match="did not write as a sweep"):
            _store(u, resume=resume)
    assert _tree(u) == before


def test_a_marked_folder_resumes_only_the_same_spec_law_and_grid(tmp_path):
    out = tmp_path / "s"
    s = _store(out)
    s.close()
    assert (out / ".chainsym-sweep.json").is_file()
    assert not (out / ".chainsym-sweep.lock").exists()
    with pytest.raises(OutputError, match="--resume"):
        _store(out)
    before = _tree(out)
    for kw, what in [({"spec_hash": "h2"}, "another spec"), ({"law": "adaptive"}, "law"),
                     ({"seeds": [0, 1]}, "grid")]:
        with pytest.raises(OutputError, match=what):
            _store(out, resume=True, **kw)
    assert _tree(out) == before
    _store(out, resume=True).close()


def test_a_second_writer_of_one_sweep_folder_is_refused_while_the_first_holds_it(tmp_path):
    out = tmp_path / "s"
    first = _store(out)
    try:
        with pytest.raises(OutputError, match="another chainsym sweep"):
            _store(out, resume=True)
    finally:
        first.close()
    _store(out, resume=True).close()


def test_resume_reads_a_cut_row_only_after_checking_and_refuses_bytes_not_utf8(tmp_path):
    out = tmp_path / "s"
    s = _store(out)
    s.append({"run_id": "a" * 12, "controller.eps": "0.3", "status": "complete"})
    s.append({"run_id": "b" * 12, "controller.eps": "0.3", "status": "failed",
              "reason": "x"})
    s.close()
    csv_path = out / "runs.csv"
    whole = csv_path.read_bytes()
    csv_path.write_bytes(whole + b"cccccccccccc,0.")          # a row cut by a kill
    s = _store(out, resume=True)
    s.close()
    assert csv_path.read_bytes() == whole
    assert s.done == {"a" * 12}              # a failed row is run again by --resume
    csv_path.write_bytes(whole + b"\xff\n")
    before = _tree(out)
    with pytest.raises(OutputError, match="not UTF-8"):
        _store(out, resume=True)
    assert _tree(out) == before


def test_a_value_given_twice_is_a_spec_error(short):
    with pytest.raises(SpecError, match="given twice"):
        combinations(short, {"controller.eps": [0.3, 0.3]}, None)


@pytest.mark.parametrize("answer", [None, b"HTTP/1.1 200 OK\r\nContent-Length: 5\r\n\r\nhello"])
def test_a_scheduler_that_never_answers_or_speaks_http_is_a_spec_error_in_seconds(
        answer, monkeypatch):
    """A server that accepts and stays silent (or answers HTTP) ends in one SpecError
    within CHAINSYM_SCHEDULER_TIMEOUT plus a little, not in a hang or a MemoryError."""
    import threading
    from chainsym.sweeps.connect import connect as _connect
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(4)
    held = []

    def serve():
        while True:
            try:
                c, _ = srv.accept()
            except OSError:
                return
            held.append(c)
            if answer:
                with contextlib.suppress(OSError):
                    c.recv(65536)
                    c.sendall(answer * 4)

    threading.Thread(target=serve, daemon=True).start()
    monkeypatch.setenv("CHAINSYM_SCHEDULER_TIMEOUT", "1")
    t0 = time.monotonic()
    try:
        with pytest.raises(SpecError, match="--scheduler") as err:
            _connect(f"tcp://127.0.0.1:{srv.getsockname()[1]}")
    finally:
        srv.close()
        for c in held:
            c.close()
    assert time.monotonic() - t0 < 15
    assert "\n" not in str(err.value) and "MemoryError" not in str(err.value)


def test_set_values_are_read_by_the_spec_loader_with_its_schema_and_limits():
    assert parse_set("simulation.t_final=1:30")[1] == ["1:30"]       # YAML 1.2: no base 60
    assert parse_set("x=yes,1_0,1e-3")[1] == ["yes", "1_0", 0.001]
    for bad in ["controller.eps=&a [*a]", "controller.eps=" + "[" * 30000,
                "controller.eps=" + "9" * 5000]:
        with pytest.raises(SpecError, match="--set"):
            parse_set(bad)


def test_grids_and_seed_ranges_are_bounded_before_any_work(short):
    for text in ["1000000000", "5..99999999999999999999"]:
        with pytest.raises(SpecError, match="--seeds"):
            parse_seeds(text)
    many = {"controller.eps": [0.3 + i * 1e-3 for i in range(400)],
            "simulation.dt": [1e-3 * (i + 1) for i in range(400)]}
    t0 = time.monotonic()
    with pytest.raises(SpecError, match="160,000 runs"):
        combinations(short, many, None)
    assert time.monotonic() - t0 < 2


def test_a_sweep_that_fails_before_its_first_run_leaves_no_folder(short, tmp_path,
                                                                  monkeypatch):
    import chainsym
    import chainsym.sweeps.execute as ex
    from chainsym.errors import BuildError

    def no_build(*a, **k):
        raise BuildError("no C compiler found", "install one")
    monkeypatch.setattr("chainsym.pipeline.build", no_build)
    out = tmp_path / "new" / "sweep"
    with pytest.raises(BuildError):
        chainsym.sweep(short, {"controller.eps": [0.3]}, out=out)
    assert not out.exists()
    kept = tmp_path / "empty"
    kept.mkdir()
    with pytest.raises(BuildError):
        ex.sweep(short, {"controller.eps": [0.3]}, out=kept)
    assert kept.is_dir() and list(kept.iterdir()) == []       # the user's folder stays


def test_a_sweep_from_a_deleted_folder_is_one_output_error(tmp_path, monkeypatch):
    from chainsym.sweeps.execute import _client
    gone = tmp_path / "gone"
    gone.mkdir()
    monkeypatch.chdir(gone)
    gone.rmdir()
    with pytest.raises(OutputError, match="current folder no longer exists"):
        _client(None, 1)


@pytest.mark.slow
def test_sigterm_during_a_sweep_is_one_line_exit_143_naming_resume(tmp_path, gen_root):
    out = tmp_path / "sw"
    proc = subprocess.Popen([sys.executable, "-m", "chainsym", "sweep", str(PAPER),
                             "--set", "controller.eps=0.3,0.35,0.4,0.45,0.5,0.55",
                             "--set", "simulation.t_final=2", "--workers", "1", "--quiet",
                             "--out", str(out)], cwd=ROOT, env=_env(gen_root),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline and not (out / "runs.csv").exists():
        time.sleep(0.2)
    time.sleep(1.0)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, err
    line = _one_line(err)
    assert "SIGTERM" in line and "--resume" in line
