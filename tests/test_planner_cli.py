"""``lawn-swipt plan``: summary lines, JSON content and the figure, in-process and installed."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from lawn_swipt.cli import main


def _check_payload(payload: dict) -> None:
    assert [u["id"] for u in payload["uas"]] == [1, 2, 3]
    for u in payload["uas"]:
        ref = u["reference"]
        keys = ("t_s", "x_m", "y_m", "theta_rad", "v_mps", "u1_mps2", "u2_mps2")
        assert set(ref) == set(keys)
        n = len(ref["t_s"])
        assert n > 100 and all(len(ref[k]) == n for k in keys)
        assert u["arrived"] is True
        assert np.hypot(ref["x_m"][-1] - 1.0, ref["y_m"][-1] - 1.0) <= 10.0
        assert all(v >= 5.0 for v in u["min_clearance_m"].values())
        assert abs(u["duration_s"] - ref["t_s"][-1]) < 1e-9
        # clearance to the edge = to the margin + 5 m (every default margin); the smallest per-NFZ value
        assert abs(u["min_clearance_edge_m"] - min(u["min_clearance_m"].values())) < 1e-9
        assert abs(u["min_clearance_edge_m"] - u["min_clearance_margin_m"] - 5.0) < 1e-9
        assert u["min_clearance_margin_m"] >= 0.0 and u["nearest_nfz"].startswith("NFZ")
        straight = np.hypot(ref["x_m"][0] - 1.0, ref["y_m"][0] - 1.0) / 10.0
        assert abs(u["straight_line_s"] - straight) < 1e-9 and u["duration_ratio"] >= 1.0
    assert [z["name"] for z in payload["nfz"]] == [f"NFZ{i}" for i in range(1, 7)]
    for z in payload["nfz"]:
        track = z["track"]
        assert set(track) == {"t_s", "x_m", "y_m", "radius_m"}
        assert len(track["t_s"]) == len(track["x_m"]) == len(track["radius_m"])


def test_plan_in_process_writes_json_and_png(tmp_path: Path, capsys):
    out, png = tmp_path / "plan.json", tmp_path / "fig" / "plan.png"
    assert main(["plan", "--json", str(out), "--plot", str(png)]) == 0
    text = capsys.readouterr().out
    lines = [line for line in text.splitlines() if line.startswith("UAS ")]
    assert len(lines) == 3 and all("arrived yes" in line and "NFZ6=" in line for line in lines)
    assert all("straight line " in line and "to edge " in line and "to margin " in line for line in lines)
    _check_payload(json.loads(out.read_text()))
    data = png.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 50_000


def test_plan_user_error_is_one_line_and_exit_2(tmp_path: Path, capsys):
    assert main(["plan", str(tmp_path / "missing.yaml")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("lawn-swipt plan: error:")


def test_installed_command(tmp_path: Path):
    out = tmp_path / "plan.json"
    exe = Path(sys.executable).with_name("lawn-swipt")
    proc = subprocess.run([str(exe), "plan", "--json", str(out)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.count("arrived yes") == 3
    _check_payload(json.loads(out.read_text()))


def test_slot_prints_every_conic_solve_by_status(capsys):
    # A probed split may be infeasible while the decision is not: the text output counts every
    # solve by status rather than showing the last one, and agrees with the JSON's list.
    args = ["slot", "--positions", "260,230;140,300;330,80"]
    assert main([*args, "--json"]) == 0
    statuses = json.loads(capsys.readouterr().out)["solver_status"]
    assert main(args) == 0
    text = capsys.readouterr().out
    counts = ", ".join(f"{s} {statuses.count(s)}" for s in dict.fromkeys(statuses))
    assert f"solves {len(statuses)} ({counts})" in text
