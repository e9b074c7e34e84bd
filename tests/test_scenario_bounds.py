"""Every scenario ``scenario show`` accepts can plan, decide a slot, fly it and log it.

Hypothesis mutates one key of the packaged default (``paper_section_vi.yaml``) at a time, to
values at each of its bounds, just beyond them, NaN, inf, huge, negative, zero and of the
wrong type, and asserts one of two outcomes: ``lawn-swipt scenario show`` exits 2 with one
line, or the scenario plans (``gcs_bs.planner``), its slot 0 is decided (controllers and
beamforming, ``gcs_bs.slot_decision``), the side channel and command fit one datagram and
reassemble at the vehicle, the vehicle flies the slot to a finite state, and the decision
record is logged and read back with the scenario — without a traceback.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gcs_bs.planner import plan_references
from gcs_bs.planner.errors import PlannerError
from gcs_bs.slot_decision import SlotDecider
from lawn_swipt.cli import main
from lawn_swipt.loop import vehicle_step
from logs import McapLog, open_run
from protocol.mavlink import (
    MavCodec,
    SigningConfig,
    SlotCommand,
    TxConfig,
    TxConfigAssembler,
    command_frame_bits,
    split_datagrams,
)
from protocol.mavlink.codec import MAX_DATAGRAM_BYTES
from protocol.scenario import MAX_ANTENNAS, MAX_NFZ, MAX_REFERENCE_SLOTS, MAX_SPEED_MPS, MAX_UAS, Scenario
from protocol.scenario_load import default_scenario_text, load_scenario
from protocol.seeding import wind_rng
from uas_sim.dynamics import truth_model_for

DEFAULT: dict[str, Any] = yaml.safe_load(default_scenario_text())
Path_ = tuple[str | int, ...]


def _leaves(node: Any, path: Path_ = ()) -> list[tuple[Path_, Any]]:
    """Every scalar of the default (list elements included) with its path."""
    if isinstance(node, dict):
        return [leaf for key, value in node.items() for leaf in _leaves(value, (*path, key))]
    if isinstance(node, list):
        return [leaf for i, value in enumerate(node) for leaf in _leaves(value, (*path, i))]
    return [(path, node)]


def _rules(path: Path_) -> dict[str, Any]:
    """The field metadata (``gt``/``ge``/``lt``/``le``) of the scenario field at ``path``."""
    tp: Any = Scenario
    rules: dict[str, Any] = {}
    for key in path:
        if isinstance(key, int):
            args = typing.get_args(tp)
            tp = args[0] if args else float
            rules = {}
            continue
        if not dataclasses.is_dataclass(tp):
            return {}
        fields = {f.name: f for f in dataclasses.fields(tp)}
        tp = typing.get_type_hints(tp)[key]
        rules = dict(fields[key].metadata)
    return rules


def _bound_values(path: Path_, value: Any) -> list[Any]:
    """Values at, just inside and just beyond every bound of the field, plus the semantic ones."""
    rules = _rules(path)
    out: list[Any] = []
    for key in ("gt", "ge", "lt", "le"):
        if key in rules:
            b = rules[key]
            if isinstance(value, int) and not isinstance(value, bool):
                out += [int(b) - 1, int(b), int(b) + 1]
            else:
                b = float(b)
                out += [b, math.nextafter(b, -math.inf), math.nextafter(b, math.inf)]
    name = path[-1] if isinstance(path[-1], str) else path[-2]
    if name == "n_antennas":
        out += [MAX_ANTENNAS, MAX_ANTENNAS + 1, 255, 256, 300]
    if name == "velocity_mps":
        out += [MAX_SPEED_MPS, math.nextafter(MAX_SPEED_MPS, math.inf), 7e22]
    if name == "max_duration_s":
        slots_s = MAX_REFERENCE_SLOTS * DEFAULT["control"]["dt_s"]
        out += [slots_s, math.nextafter(slots_s, math.inf)]
    return out


GENERIC: list[Any] = [
    math.nan,
    math.inf,
    -math.inf,
    1e300,
    -1e300,
    1e17,
    1e-300,
    -1e-300,
    0,
    -1,
    0.0,
    -1.0,
    10**30,
    2**64,
    "x",
    None,
    True,
    [],
    {},
]

LEAVES = _leaves(DEFAULT)


@st.composite
def _mutation(draw: st.DrawFn) -> tuple[Path_, Any]:
    path, value = draw(st.sampled_from(LEAVES))
    scaled = (
        [value * f for f in (1e6, 1e-6, -1)] if isinstance(value, (int, float)) and not isinstance(value, bool) else []
    )
    candidates = _bound_values(path, value) + scaled + GENERIC
    return path, draw(st.sampled_from(candidates))


@st.composite
def _count_mutation(draw: st.DrawFn) -> tuple[Path_, Any]:
    """A list of UAS or NFZs at or beyond its count bound, or empty."""
    key, limit = draw(st.sampled_from([("uas", MAX_UAS), ("nfz", MAX_NFZ)]))
    n = draw(st.sampled_from([0, limit + 1, 10 * limit]))
    return (key,), [DEFAULT[key][0]] * n


def _mutated(path: Path_, value: Any) -> dict[str, Any]:
    data = yaml.safe_load(default_scenario_text())
    node = data
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    return data


def _fly_one_slot(scenario: Scenario, tmp: Path) -> None:
    """Plan, decide slot 0, send it through the side channel, fly it and log it; or the planner's
    one-line refusal naming the UAS, the zone and the time (issue 15: a scenario whose references
    cannot be made safe, e.g. a 100 m/s mover sweeping a start at t = 0.1 s)."""
    try:
        refs = plan_references(scenario)
    except PlannerError as exc:
        text = str(exc)
        assert "\n" not in text and "UAS " in text, text
        return
    assert set(refs) == {u.id for u in scenario.uas}
    frame_bits = command_frame_bits(True)
    decider = SlotDecider(scenario, scenario.seed, "exact", "mpc", frame_bits, refs)
    ids = [u.id for u in scenario.uas]
    out = decider.decide(0, {k: refs[k].state[0] for k in ids})
    bf = out.decision
    assert np.all(np.isfinite(bf.w)) and np.all(np.isfinite(bf.alpha))
    codec = MavCodec(255, 190)
    tx = TxConfig.from_covariance(0, 0, tuple(ids), bf.w, bf.cov_w, rank_rtol=1e-9)
    *side_first, side_last = split_datagrams(codec.encode_tx_config(tx), MAX_DATAGRAM_BYTES, frame_bits // 8)
    vehicle_codec = MavCodec(ids[0], 1)
    assembler = TxConfigAssembler()
    done = []
    for i, k in enumerate(ids):
        u = decider.sent_u[k]
        link = scenario.link
        cmd = SlotCommand(k, 0, 0, float(u[0]), float(u[1]), float(bf.alpha[i]), 0.0, link.target_eps, link.blocklength)
        datagrams = [*side_first, side_last + codec.encode_slot_command(cmd)]
        assert all(len(d) <= MAX_DATAGRAM_BYTES for d in datagrams)
        if i == 0:
            for received in (m for d in datagrams for m in vehicle_codec.parse_datagram(d).messages):
                cfg = assembler.add(received)
                if cfg is not None:
                    done.append(cfg)
    assert len(done) == 1 and done[0].n_antennas == scenario.base_station.n_antennas
    k = ids[0]
    truth = truth_model_for(scenario, refs[k].state[0], wind_rng(scenario.seed, k, 0))
    state = vehicle_step(truth, out.commands[k], scenario.control.dt_s)
    assert np.all(np.isfinite(state))
    with McapLog(tmp, "gcs", scenario=scenario) as log:
        log.write_record(decider.record(out), 0)
    assert open_run(tmp).scenario_value == scenario
    decider.bank.close()


def _check(path: Path_, value: Any, tmp: Path, capsys: pytest.CaptureFixture[str]) -> None:
    tmp.mkdir(parents=True, exist_ok=True)
    file = tmp / "scenario.yaml"
    file.write_text(yaml.safe_dump(_mutated(path, value), sort_keys=False), "utf-8")
    code = main(["scenario", "show", str(file)])
    captured = capsys.readouterr()
    assert code in (0, 2), (path, value, captured.err)
    if code == 2:
        lines = captured.err.strip().splitlines()
        assert len(lines) == 1 and "Traceback" not in captured.err, (path, value, lines)
        return
    _fly_one_slot(load_scenario(file), tmp / "run")


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(mutation=st.one_of(_mutation(), _count_mutation()))
def test_every_accepted_scenario_plans_flies_and_logs(
    mutation: tuple[Path_, Any], tmp_path_factory: pytest.TempPathFactory, capsys: pytest.CaptureFixture[str]
) -> None:
    _check(*mutation, tmp_path_factory.mktemp("bounds"), capsys)


# The cases of issue 16, each once: accepted before, and then failing to plan, solve or send.
ISSUE_CASES = [
    (("control", "dt_s"), 1e-300, "control.dt_s: must be >= 0.02 (slots of 20 ms .. 1 s), got 1e-300"),
    (("base_station", "pmax_dbm"), 1e17, "base_station.pmax_dbm: must be <= 60 (1 uW .. 1 kW), got 1e+17"),
    (
        ("base_station", "n_antennas"),
        300,
        "base_station.n_antennas: must be <= 64 (what the side channel carries), got 300",
    ),
    (("nfz", 1, "velocity_mps"), [7e22, 0.0], "nfz[1].velocity_mps: the speed (m/s) must be <= 100, got 7e+22"),
    (("link", "target_eps"), 1e-300, "link.target_eps: must be >= 1e-09, got 1e-300"),
]


@pytest.mark.parametrize(("path", "value", "message"), ISSUE_CASES, ids=[".".join(map(str, c[0])) for c in ISSUE_CASES])
def test_issue_cases_are_refused_naming_key_and_value(
    path: Path_, value: Any, message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    file = tmp_path / "scenario.yaml"
    file.write_text(yaml.safe_dump(_mutated(path, value), sort_keys=False), "utf-8")
    assert main(["scenario", "show", str(file)]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], lines


def test_the_antenna_bound_is_what_the_side_channel_carries(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    _check(("base_station", "n_antennas"), MAX_ANTENNAS, tmp_path, capsys)  # plans and flies at the bound
    # K = Nt = 64 with a full-rank V, signed: more than one datagram, every one of them within the limit
    codec = MavCodec(255, 190, signing=SigningConfig(bytes(range(32)), initial_timestamp_ticks=1))
    rng = np.random.default_rng(0)
    w = rng.normal(size=(MAX_UAS, MAX_ANTENNAS)) + 0j
    e = rng.normal(size=(MAX_ANTENNAS, MAX_ANTENNAS)) + 0j
    tx = TxConfig(0, 0, tuple(range(1, MAX_UAS + 1)), w, e, 1.0)
    cmd = codec.encode_slot_command(SlotCommand(1, 0, 0, 0.0, 0.0, 0.5, 0.0, 1e-3, 1024))
    parts = split_datagrams(codec.encode_tx_config(tx), MAX_DATAGRAM_BYTES, len(cmd))
    assert len(parts) == 2 and len(parts[-1]) + len(cmd) <= MAX_DATAGRAM_BYTES
