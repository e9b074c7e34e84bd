"""``run --speedup X``: a lockstep run paced to no faster than X times real time is the same run.

Only what does not depend on the machine's speed is asserted: the paced run's decisions and
vehicle truth equal the unpaced one's, slot for slot, and the option reaches the GCS.
(A loaded machine may fly lockstep slower than X x real time, when the pacing never waits.)
"""

from __future__ import annotations

from pathlib import Path

import pytest

from lawn_swipt.cli import main
from lawn_swipt.kit import resolve_scenario
from lawn_swipt.launch import RunOptions, SitlRun
from logs import open_run
from tests.waits import scaled_s

_TOPICS = ["/gcs/decision", "/uas1/truth", "/uas2/truth", "/uas1/link", "/uas2/link"]


def _fly(run_dir: Path, speedup: float | None) -> tuple[list[str], list[tuple[str, float, dict]]]:
    options = RunOptions(duration_s=1.5, speedup=speedup, signing="off")
    with SitlRun(resolve_scenario(None, 2), run_dir, options) as run:
        assert run.wait(timeout_s=scaled_s(120)) == 0
        argv = list(run._gcs_argv)
    records = [(r.topic, r.t_s, r.value) for r in open_run(run_dir).messages(_TOPICS)]
    return argv, sorted(records, key=lambda r: (r[0], r[1]))  # per topic: the processes' interleaving is wall time


def test_a_paced_run_is_the_lockstep_run(tmp_path: Path) -> None:
    argv, paced = _fly(tmp_path / "paced", 2.0)
    _, free = _fly(tmp_path / "free", None)
    assert argv[argv.index("--speedup") + 1] == "2.0" and "--lockstep" in argv
    assert len(paced) > 60 and paced == free


@pytest.mark.parametrize(
    ("extra", "text"), [(["--speedup", "0.5"], ">= 1"), (["--speedup", "2", "--realtime"], "lockstep")]
)
def test_speedup_refused_in_one_line(
    extra: list[str], text: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["run", *extra, "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and text in err and not (tmp_path / "r").exists()
