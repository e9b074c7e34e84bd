"""Campaigns on the real engine: serial, a 2-worker LocalCluster and a ``dask scheduler`` with
``dask worker`` processes started here on 127.0.0.1 give the same table; a worker killed while it
runs a job loses no job; a campaign killed mid-way resumes to the same table; bad specs and an
unreachable scheduler are one line, exit 2.

The jobs are tiny (one UAS, two or four slots of a slot sweep, a short PID track) so the whole file
costs little more than the clusters' start-up. Tables are compared cell by cell except the
``*wall_s`` timing columns (the only ones that may differ: everything else is a function of the job).
"""

from __future__ import annotations

import contextlib
import csv
import json
import os
import signal
import socket
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from lawn_swipt.campaign.engine import EngineOptions, run_campaign
from lawn_swipt.campaign.results import campaign_status, collect_rows, write_table
from lawn_swipt.campaign.spec import CampaignSpecError, load_spec, parse_spec
from protocol.scenario_load import load_scenario, scenario_to_dict
from tests.waits import scaled_s, wait_until

ROOT = Path(__file__).resolve().parents[1]
DASK = Path(sys.executable).parent / "dask"


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), env.get("PYTHONPATH", "")) if p)
    return env


@pytest.fixture(scope="module")
def specs(tmp_path_factory) -> dict[str, Path]:
    """A one-UAS scenario file and three small specs beside it."""
    folder = tmp_path_factory.mktemp("specs")
    data = scenario_to_dict(load_scenario(None))
    data["uas"] = data["uas"][:1]
    (folder / "one.yaml").write_text(yaml.safe_dump(data, sort_keys=False))
    data["uas"][0]["destination_m"] = [420.0, 150.0]  # a short flight from its start at (500, 230)
    (folder / "short.yaml").write_text(yaml.safe_dump(data, sort_keys=False))
    sweep = {
        "kind": "slot-sweep",
        "scenarios": ["one.yaml"],
        "seeds": [0],
        "schemes": ["mrt", "exact"],
        "grid": {"base_station.pmax_dbm": [30, 40]},
        "options": {"stride": 150, "max_slots": 2},
    }
    track = {"kind": "track", "scenarios": ["one.yaml"], "seeds": [0, 1], "controllers": ["pid"]}
    longer = {**sweep, "schemes": ["exact"], "grid": {"base_station.pmax_dbm": [25, 30, 35, 40]}}
    longer["options"] = {"stride": 60, "max_slots": 3}
    out = {}
    for name, spec in (("sweep", sweep), ("track", track), ("longer", longer)):
        out[name] = folder / f"{name}.yaml"
        out[name].write_text(yaml.safe_dump(spec, sort_keys=False))
    return out


def _table(folder: Path) -> list[dict[str, str]]:
    path = write_table(folder, fmt="csv")
    with path.open() as fh:
        return [{k: v for k, v in row.items() if not k.endswith("wall_s")} for row in csv.DictReader(fh)]


def _run(spec_path: Path, out: Path, **options) -> object:
    spec = load_spec(spec_path)
    return run_campaign(spec, str(spec_path), spec_path.read_text(), out, EngineOptions(progress=False, **options))


@pytest.fixture(scope="module")
def oracle(specs, tmp_path_factory) -> dict[str, list[dict[str, str]]]:
    """Every spec run serially in this process (``--workers 0``): the tables the clusters must give."""
    tables = {}
    for name, path in specs.items():
        out = tmp_path_factory.mktemp(f"serial-{name}")
        _run(path, out, workers=0)
        tables[name] = _table(out)
    return tables


def test_serial_table_has_the_axes_and_one_row_per_slot_or_uas(oracle):
    sweep, track = oracle["sweep"], oracle["track"]
    assert len(sweep) == 2 * 2 * 2  # schemes x pmax x slots
    assert {(r["scheme"], r["base_station.pmax_dbm"]) for r in sweep} == {
        (s, p) for s in ("mrt", "exact") for p in ("30", "40")
    }
    assert all(r["status"] == "done" and r["scenario"] == "one.yaml" and r["served_set"] == "1" for r in sweep)
    assert [(r["seed"], r["uas_id"], r["controller"]) for r in track] == [("0", "1", "pid"), ("1", "1", "pid")]
    assert all(float(r["rmse_m"]) > 0 and r["arrived"] == "true" for r in track)


def test_local_cluster_gives_the_serial_table(specs, oracle, tmp_path):
    out = _run(specs["sweep"], tmp_path, workers=2)
    assert (out.total, out.done, out.failed) == (4, 4, 0)
    assert _table(tmp_path) == oracle["sweep"]
    again = _run(specs["sweep"], tmp_path, workers=0)  # everything done: resumes to nothing
    assert (again.skipped, again.done) == (4, 0)


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """A ``dask scheduler`` and two ``dask worker`` processes (no nanny) on 127.0.0.1 ephemeral ports."""
    folder = tmp_path_factory.mktemp("cluster")
    sched_file = folder / "scheduler.json"
    procs = {}
    env = _env()
    common = ["--no-dashboard"]
    procs["scheduler"] = subprocess.Popen(
        [str(DASK), "scheduler", "--host", "127.0.0.1", "--port", "0", "--scheduler-file", str(sched_file), *common],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=(folder / "scheduler.log").open("w"),
    )

    def _address() -> str | None:  # the scheduler writes its file non-atomically: wait for a whole one
        with contextlib.suppress(OSError, yaml.YAMLError):
            data = yaml.safe_load(sched_file.read_text())
            return data.get("address") if isinstance(data, dict) else None
        return None

    wait_until(lambda: _address() is not None, 60, "the scheduler file")
    for name in ("wA", "wB"):
        procs[name] = subprocess.Popen(
            [
                str(DASK),
                "worker",
                "--scheduler-file",
                str(sched_file),
                "--nthreads",
                "1",
                "--no-nanny",
                "--name",
                name,
                "--host",
                "127.0.0.1",
                *common,
            ],
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=(folder / f"{name}.log").open("w"),
        )
    from distributed import Client

    address = _address()
    with Client(address, timeout="30s", set_as_default=False) as client:
        client.wait_for_workers(2, timeout=scaled_s(60))
        yield address, client, procs
    for proc in reversed(list(procs.values())):
        if proc.poll() is None:
            proc.terminate()
    for proc in procs.values():
        try:
            proc.wait(timeout=scaled_s(20))
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def test_scheduler_and_workers_give_the_serial_tables(specs, oracle, cluster, tmp_path):
    address, _, _ = cluster
    for name in ("sweep", "track"):
        out = _run(specs[name], tmp_path / name, scheduler=address)
        assert out.failed == 0
        assert _table(tmp_path / name) == oracle[name], name


def test_worker_killed_mid_campaign_loses_no_job(specs, oracle, cluster, tmp_path):
    """On the first result, the worker with a job in progress is killed (SIGKILL): the scheduler runs
    that job again on the other worker, and every job is done with the serial values."""
    address, client, procs = cluster
    killed: dict[str, object] = {}

    def kill_a_busy_worker(record: dict) -> None:
        if killed:
            return
        names = {addr: info["name"] for addr, info in client.scheduler_info()["workers"].items()}
        busy = [names[a] for a, tasks in client.processing().items() if tasks and a in names]
        if busy:
            killed["name"] = busy[0]
            killed["tasks"] = next(t for a, t in client.processing().items() if names.get(a) == busy[0])
            procs[busy[0]].send_signal(signal.SIGKILL)
            procs[busy[0]].wait(timeout=scaled_s(20))

    spec = load_spec(specs["longer"])
    text = specs["longer"].read_text()
    out = run_campaign(
        spec, "longer", text, tmp_path, EngineOptions(scheduler=address, progress=False), kill_a_busy_worker
    )
    assert killed, "no worker had a job in progress at the first result"
    assert (out.total, out.done, out.failed) == (4, 4, 0)
    assert campaign_status(tmp_path) == {"done": 4, "failed": 0, "pending": 0, "total": 4}
    assert _table(tmp_path) == oracle["longer"]


def test_interrupted_campaign_resumes_to_the_same_table(specs, oracle, tmp_path):
    """``campaign run`` killed (SIGKILL) after its first job file: the files written are whole, the
    rest pending; a second run skips the done ones and the table equals the uninterrupted one."""
    cmd = [sys.executable, "-m", "lawn_swipt", "campaign", "run", str(specs["longer"]), "--out", str(tmp_path)]
    proc = subprocess.Popen([*cmd, "--workers", "0", "--no-progress"], env=_env(), stdout=subprocess.DEVNULL)
    try:
        wait_until(lambda: any((tmp_path / "jobs").glob("*.json")) or proc.poll() is not None, 120, "a job file")
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait(timeout=scaled_s(20))
    before = campaign_status(tmp_path)
    assert before["done"] >= 1 and before["pending"] >= 1 and before["failed"] == 0, before
    assert all(json.loads(p.read_text())["status"] == "done" for p in (tmp_path / "jobs").glob("*.json"))
    out = _run(specs["longer"], tmp_path, workers=0)
    assert out.skipped == before["done"] and out.done == 4 - before["done"]
    assert _table(tmp_path) == oracle["longer"]


def _refused(data: dict, tmp_path: Path) -> str:
    with pytest.raises(CampaignSpecError) as err:
        parse_spec(data, "s.yaml", tmp_path)
    return str(err.value)


@pytest.mark.parametrize(
    ("data", "expected"),
    [
        ({"kind": "track", "sedes": [0]}, "s.yaml: sedes: unknown key"),
        ({"kind": "flight"}, "s.yaml: kind: must be one of"),
        ({"kind": "track", "grid": {"base_station.pmax_dbn": [30]}}, "s.yaml: grid.base_station.pmax_dbn: names no"),
        ({"kind": "track", "grid": {"base_station": [30]}}, "s.yaml: grid.base_station: names a section"),
        ({"kind": "track", "grid": {}}, "s.yaml: grid: is empty"),
        ({"kind": "track", "grid": {"base_station.pmax_dbm": []}}, "s.yaml: grid.base_station.pmax_dbm: must not be"),
        ({"kind": "track", "grid": {"link.target_eps": [1e-3, 2.0]}}, "s.yaml: grid.link.target_eps[1]: must be <"),
        (
            {"kind": "track", "grid": {"base_station.n_antennas": [4, 2.5]}},
            "grid.base_station.n_antennas[1]: must be an",
        ),
        ({"kind": "track", "schemes": ["exact"]}, "s.yaml: schemes: not used by kind track"),
        ({"kind": "slot-sweep", "schemes": ["best"]}, "s.yaml: schemes[0]: must be one of"),
        ({"kind": "track", "controllers": ["mpc-N0"]}, "s.yaml: controllers[0]: must be one of"),
        ({"kind": "track", "seeds": {"count": 0}}, "s.yaml: seeds.count: must be an integer >= 1"),
        ({"kind": "track", "scenarios": ["missing.yaml"]}, "s.yaml: scenarios[0]: cannot read scenario"),
        ({"kind": "slot-sweep", "options": {"strid": 2}}, "s.yaml: options.strid: unknown option"),
    ],
)
def test_bad_spec_is_one_line_naming_the_spec_path(data, expected, tmp_path):
    message = _refused(data, tmp_path)
    assert expected in message and "\n" not in message, message


def test_bad_spec_and_unreachable_scheduler_exit_2_with_one_line(tmp_path, specs):
    bad = tmp_path / "bad.yaml"
    bad.write_text("kind: track\ngrid:\n  wind.gust_sigma_mps: [-1]\n")
    base = [sys.executable, "-m", "lawn_swipt", "campaign", "run"]
    done = subprocess.run([*base, str(bad), "--out", str(tmp_path / "o")], capture_output=True, text=True, env=_env())
    assert done.returncode == 2 and done.stderr.count("\n") == 1, done.stderr
    assert "grid.wind.gust_sigma_mps[0]" in done.stderr and not (tmp_path / "o").exists()
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # closed again below: nothing listens there
    args = [str(specs["track"]), "--out", str(tmp_path / "p"), "--scheduler", f"tcp://127.0.0.1:{port}"]
    done = subprocess.run([*base, *args], capture_output=True, text=True, env=_env(), timeout=scaled_s(120))
    assert done.returncode == 2 and done.stderr.count("\n") == 1, done.stderr
    assert f"--scheduler tcp://127.0.0.1:{port}: cannot reach it" in done.stderr


def test_collect_rows_of_a_pending_campaign_lists_every_job(specs, tmp_path):
    """A campaign folder whose jobs have not run yet: one pending row per job, with its axes."""
    spec = load_spec(specs["sweep"])
    from lawn_swipt.campaign.jobs import expand_jobs
    from lawn_swipt.campaign.results import campaign_header, write_campaign

    jobs = list(expand_jobs(spec))
    write_campaign(tmp_path, "", campaign_header(spec, "sweep", jobs))
    columns, rows = collect_rows(tmp_path)
    assert columns[:9] == [
        "key",
        "status",
        "kind",
        "scenario",
        "seed",
        "scheme",
        "controller",
        "base_station.pmax_dbm",
        "error",
    ]
    assert [r["status"] for r in rows] == ["pending"] * 4


def test_track_seeds_and_sweep_fronts_write_their_files(specs, tmp_path):
    """The thin fronts on the engine (in this process: --workers 0) keep their output files."""
    from lawn_swipt.cli import main

    one = str(specs["sweep"].parent / "one.yaml")
    plot = tmp_path / "cdf.png"
    short = str(specs["sweep"].parent / "short.yaml")
    assert main(["track", short, "--seeds", "1", "--workers", "0", "--no-progress", "--plot", str(plot)]) == 0
    with plot.with_suffix(".csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert sorted(r["controller"] for r in rows) == ["lqr", "mpc-N10", "mpc-N20", "pid"] and plot.exists()
    args = ["sweep", "pmax", "--scenario", one, "--schemes", "mrt", "--stride", "300", "--workers", "0"]
    assert main([*args, "--no-progress", "--out", str(tmp_path / "sw"), "--campaign", str(tmp_path / "c")]) == 0
    with (tmp_path / "sw" / "pmax.csv").open() as fh:
        assert [r["pmax"] for r in csv.DictReader(fh)] == ["25.0", "30.0", "35.0", "40.0", "45.0"]
    assert (tmp_path / "sw" / "pmax.png").exists()
    assert campaign_status(tmp_path / "c") == {"done": 5, "failed": 0, "pending": 0, "total": 5}


def test_a_job_that_raises_is_kept_failed_with_its_traceback(tmp_path, capsys):
    """Values valid alone but not together (horizon x dt > the stream's duration) fail in the job:
    the campaign finishes, the record keeps the error and traceback, run exits 3, status lists it;
    the same folder refuses another spec."""
    from lawn_swipt.cli import main

    spec = tmp_path / "s.yaml"
    grid = "grid:\n  control.horizon: [50]\n  stream.max_duration_s: [4.0]\n"
    spec.write_text("kind: slot-sweep\nschemes: [mrt]\n" + grid)
    out = tmp_path / "c"
    assert main(["campaign", "run", str(spec), "--out", str(out), "--workers", "0", "--no-progress"]) == 3
    (record,) = [json.loads(p.read_text()) for p in (out / "jobs").glob("*.json")]
    assert record["status"] == "failed" and record["error"].startswith("ScenarioError: control.horizon")
    assert "Traceback" in record["traceback"] and "with_overrides" in record["traceback"]
    assert main(["campaign", "status", str(out)]) == 0
    assert f"failed {record['key']}: ScenarioError" in capsys.readouterr().out
    (row,) = collect_rows(out)[1]
    assert (row["status"], row["control.horizon"], row["error"]) == ("failed", 50, record["error"])
    spec.write_text("kind: slot-sweep\nschemes: [exact]\n" + grid)
    assert main(["campaign", "run", str(spec), "--out", str(out), "--workers", "0"]) == 2
    assert "holds another campaign" in capsys.readouterr().err


def test_parquet_table_holds_the_csv_table_typed(specs, oracle, tmp_path):
    """`collect` with pyarrow (the test extra installs it) writes the same table as Parquet, typed."""
    pq = pytest.importorskip("pyarrow.parquet")
    _run(specs["sweep"], tmp_path, workers=0)
    assert write_table(tmp_path).suffix == ".parquet"  # auto picks Parquet when pyarrow imports
    table = pq.read_table(tmp_path / "table.parquet")
    rows = [{k: v for k, v in row.items() if not k.endswith("wall_s")} for row in table.to_pylist()]
    assert table.schema.field("seed").type == "int64" and table.schema.field("sum_harvest_w").type == "double"
    assert len(rows) == len(oracle["sweep"])
    for got, want in zip(rows, oracle["sweep"], strict=True):
        assert set(got) == set(want)
        for column, text in want.items():
            value = got[column]
            if value is None:
                assert text == "", column
            elif isinstance(value, bool):
                assert text == ("true" if value else "false"), column
            elif isinstance(value, float):
                assert value == float(text), column  # CSV holds repr(float): exact round trip
            else:
                assert str(value) == text, column
