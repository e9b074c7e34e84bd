"""The networked SITL flies the same flight as the in-process ``track`` loop for the same seed.

Both call the same controller step on the same estimate quantity (``observed_state``:
position, course, ground speed) and the same truth model with the same wind stream; the
only differences are that the networked GCS reads the estimate from LOCAL_POSITION_NED
(float32: ~3e-5 m resolution at 500 m, ~1e-7 relative in velocity) and the vehicle applies
the float32 acceleration of LAWN_SLOT_COMMAND. The closed loop is stable, so these
roundings stay at their own scale instead of growing (measured: < 1e-5 m over the run):
we allow 1e-4 m, three float32 position quanta at 500 m, far below any tracking error
(tenths of a metre); a real divergence (another wind draw, a different spawn, a skipped or
repeated slot) moves the paths by centimetres to metres within a few slots.
"""

from __future__ import annotations

import numpy as np
import pytest

from gcs_bs.planner import plan_references
from lawn_swipt.cli import main
from lawn_swipt.loop import ControllerSpec, fly
from logs.reader import open_run
from protocol.scenario_load import dump_scenario, load_scenario, with_overrides

DURATION_S = 15.0


def _lossless_scenario():
    """The paper scenario with a block error target so small that no command block fails."""
    return with_overrides(load_scenario(), {"link.target_eps": 1e-9})


@pytest.fixture(scope="module")
def networked(tmp_path_factory):
    folder = tmp_path_factory.mktemp("vs_track")
    path = folder / "lossless.yaml"
    path.write_text(dump_scenario(_lossless_scenario()))
    assert main(["run", str(path), "--out", str(folder / "run"), "--duration", str(DURATION_S)]) == 0
    return open_run(folder / "run")


def test_networked_run_and_in_process_track_fly_the_same_trajectories(networked):
    scenario = _lossless_scenario()
    result = fly(scenario, plan_references(scenario), ControllerSpec("mpc"))
    for track in result.tracks:
        k = track.uas_id
        draws = [r.value for r in networked.messages([f"/uas{k}/link"])]
        assert draws and all(d["decoded"] for d in draws), "a packet was lost: the comparison needs none"
        truth = sorted((r.value for r in networked.messages([f"/uas{k}/truth"])), key=lambda r: r["slot"])
        flown = np.array([[r["x_m"], r["y_m"], r["theta_rad"], r["v_mps"]] for r in truth])
        n = min(len(flown), len(track.state))
        assert n >= int(DURATION_S / scenario.control.dt_s) - 1
        diff = np.abs(flown[:n] - track.state[:n])
        print(
            f"UAS {k}: {n} slots, max |position difference| {diff[:, :2].max():.2e} m, "
            f"heading {diff[:, 2].max():.2e} rad, speed {diff[:, 3].max():.2e} m/s"
        )
        assert diff[:, :2].max() < 1e-4
        assert diff[:, 2].max() < 1e-4 and diff[:, 3].max() < 1e-4
