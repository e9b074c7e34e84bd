"""Past 16 UAS: a 20-UAS lockstep SITL run serves every UAS every slot (no rotating window);
and a side channel split over datagrams, one of them lost, is a counted decode error.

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

import numpy as np
import pytest

from lawn_swipt.cli import main as cli_main
from logs.reader import open_run
from logs.summary import summarise_run
from protocol.mavlink import (
    GCS_COMPONENT_ID,
    GCS_SYSTEM_ID,
    LINK_REPORT,
    LinkReport,
    MavCodec,
    SlotCommand,
    TxConfig,
    UdpTransport,
    split_datagrams,
)
from protocol.scenario_load import load_scenario, with_overrides
from uas_sim.vehicle import VehicleConfig, VehicleSim

K = 20
DURATION_S = 1.0
SLOTS = 10


@pytest.mark.slow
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
        # every slot is drawn, the unserved ones too (alpha = 0: no stream, all of it harvested)
        assert sorted(d["slot"] for d in draws) == list(range(SLOTS)), k
        assert all(d["harvested_power_w"] > 0.0 and not d["decoded"] for d in draws if (d["slot"], k) not in served), k
        for d in draws:
            if (d["slot"], k) in served:  # its beam was meant for it: decoded iff the draw clears eps
                assert d["decoded"] == (d["uniform"] >= d["eps"]), (k, d["slot"])


def test_a_lost_side_channel_datagram_is_a_counted_decode_error() -> None:
    """A real vehicle (real UDP socket) whose slot configuration arrives in several datagrams:
    all of them, and the slot decodes as its FBL draw says; without the first one, the slot's
    configuration never completes, so the command is not decoded (SINR 0, eps 1, no harvest),
    the report says ``tx_config_missing`` and the vehicle counts it."""
    scenario = with_overrides(load_scenario(None), {"base_station.n_antennas": 16})
    nt = scenario.base_station.n_antennas
    gcs = UdpTransport(bind=("127.0.0.1", 0))
    vehicle = UdpTransport(bind=("127.0.0.1", 0))
    try:
        sim = VehicleSim(VehicleConfig(scenario, 1, 7, gcs.local_address, idle_exit_s=1e9), vehicle)
        codec, reader = MavCodec(GCS_SYSTEM_ID, GCS_COMPONENT_ID), MavCodec(GCS_SYSTEM_ID, GCS_COMPONENT_ID)
        rng = np.random.default_rng(5)
        reports = []
        for slot, drop_first in ((0, False), (1, True)):
            w = (rng.normal(size=(3, nt)) + 1j * rng.normal(size=(3, nt))) * 0.1  # ~1 W, and ~1 W in V: within Pmax
            a = rng.normal(size=(nt, nt)) + 1j * rng.normal(size=(nt, nt))
            tx = TxConfig.from_covariance(slot, slot * 100_000, (1, 2, 3), w, a @ a.conj().T * 0.002)
            assert tx.energy_beams.shape[0] == nt  # full-rank V: (3 + 16) x 16 entries, 11 chunks
            cmd = codec.encode_slot_command(SlotCommand(1, slot, slot * 100_000, 0.1, 0.0, 0.5, 0.4765625, 1e-3, 1024))
            parts = split_datagrams(codec.encode_tx_config(tx), 1200, len(cmd))  # small datagrams: several a slot
            assert len(parts) >= 3
            datagrams = [*parts[:-1], parts[-1] + cmd][1 if drop_first else 0 :]
            for d in datagrams:
                gcs.sendto(d, vehicle.local_address)
            for _ in range(200):
                sim.poll(0.05)
                got = [m for data, _ in gcs.recv_all() for m in reader.parse_datagram(data).messages]
                reports += [LinkReport.from_message(m) for m in got if m.get_type() == LINK_REPORT]
                if any(r.slot == slot for r in reports):
                    break
        by_slot = {r.slot: r for r in reports}
        assert not by_slot[0].tx_config_missing and by_slot[0].sinr > 0
        assert by_slot[1].tx_config_missing and not by_slot[1].decoded
        assert (by_slot[1].sinr, by_slot[1].eps, by_slot[1].harvested_power_w) == (0.0, 1.0, 0.0)
        assert sim.counters.extra.get("tx_config_missing") == 1 and "bad_tx_config" not in sim.rejected
        assert sim.counters.failed_decodes == 1 + (not by_slot[0].decoded)
    finally:
        gcs.close()
        vehicle.close()
