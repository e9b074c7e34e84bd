"""Past 16 UAS: a 20-UAS lockstep SITL run serves every UAS every slot (no rotating window).

The side channel carries K <= 64 beams (system ids 17..64 in LAWN_TX_CONFIG's extension), so
the station commands all 20 vehicles in every slot, each slot's configuration names all 20
beams, and every vehicle reassembles it (no ``tx_config_missing``). The scenario is a generated
one (``lawn-swipt scenario random --seed 3 --uas 20``) with 32 antennas, flown with ``mrt``
(the ``exact`` SDP takes minutes a slot at K = 20 today). Whether MRT's beams meet a UAS's SINR
is the beamformer's business, not the side channel's: the test checks that every UAS the
decision serves decodes as the FBL draw says, and that every one is commanded and described.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from lawn_swipt.cli import main as cli_main
from logs.reader import open_run
from logs.summary import summarise_run

pytestmark = pytest.mark.slow

K = 20
DURATION_S = 1.0
SLOTS = 10


def test_twenty_uas_are_all_commanded_and_described_every_slot(tmp_path: Path) -> None:
    scenario = tmp_path / "k20.yaml"
    assert cli_main(["scenario", "random", "--seed", "3", "--uas", str(K), "-o", str(scenario)]) == 0
    text = scenario.read_text("utf-8")
    assert "  n_antennas: 6\n" in text
    scenario.write_text(text.replace("  n_antennas: 6\n", "  n_antennas: 32\n"), "utf-8")
    out = tmp_path / "run"
    code = cli_main(
        ["run", str(scenario), "--out", str(out), "--duration", str(DURATION_S), "--scheme", "mrt", "--seed", "1"]
    )
    assert code == 0
    summary = summarise_run(out)
    assert summary.finished and summary.slots == SLOTS
    assert [u.commands_sent for u in summary.uas] == [SLOTS] * K  # every UAS every slot
    run = open_run(out)
    decisions = [r.value for r in run.messages(["/gcs/decision"])]
    assert [d["slot"] for d in decisions] == list(range(SLOTS))
    assert all([u["id"] for u in d["uas"]] == list(range(1, K + 1)) for d in decisions)
    served = {(d["slot"], u["id"]) for d in decisions for u in d["uas"] if u["served"]}
    assert served  # MRT serves some of the 20 at these positions
    for k in range(1, K + 1):
        draws = [r.value for r in run.messages([f"/uas{k}/link"]) if r.value["slot"] < SLOTS]
        assert all(not d["tx_config_missing"] for d in draws), k  # every slot's 20-beam configuration arrived
        for d in draws:
            if (d["slot"], k) in served:  # its beam was meant for it: decoded iff the draw clears eps
                assert d["decoded"] == (d["uniform"] >= d["eps"]), (k, d["slot"])
