"""``lawn-swipt campaign plot`` on small hand-made tables in the collected format
(:mod:`lawn_swipt.campaign.results`): the equal-served-set and same-slot filtering, readable
PNGs of the expected size, and one-line errors for a table missing columns."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from lawn_swipt.campaign.figtable import read_table
from lawn_swipt.campaign.sweep_points import point_stats, slot_view
from lawn_swipt.cli import main

_HEAD = ["key", "status", "kind", "scenario", "seed", "scheme", "controller"]
_SLOT = ["slot", "t_s", "sum_harvest_w", "objective_per_w", "iterations", "served", "served_set", "history_w"]
_THR = "link.se_threshold_bps_hz"


def _write(path: Path, columns: list[str], rows: list[dict]) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(columns)
        w.writerows([[r.get(c, "") for c in columns] for r in rows])
    return path


def _slot_row(scheme: str, seed: int, slot: int, harvest: float, served_set: str, thr: float = 0.5) -> dict:
    history = [harvest * 0.5, harvest * 0.9, harvest] if scheme == "exact" else [harvest]
    return {
        "key": f"{scheme}{seed}{thr}",
        "status": "done",
        "kind": "slot-sweep",
        "scenario": "default",
        "seed": seed,
        "scheme": scheme,
        _THR: thr,
        "slot": slot,
        "t_s": slot * 0.1,
        "sum_harvest_w": harvest,
        "objective_per_w": 3.0 / harvest,
        "iterations": len(history),
        "served": len(served_set.split(",")) if served_set else 0,
        "served_set": served_set,
        "history_w": json.dumps(history),
    }


def _sweep_rows() -> list[dict]:
    """Two thresholds x 2 flights x 3 slots; mrt serves fewer UAS in two slots; paper lacks slot 20."""
    rows = []
    for thr in (0.5, 2.0):
        for seed in (0, 1):
            for slot in (0, 10, 20):
                base = 1e-6 * (1 + slot / 10 + seed)
                drop = thr == 2.0 and slot == 10
                rows.append(_slot_row("exact", seed, slot, base, "1,2,3", thr))
                rows.append(_slot_row("mrt", seed, slot, base * (2.0 if drop else 0.8), "1" if drop else "1,2,3", thr))
                if slot != 20:
                    rows.append(_slot_row("paper", seed, slot, base * 0.9, "1,2,3", thr))
    return rows


def test_equal_served_sets_and_same_slots(tmp_path: Path) -> None:
    path = _write(tmp_path / "table.csv", [*_HEAD, _THR, "error", *_SLOT], _sweep_rows())
    points = {(p.x, p.scheme): p for p in point_stats(slot_view(read_table(path), _THR), "exact")}
    # paper has slots 0 and 10 only: every scheme is compared on those 2 slots x 2 flights
    assert {p.n_slots for p in points.values()} == {4}
    assert all(p.n_flights == 2 for p in points.values())
    low, high = points[(0.5, "mrt")], points[(2.0, "mrt")]
    assert low.n_equal == 4 and low.ratio_equal.estimate == pytest.approx(0.8)
    # at 2.0 mrt serves only UAS 1 in slot 10 (and harvests 2x): those slots are left out
    assert high.n_equal == 2 and high.ratio_equal.estimate == pytest.approx(0.8)
    assert high.served.estimate == pytest.approx(2.0)  # (3 + 1) / 2 in each flight
    # the all-slot mean still shows mrt's "gain" from serving fewer: flight 0 (0.8 + 2 * 2) / 2, flight 1 (1.6 + 2 * 3) / 2
    assert high.harvest_w.estimate == pytest.approx(1e-6 * ((0.8 + 4.0) / 2 + (1.6 + 6.0) / 2) / 2)
    assert points[(2.0, "paper")].n_all_equal == 2 and points[(2.0, "paper")].n_equal == 4
    # t interval over the two per-flight means (t_{0.975, 1} = 12.706)
    e = points[(0.5, "exact")].harvest_w
    means = np.array([1.5, 2.5]) * 1e-6
    assert e.halfwidth == pytest.approx(12.7062 * np.std(means, ddof=1) / math.sqrt(2), rel=1e-4)


def _png_size(path: Path) -> tuple[int, int]:
    import matplotlib.image as mpimg

    img = mpimg.imread(path)
    assert float(np.std(img[..., :3])) > 0.05, f"{path.name} looks blank"
    return img.shape[1], img.shape[0]


def test_plot_writes_every_figure(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    track = [
        {
            "key": f"t{s}{c}",
            "status": "done",
            "kind": "track",
            "scenario": "default",
            "seed": s,
            "controller": c,
            "uas_id": u,
            "rmse_m": 0.2 + 0.01 * (s * 3 + u) * (2 if c == "pid" else 1),
        }
        for s in range(6)
        for c in ("mpc-N20", "pid")
        for u in (1, 2, 3)
    ]
    track.append({"key": "tf", "status": "failed", "kind": "track", "seed": 9, "controller": "pid", "error": "boom"})
    _write(tmp_path / "track" / "table.csv", [*_HEAD, "error", "uas_id", "rmse_m"], track)
    # a paper job still pending: paper is left out of the figure rather than cutting the others' slots
    pending = {"key": "pp", "status": "pending", "kind": "slot-sweep", "seed": 2, "scheme": "paper", _THR: 0.5}
    _write(tmp_path / "sweep" / "table.csv", [*_HEAD, _THR, "error", *_SLOT], [*_sweep_rows(), pending])
    flight = [r | {"kind": "slot-sweep"} for r in _sweep_rows() if r[_THR] == 0.5]
    _write(tmp_path / "objective" / "table.csv", [*_HEAD, "error", *_SLOT], flight)
    cold = [r | {"warm_start": "false"} for r in flight]
    _write(tmp_path / "conv" / "table.csv", [*_HEAD, "warm_start", "error", *_SLOT], cold)
    out = tmp_path / "figs"
    for name in ("track", "sweep", "objective", "conv"):
        assert main(["campaign", "plot", str(tmp_path / name), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "mpc-N20: median RMSE" in printed and "vs exact at equal served sets" in printed
    assert "threshold 0.5 mrt" in printed and "threshold 0.5 paper" not in printed
    sizes = {p.name: _png_size(p) for p in sorted(out.glob("*.png"))}
    assert sizes == {
        "convergence.png": (1040, 460),
        "fig4_rmse_cdf.png": (770, 550),
        "objective.png": (740, 640),
        "threshold.png": (760, 1000),
    }
    for name in sizes:
        assert (out / name).with_suffix(".csv").stat().st_size > 0
    with (out / "fig4_rmse_cdf.csv").open() as fh:
        assert sum(1 for _ in fh) == 1 + 2 * 18  # the failed job's row is left out


def test_missing_columns_are_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rows = [{k: v for k, v in r.items() if k != "served"} for r in _sweep_rows()]
    path = _write(tmp_path / "table.csv", [*_HEAD, _THR, *[c for c in _SLOT if c != "served"]], rows)
    assert main(["campaign", "plot", str(path), "--out", str(tmp_path / "f")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "needs column(s) served" in err and str(path) in err
    assert main(["campaign", "plot", str(tmp_path / "nowhere"), "--out", str(tmp_path / "f")]) == 2
    assert "no such table" in capsys.readouterr().err
    _write(tmp_path / "odd.csv", ["a", "b"], [{"a": 1, "b": 2}])
    assert main(["campaign", "plot", str(tmp_path / "odd.csv")]) == 2
    assert "no track rows" in capsys.readouterr().err


def test_a_failed_slot_takes_the_safe_decision_not_the_job() -> None:
    """A solver failure in one slot of a sweep flight (injected the station's way) gives that slot
    the station's fallback decision, counted, and the flight's other slots their own solves."""
    from gcs_bs.beamforming.sweep import flight_slots, run_flight
    from gcs_bs.solver_guard import FaultInjector
    from protocol.mavlink import command_frame_bits
    from protocol.scenario_load import load_scenario

    scenario = load_scenario(None)
    slots = flight_slots(scenario, 300)  # slots 0, 300, 600
    faults = FaultInjector(every_n=2)  # fails the first solver call of slot 1
    out = run_flight(scenario, "exact", slots, command_frame_bits(False), faults=faults)
    assert faults.injected == 1
    assert out["fallback"].tolist() == [0, 1, 0]
    assert np.all(np.isfinite(out["harvest_w"])) and np.all(out["harvest_w"] > 0)
    assert out["iterations"][1] == 0 and out["iterations"][0] >= 1
