"""Every process the launcher starts runs one BLAS/OpenMP thread unless the user chose otherwise."""

from __future__ import annotations

from pathlib import Path

import pytest

from lawn_swipt.launch import RunOptions, SitlRun
from protocol.process import THREAD_ENV, child_env
from tests.waits import scaled_s


def _environ(pid: int) -> dict[str, str]:
    raw = Path(f"/proc/{pid}/environ").read_bytes().split(b"\0")
    return dict(item.decode().split("=", 1) for item in raw if b"=" in item)


def test_child_env_pins_threads_but_the_user_and_the_caller_win(monkeypatch: pytest.MonkeyPatch) -> None:
    for name in THREAD_ENV:
        monkeypatch.delenv(name, raising=False)
    assert {k: child_env()[k] for k in THREAD_ENV} == THREAD_ENV
    monkeypatch.setenv("OMP_NUM_THREADS", "4")
    env = child_env({"PYTHONPATH": "/x"})
    assert env["OMP_NUM_THREADS"] == "4" and env["OPENBLAS_NUM_THREADS"] == "1" and env["PYTHONPATH"] == "/x"


def test_launched_gcs_and_vehicles_run_one_blas_thread(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from lawn_swipt.kit import resolve_scenario

    for name in THREAD_ENV:
        monkeypatch.delenv(name, raising=False)
    with SitlRun(resolve_scenario(None, 1), tmp_path / "run", RunOptions(duration_s=1.0)) as run:
        assert run.gcs is not None
        seen = [_environ(run.gcs.pid), *(_environ(p.pid) for p in run.vehicles.values())]
        assert run.wait(timeout_s=scaled_s(120)) == 0
    assert len(seen) == 2
    for env in seen:
        assert {k: env.get(k) for k in THREAD_ENV} == THREAD_ENV
