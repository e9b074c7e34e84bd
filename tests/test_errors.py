"""User errors are one line and exit 2; anything else is a bug with its traceback (exit 1);
Ctrl-C, SIGTERM and SIGHUP stop a run with every log finished and nothing left running; a vehicle counts hostile field values but a
handler bug surfaces."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import gcs_bs.main as gcs_main
import lawn_swipt.cli as cli
import logs.summary
import uas_sim.main as uas_main
from logs import read_mcap_file
from logs.reader import open_run
from logs.records import CountersRecord, LandedRecord, LinkDrawRecord, SummaryRecord, TruthRecord
from protocol import load_scenario
from protocol.mavlink import MavCodec, UdpTransport
from uas_sim.vehicle import VehicleConfig, VehicleSim

ROOT = Path(__file__).resolve().parents[1]


def _one_error_line(err: str, prefix: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(prefix) and "Traceback" not in err, err
    return lines[0]


# ---------------------------------------------------------------- user errors: exit 2, one line


def test_user_error_is_one_line_and_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["summary", str(tmp_path / "missing")]) == 2
    line = _one_error_line(capsys.readouterr().err, "lawn-swipt summary: error: ")
    assert "no such run directory" in line
    (tmp_path / "empty").mkdir()  # a directory that is no run: the reader's user error
    assert cli.main(["summary", str(tmp_path / "empty")]) == 2
    assert "holds no MCAP files" in _one_error_line(capsys.readouterr().err, "lawn-swipt summary: error: ")


def test_process_mains_exit_2_on_bad_input(capsys: pytest.CaptureFixture[str]) -> None:
    assert uas_main.main(["--id", "99", "--gcs", "127.0.0.1:9"]) == 2
    assert "--id 99: no such UAS" in _one_error_line(capsys.readouterr().err, "uas_sim: error: ")
    assert uas_main.main(["--id", "1", "--gcs", "127.0.0.1:9", "--failsafe-s", "0"]) == 2
    assert "--failsafe-s" in _one_error_line(capsys.readouterr().err, "uas_sim: error: ")
    assert gcs_main.main(["--lost-after-s", "0", "--signing", "off"]) == 2
    assert "--lost-after-s" in _one_error_line(capsys.readouterr().err, "gcs_bs: error: ")


# ---------------------------------------------------------------- bugs: traceback, exit 1


def test_internal_bug_shows_its_traceback_and_exit_1(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    def broken(run_dir: object) -> None:
        raise RuntimeError("a broken invariant")

    monkeypatch.setattr(logs.summary, "summarise_run", broken)
    assert cli.main(["summary", str(tmp_path)]) == 1
    err = capsys.readouterr().err
    assert err.startswith("lawn-swipt summary: internal error (a bug")
    assert "Traceback (most recent call last):" in err and "RuntimeError: a broken invariant" in err
    assert "in broken" in err  # the frame that raised is shown


def test_a_package_base_error_that_is_not_a_user_error_is_a_bug(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from logs.errors import LogError

    def broken(run_dir: object) -> None:
        raise LogError("log x is closed")  # an internal misuse, not the user's input

    monkeypatch.setattr(logs.summary, "summarise_run", broken)
    assert cli.main(["summary", str(tmp_path)]) == 1
    assert "Traceback" in capsys.readouterr().err


# ---------------------------------------------------------------- Ctrl-C


def test_keyboard_interrupt_propagates_in_process_and_is_130_from_the_script(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    def interrupted(run_dir: object) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(logs.summary, "summarise_run", interrupted)
    with pytest.raises(KeyboardInterrupt):  # an in-process caller is stopped too, not handed a status
        cli.main(["summary", str(tmp_path)])
    monkeypatch.setattr(sys, "argv", ["lawn-swipt", "summary", str(tmp_path)])
    with pytest.raises(SystemExit) as done:
        cli.console_main()
    assert done.value.code == 130
    assert capsys.readouterr().err.strip() == "lawn-swipt: interrupted"


def _proc_stat(pid: int) -> tuple[int, str, int] | None:
    """(parent pid, state, start time) of a live process from /proc, None once it is gone."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = text[text.rindex(")") + 2 :].split()  # after "pid (comm) "
    return int(fields[1]), fields[0], int(fields[19])


def _descendants(root: int) -> dict[int, int]:
    """Every live descendant of ``root``: pid -> start time (so a reused pid is not mistaken for it)."""
    stats = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit() and (st := _proc_stat(int(entry.name))) is not None:
            stats[int(entry.name)] = st
    out: dict[int, int] = {}
    frontier = [root]
    while frontier:
        parent = frontier.pop()
        for pid, (ppid, _, start) in stats.items():
            if ppid == parent and pid not in out:
                out[pid] = start
                frontier.append(pid)
    return out


def _as_from_a_terminal() -> None:
    """In the child: the signal dispositions a shell gives a foreground command. A background job
    of a non-interactive shell inherits SIGINT ignored, and nohup ignores SIGHUP; the launcher
    rightly keeps an inherited ignore (as every Unix tool does), so the test sets the defaults."""
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, signal.SIG_DFL)


@pytest.mark.parametrize(
    ("sig", "to_group", "status"),
    [
        (signal.SIGINT, True, 130),
        (signal.SIGTERM, False, 143),
        (signal.SIGHUP, False, 129),
        (signal.SIGHUP, True, 129),
    ],
    ids=["ctrl-c", "kill-term", "kill-hup", "hangup"],
)
def test_signals_stop_a_sitl_run_with_every_log_finished(
    tmp_path: Path, sig: signal.Signals, to_group: bool, status: int
) -> None:
    """SIGTERM or SIGHUP to ``lawn-swipt run`` alone (``kill``; SIGINT alone takes the path of
    SIGTERM with Python's own KeyboardInterrupt), or SIGINT / SIGHUP to its
    whole process group (a terminal's Ctrl-C, a closed terminal): the launcher tears the run down
    (each process finishes its log, none is left, no traceback anywhere) and exits 128 + the
    signal. Signalled alone, the launcher stops the GCS first, which lands every vehicle; the
    summary counts no slot after the end."""
    out = tmp_path / "run"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH")) if p)}
    proc = subprocess.Popen(
        [sys.executable, "-m", "lawn_swipt", "run", "--out", str(out), "--signing", "off", "--realtime"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        start_new_session=True,
        preexec_fn=_as_from_a_terminal,
    )
    try:
        deadline = time.monotonic() + 120
        # flying: the vehicles have logged their first slot (each vehicle file exists)
        while time.monotonic() < deadline and len(list(out.glob("uas*.mcap.partial"))) < 3:
            assert proc.poll() is None, proc.communicate()
            time.sleep(0.2)
        time.sleep(1.0)
        children = _descendants(proc.pid)  # the GCS, its controller worker, the vehicles
        assert len(children) >= 4, children
        if to_group:
            os.killpg(proc.pid, sig)
        else:
            proc.send_signal(sig)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == status, err
    what = "interrupted" if sig == signal.SIGINT else f"terminated ({sig.name})"
    assert err.strip().splitlines()[-1] == f"lawn-swipt: {what}", err
    assert "Traceback" not in err, err
    left = {
        pid
        for pid, start in children.items()
        if (st := _proc_stat(pid)) is not None and st[2] == start and st[1] != "Z"
    }
    assert not left, left  # no process of the run is left
    for path in out.glob("*.stderr"):
        assert "Traceback" not in path.read_text(), (path, path.read_text())
    files = sorted(out.glob("*.mcap*"))
    assert [f.name for f in files] == ["gcs.mcap", "uas1.mcap", "uas2.mcap", "uas3.mcap"]
    for f in files:
        summary, records = read_mcap_file(f)
        assert summary.finished and summary.error is None and records, f
    run = open_run(out)
    station = run.records(SummaryRecord, "gcs")[-1]
    assert station.end_reason == "stopped"
    if not to_group:  # the launcher stopped the GCS first: it landed every vehicle
        assert station.end_acknowledged == (1, 2, 3)
    for k in (1, 2, 3):
        truth = run.records(TruthRecord, f"uas{k}")
        draws = run.records(LinkDrawRecord, f"uas{k}")
        assert max(r.slot for r in truth) <= station.slots  # nothing flown after the GCS's end
        assert all(d.slot < station.slots for d in draws)
        if not to_group:
            assert [r.gcs_slot for r in run.records(LandedRecord, f"uas{k}")] == [station.slots]
            assert run.records(CountersRecord, f"uas{k}")[-1].failsafe_events == 0
    summary = logs.summary.summarise_run(out)
    assert all(u.slots <= station.slots + 1 for u in summary.uas)


def test_a_killed_launcher_leaves_no_orphan(tmp_path: Path) -> None:
    """SIGKILL to ``lawn-swipt run`` (no clean-up possible there): its children notice their
    parent is gone (``--exit-with-parent``), the GCS ends the run, every vehicle lands, and
    every process exits with its log finished."""
    out = tmp_path / "run"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH")) if p)}
    proc = subprocess.Popen(
        [sys.executable, "-m", "lawn_swipt", "run", "--out", str(out), "--signing", "off", "--realtime"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env=env,
        start_new_session=True,
    )
    children: dict[int, int] = {}
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and len(list(out.glob("uas*.mcap.partial"))) < 3:
            assert proc.poll() is None
            time.sleep(0.2)
        children = _descendants(proc.pid)
        assert len(children) >= 4, children
        proc.kill()
        proc.wait()
        deadline = time.monotonic() + 60  # a bound, not a measurement
        while time.monotonic() < deadline and any(
            (st := _proc_stat(pid)) is not None and st[2] == start and st[1] != "Z" for pid, start in children.items()
        ):
            time.sleep(0.2)
    finally:
        for pid, start in children.items():  # never leave them behind, even when the test fails
            if (st := _proc_stat(pid)) is not None and st[2] == start:
                os.kill(pid, signal.SIGKILL)
    left = {
        pid
        for pid, start in children.items()
        if (st := _proc_stat(pid)) is not None and st[2] == start and st[1] != "Z"
    }
    assert not left, left
    assert not list(out.glob("*.partial"))
    run = open_run(out)
    assert all(f.finished and f.error is None for f in run.files), run.files
    assert run.records(SummaryRecord, "gcs")[-1].end_acknowledged == (1, 2, 3)
    for path in out.glob("*.stderr"):
        assert "Traceback" not in path.read_text(), (path, path.read_text())


# ---------------------------------------------------------------- the vehicle's handlers


def _vehicle(tmp_path: Path) -> tuple[VehicleSim, UdpTransport]:
    transport = UdpTransport()
    config = VehicleConfig(load_scenario(), 1, 7, ("127.0.0.1", 9))
    return VehicleSim(config, transport), transport


def test_hostile_field_values_are_counted_but_a_handler_bug_surfaces(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    sim, transport = _vehicle(tmp_path)
    try:
        tool = MavCodec(255, 190)
        # MAV_CMD_REQUEST_MESSAGE for message id NaN: well formed, and answered (DENIED), not dropped
        frame = tool.encode(
            "COMMAND_LONG", target_system=1, target_component=1, command=512, confirmation=0,
            param1=math.nan, param2=0, param3=0, param4=0, param5=0, param6=0, param7=0,
        )  # fmt: skip
        with UdpTransport() as requester:
            sim.handle_datagram(frame, requester.local_address)
            assert requester.wait(5.0)
            acks = [rx.message for data, _ in requester.recv_all() for rx in tool.parse_datagram(data).received]
        assert [(a.command, a.result, a.target_system) for a in acks if a.get_type() == "COMMAND_ACK"] == [
            (512, 2, 255)
        ]
        assert sim.counters_record().unapplicable == {}

        def buggy(msg: object, now_s: float) -> list[tuple[str, dict]]:
            raise AttributeError("a typo in a handler")

        monkeypatch.setattr(sim.services, "handle", buggy)
        heartbeat = tool.encode(
            "HEARTBEAT", type=6, autopilot=8, base_mode=0, custom_mode=0, system_status=4, mavlink_version=3
        )
        with pytest.raises(AttributeError, match="a typo in a handler"):
            sim.handle_datagram(heartbeat, ("127.0.0.1", 40000))
    finally:
        transport.close()


# ---------------------------------------------------------------- the controller worker's traceback


def test_a_controller_failing_in_the_worker_reaches_the_station_log_with_its_traceback(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The station's run fails in a real worker process (a non-finite estimate); the error it
    raises carries the worker's traceback, and ``python -m gcs_bs`` writes it to its log."""
    import numpy as np

    from gcs_bs.control.bank import ControllerWorkerError, WorkerControllers
    from gcs_bs.station import Station

    def run(self: Station, progress: object = None) -> None:
        bank = WorkerControllers(self.config.scenario, "mpc", self.refs)
        try:
            bank.submit(0, {self.ids[0]: np.array([np.nan, 0.0, 0.0, 10.0])})
            bank.collect()
        finally:
            bank.close()

    monkeypatch.setattr(Station, "run", run)
    with pytest.raises(ControllerWorkerError) as failed:
        gcs_main.main(["--run-dir", str(tmp_path), "--signing", "off", "--controller-worker", "off"])
    worker_tb = failed.value.worker_traceback
    assert worker_tb.startswith("Traceback") and "gcs_bs/control/" in worker_tb
    summary, records = read_mcap_file(tmp_path / "gcs.mcap")
    assert summary.finished and summary.metadata["end"]["status"] == "error"
    (error,) = [r.value for r in records if r.topic == "/gcs/error"]
    assert error["type"] == "ControllerWorkerError"
    assert worker_tb.rstrip() in error["traceback"] and "in run" in error["traceback"]


_CRASH_THE_GCS = '''
import importlib.abc, importlib.util, sys


def run(self, progress=None):
    raise RuntimeError("a bug in the station loop")


class _Patch(importlib.abc.MetaPathFinder):
    """When gcs_bs.station loads (only the GCS process loads it), its Station.run raises."""

    def find_spec(self, name, path, target=None):
        if name != "gcs_bs.station":
            return None
        sys.meta_path.remove(self)
        spec = importlib.util.find_spec(name)
        real_exec = spec.loader.exec_module

        def exec_module(module):
            real_exec(module)
            module.Station.run = run

        spec.loader.exec_module = exec_module
        return spec


sys.meta_path.insert(0, _Patch())
'''


def test_a_bug_in_the_gcs_process_shows_its_traceback_and_exit_1(tmp_path: Path) -> None:
    """``lawn-swipt run`` whose GCS process hits a bug: the GCS's traceback on stderr, exit 1."""
    site = tmp_path / "site"
    site.mkdir()
    (site / "sitecustomize.py").write_text(_CRASH_THE_GCS)
    paths = (str(site), str(ROOT), os.environ.get("PYTHONPATH"))
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in paths if p)}
    out = tmp_path / "run"
    done = subprocess.run(
        [sys.executable, "-m", "lawn_swipt", "run", "--out", str(out), "--signing", "off"],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )
    assert done.returncode == 1, done.stderr
    assert "Traceback (most recent call last):" in done.stderr
    assert "RuntimeError: a bug in the station loop" in done.stderr
    assert done.stderr.strip().splitlines()[-1].startswith("lawn-swipt run: the GCS failed (a bug;")
    summary, records = read_mcap_file(out / "gcs.mcap")
    assert summary.metadata["end"]["status"] == "error"
    assert [r.value["type"] for r in records if r.topic == "/gcs/error"] == ["RuntimeError"]
