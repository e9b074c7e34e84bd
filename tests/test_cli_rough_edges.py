"""What a newcomer hits first: every bad output path, bad value and odd input gets one line and
exit 2 (never a traceback), a closed pipe ends quietly, a folder of vehicle logs or one file
of a run is handled, and ``--version`` answers."""

from __future__ import annotations

import math
import os
import shutil
import subprocess
import sys
import warnings
from pathlib import Path

import pytest
from mcap.writer import Writer

from lawn_swipt.cli import main, package_version
from lawn_swipt.cli.common import bind_addresses
from lawn_swipt.errors import UsageError
from lawn_swipt.launch import RunOptions, SitlRun
from logs import McapLog, open_run
from protocol import load_scenario
from tests.waits import scaled_s

_ROOT = Path(__file__).resolve().parents[1]


def _cli(*args: str, **kw: object) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": str(_ROOT)}
    return subprocess.run(
        [sys.executable, "-m", "lawn_swipt", *args],
        env=env,
        capture_output=True,
        text=True,
        timeout=scaled_s(300),
        **kw,
    )


def _one_line_exit_2(capsys: pytest.CaptureFixture[str], status: int, *expect: str) -> str:
    err = capsys.readouterr().err
    assert status == 2, err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    for text in expect:
        assert text in err, err
    return err


@pytest.fixture(scope="module")
def short_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A real 1.5 s SITL run of two vehicles (logs finished)."""
    from lawn_swipt.kit import resolve_scenario

    run_dir = tmp_path_factory.mktemp("rough") / "run"
    with SitlRun(resolve_scenario(None, 2), run_dir, RunOptions(duration_s=1.5)) as run:
        assert run.wait(timeout_s=scaled_s(120)) == 0
    return run_dir


# ------------------------------------------------------------------ unwritable outputs


def test_plan_plot_to_an_unwritable_path(capsys: pytest.CaptureFixture[str]) -> None:
    _one_line_exit_2(capsys, main(["plan", "--plot", "/proc/x.png"]), "--plot /proc/x.png", "cannot write")


def test_plan_json_to_a_directory(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    _one_line_exit_2(capsys, main(["plan", "--json", str(tmp_path)]), "is a directory")


def test_report_to_an_unwritable_folder(short_run: Path, capsys: pytest.CaptureFixture[str]) -> None:
    _one_line_exit_2(capsys, main(["report", str(short_run), "-o", "/proc/rep"]), "-o /proc/rep", "cannot write")


# ------------------------------------------------------------------ bad values


def test_run_refuses_a_bogus_scheme_in_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    err = _one_line_exit_2(capsys, main(["run", "--scheme", "bogus", "--out", str(tmp_path / "r")]), "'bogus'")
    assert "exact" in err and "usage" not in err
    assert not (tmp_path / "r").exists()  # refused before anything started


@pytest.mark.parametrize("duration", ["-5", "0", "nan"])
def test_run_refuses_a_duration_not_above_zero(
    duration: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    status = main(["run", "--duration", duration, "--out", str(tmp_path / "r")])
    _one_line_exit_2(capsys, status, "--duration must be > 0 s")
    assert not (tmp_path / "r").exists()


def test_run_bind_forms() -> None:
    assert bind_addresses("0.0.0.0") == ("0.0.0.0:0", "0.0.0.0")
    assert bind_addresses("127.0.0.1:14600") == ("127.0.0.1:14600", "127.0.0.1")
    assert bind_addresses("::1") == ("[::1]:0", "::1")
    assert bind_addresses("[::1]:5") == ("[::1]:5", "::1")
    for bad in ("x:y", "", "h:70000"):
        with pytest.raises(UsageError):
            bind_addresses(bad)


def test_version(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as done:
        main(["--version"])
    assert done.value.code == 0
    assert capsys.readouterr().out.strip() == f"lawn-swipt {package_version()}"


# ------------------------------------------------------------------ odd inputs


def _big_log(folder: Path) -> Path:
    with McapLog(folder, "gcs", scenario=load_scenario()) as log:
        for k in range(3000):
            log.write_json("/gcs/note", {"k": k, "pad": "y" * 100}, k)
    return folder


def test_log_cat_into_a_closed_pipe_ends_quietly(tmp_path: Path) -> None:
    run = _big_log(tmp_path / "run")  # ~400 kB of JSON lines: far more than a pipe buffers
    env = {**os.environ, "PYTHONPATH": str(_ROOT)}
    proc = subprocess.Popen(
        [sys.executable, "-m", "lawn_swipt", "log", "cat", str(run)],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    assert proc.stdout is not None and proc.stderr is not None
    assert proc.stdout.readline().startswith(b"{")  # `| head -1`
    proc.stdout.close()
    status = proc.wait(timeout=scaled_s(120))
    err = proc.stderr.read().decode()
    proc.stderr.close()
    assert status == 141 and err == "", err  # as a shell's SIGPIPE, with nothing on stderr


def test_log_info_on_a_folder_of_foreign_mcap_files(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with open(tmp_path / "other.mcap", "wb") as fh:  # a valid MCAP file, not ours: no scenario metadata
        w = Writer(fh)
        w.start()
        sid = w.register_schema("s", "jsonschema", b"{}")
        cid = w.register_channel("/x", "json", sid)
        w.add_message(cid, 1, b"{}", 1)
        w.finish()
    _one_line_exit_2(capsys, main(["log", "info", str(tmp_path)]), "not a lawn-swipt run")


def test_log_info_on_garbage(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "a.mcap").write_bytes(bytes(range(256)) * 20)
    _one_line_exit_2(capsys, main(["log", "info", str(tmp_path)]), "a.mcap")
    (tmp_path / "a.mcap").unlink()
    (tmp_path / "notes.txt").write_text("hello")
    _one_line_exit_2(capsys, main(["log", "info", str(tmp_path)]), "no MCAP files")


def test_summary_of_one_file_of_a_run_names_its_directory(short_run: Path, capsys: pytest.CaptureFixture[str]) -> None:
    err = _one_line_exit_2(capsys, main(["summary", str(short_run / "gcs.mcap")]), "is one file of a run")
    assert f"give its run directory {short_run}" in err


def test_a_folder_of_vehicle_logs_reads_without_warnings(
    short_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    fleet = tmp_path / "fleet"  # what `lawn-swipt fleet --out` holds: the vehicles' logs only
    fleet.mkdir()
    for f in short_run.glob("uas*.mcap"):
        shutil.copy(f, fleet)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # numpy's "All-NaN slice" RuntimeWarning among them
        assert main(["summary", str(fleet)]) == 0
        out = capsys.readouterr().out
        assert "no GCS log (vehicle logs only" in out and "GCS slot time: not recorded" in out
        assert main(["report", str(fleet), "-o", str(tmp_path / "rep")]) == 0
    assert (tmp_path / "rep" / "report.html").is_file()


def test_report_html_names_the_run_and_states_each_number_once(
    short_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import re

    assert main(["report", str(short_run), "-o", str(tmp_path / "rep")]) == 0
    page = (tmp_path / "rep" / "report.html").read_text()
    text = re.sub(r"base64,[A-Za-z0-9+/=]+", "", page)
    assert (
        "max-width:1240px" in text and "<div class='wide'><table>" in text
    )  # 1280 px: the table scrolls, never overflows
    for fact in ("<dt>scheme</dt><dd>exact</dd>", "<dt>controller</dt><dd>mpc</dd>", "<dt>seed</dt><dd>"):
        assert fact in text
    assert re.search(r"<dt>date</dt><dd>20\d\d-\d\d-\d\d \d\d:\d\d:\d\d UTC</dd>", text)
    assert "<pre>" not in text  # the text summary's table is not repeated under the HTML one
    from logs.summary import summarise_run

    for u in summarise_run(short_run).uas:
        assert text.count(f"<td>{u.rmse_m:.4g}</td>") == 1


def test_run_bind_puts_the_gcs_on_the_given_port(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import json

    from lawn_swipt.ports import reserve_udp_port

    with reserve_udp_port() as port:
        out = tmp_path / "r"
        assert main(["run", "--bind", f"127.0.0.1:{port.port}", "--duration", "0.5", "--out", str(out)]) == 0
    assert json.loads((out / "gcs.ready").read_text()) == {"host": "127.0.0.1", "port": port.port}
    assert all(json.loads(p.read_text())["host"] == "127.0.0.1" for p in out.glob("uas*.ready"))
    capsys.readouterr()


def test_report_figures_show_margins_and_no_sinr_jitter(short_run: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The link panel's SINR axis spans >= 2 dB (the 1e-7 solver jitter about g_min is a flat
    line), and the trajectories draw each NFZ's radius + margin."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from logs import report

    kept: list = []
    monkeypatch.setattr(plt, "close", kept.append)  # keep the figures to look at their axes
    data = report.run_series(open_run(short_run))
    report._fig_link(plt, data, short_run.parent / "link.png")
    report._fig_trajectories(plt, data, short_run.parent / "trajectories.png")
    link, traj = kept
    lo, hi = link.axes[1].get_ylim()
    assert hi - lo >= 2.0 - 1e-9 and link.axes[1].get_ylabel() == "SINR [dB]"
    rings = {round(p.get_radius(), 6) for p in traj.axes[0].patches if not p.get_fill()}
    assert {round(z.enlarged_radius_m, 6) for z in data["scenario"].nfz} <= rings
    labels = [t.get_position() for t in traj.axes[0].texts]
    assert len(labels) == len(data["scenario"].nfz)  # one label a zone
    for i, a in enumerate(labels):  # the placement keeps labels > 30 m apart (a label is ~20 m wide here)
        assert all(math.dist(a, b) > 30.0 for b in labels[i + 1 :]), labels
    monkeypatch.undo()
    for fig in kept:
        plt.close(fig)
