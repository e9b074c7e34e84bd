"""A fixed sample of the random corpus, planned and flown in process with MPC (issue 15 deliverable 6).

The sample is chosen by the generator's coverage, not by outcome: for each coverage class the
first corpus seed (0, 1, 2, ...) that ``lawn-swipt scenario random`` builds with it
(:data:`FIRST_SEED`, checked by ``test_the_sample_is_the_first_seed_of_each_class``). Each
scenario is flown over both links for flight seed 0; asserted: no reference enters a margin (the
planner's guarantee), no flight enters an NFZ (the margin may be used), every reference and
every flight arrives (the loop flies each reference's length plus 20 s, so arrival is within
the horizon whenever the reference arrives). A case that fails for a known open reason is
listed in :data:`XFAIL` (xfail, strict: it turns into a failure once it passes).
"""

from __future__ import annotations

import json
import math

import pytest

from lawn_swipt.cli import main
from lawn_swipt.loop import ControllerSpec, fly
from lawn_swipt.stress import LINKS, ScenarioResult, stress_scenario
from lawn_swipt.stress_table import flight_figures, format_table, reference_figures_of
from protocol.scenario_random import RandomScenarioOptions, generate_scenario

#: The first corpus seed that carries each coverage class (``large_airspace`` comes with seed 0).
FIRST_SEED = {"overlap": 0, "on_line": 0, "symmetric": 0, "fast_mover": 0, "many_uas": 2, "behind": 3}
SAMPLE = sorted(set(FIRST_SEED.values()))

#: (seed, link) cases that fail today, each marked xfail(strict=True) with its reason. Empty since
#: keepout's MPC keep-out landed (seed 2, both links, had a flight 0.48 m into NFZ3 and, lossy, a
#: UAS that did not arrive).
XFAIL: dict[tuple[int, str], str] = {}


def test_the_sample_is_the_first_seed_of_each_class() -> None:
    seen: dict[str, int] = {}
    for seed in range(max(SAMPLE) + 1):
        for c in generate_scenario(RandomScenarioOptions(seed=seed)).classes:
            seen.setdefault(c, seed)
    assert {c: seen[c] for c in FIRST_SEED} == FIRST_SEED
    assert "large_airspace" in seen


def _check(result: ScenarioResult) -> list[str]:
    """What breaks issue 15's promise in one scenario's result (empty: nothing)."""
    bad = [f"refused: {result.refused}"] if result.refused else []
    for ref in result.references:
        if ref.min_margin_m < 0.0:
            bad.append(f"reference of UAS {ref.uas_id}: {-ref.min_margin_m:.2f} m into {ref.zone}'s margin")
        if not ref.arrived:
            bad.append(f"reference of UAS {ref.uas_id} does not arrive")
    for flight in result.flights:
        for u in flight.uas:
            if u.min_clearance_m < 0.0:
                bad.append(f"{flight.link} UAS {u.uas_id}: {-u.min_clearance_m:.2f} m into {u.zone}")
            if u.miss:
                bad.append(f"{flight.link} UAS {u.uas_id}: {u.miss}")
    return bad


@pytest.mark.parametrize(
    ("seed", "link"),
    [
        pytest.param(
            s, link, marks=[pytest.mark.xfail(strict=True, reason=XFAIL[(s, link)])] if (s, link) in XFAIL else []
        )
        for s in SAMPLE
        for link in LINKS
    ],
)
def test_corpus_sample_keeps_out_of_every_nfz_and_arrives(seed: int, link: str) -> None:
    result, _ = stress_scenario(seed, 1, (link,), ControllerSpec("mpc"))
    assert result.references and result.flights
    flown = [u for f in result.flights for u in f.uas]
    assert len(flown) == result.n_uas
    assert _check(result) == []


def _result_of(seed: int, clearance: float, arrived: bool, ref_edge: float) -> ScenarioResult:
    from lawn_swipt.stress import FlightOutcome, FlightResult, ReferenceOutcome

    ref = ReferenceOutcome(1, True, ref_edge, ref_edge - 5.0, "A", 3.0, 60.0, 50.0, 1.2)
    miss = "" if arrived else "never there"
    flight = FlightResult("track", "lossless", 0, (FlightOutcome(1, clearance, "A", arrived, 0, math.inf, 0, miss),))
    return ScenarioResult(seed, ("overlap",), 1, 1, "", (ref,), (flight,))


def test_the_table_counts_entries_misses_and_refusals() -> None:
    results = [
        _result_of(1, 2.0, True, 6.0),
        _result_of(2, -1.5, False, -0.5),
        ScenarioResult(3, (), 0, 0, "plan: UAS 1: no way round", (), ()),
    ]
    refs = reference_figures_of(results)
    assert (refs.scenarios, refs.references, refs.into_nfz, refs.into_margin) == (2, 2, 1, 1)
    assert refs.ratio == (1.2, 1.2)
    (fig,) = flight_figures(results)
    assert (fig.flights, fig.entries, fig.deepest_m, fig.arrived) == (2, 1, 1.5, 1)
    assert fig.clearance_m[0] == -1.5 and fig.clearance_m[2] == pytest.approx(0.25)
    text = format_table(results, "title")
    assert "miss: scenario 2 UAS 1 (track lossless, flight seed 0): never there" in text
    assert "entry: scenario 2 UAS 1 (track lossless, flight seed 0): 1.50 m into A" in text
    assert "reference into an NFZ: scenario 2 UAS 1: 0.50 m into A at t = 3.0 s" in text
    assert "refused: scenario 3: plan: UAS 1: no way round" in text


def test_stress_command_flies_in_process_and_sitl_alike(tmp_path, capsys) -> None:
    """One corpus scenario through the command, in process and as a lossless SITL run.

    Seed 13 is the corpus's first one-UAS scenario (overlap, on_line): the quickest SITL flight.
    The SITL run flies the same flight as the in-process loop (``test_sitl_vs_track``: < 1e-4 m
    apart), so both give the same clearance; the run's one uncommanded slot (flown after the last
    command, before the GCS's end of run lands it) is counted as hold.
    """
    out = tmp_path / "stress.json"
    argv = ["stress", "--scenarios", "1", "--seed-start", "13", "--link", "lossless", "--sitl", "1"]
    assert main([*argv, "--workers", "1", "--sitl-dir", str(tmp_path / "sitl"), "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "scenarios 1: planned 1, refused 0" in text
    assert "track lossless" in text and "sitl lossless" in text
    (row,) = json.loads(out.read_text())["scenarios"]
    assert row["seed"] == 13 and row["n_uas"] == 1 and row["refused"] == ""
    track, sitl = row["flights"]
    assert (track["mode"], sitl["mode"]) == ("track", "sitl")
    assert (tmp_path / "sitl" / "13-lossless" / "gcs.mcap").is_file()
    (t,), (u,) = track["uas"], sitl["uas"]
    assert t["arrived"] and u["arrived"]
    assert u["min_clearance_m"] == pytest.approx(t["min_clearance_m"], abs=1e-3)
    assert u["zone"] == t["zone"]
    assert u["hold_min_clearance_m"] is None or u["hold_min_clearance_m"] >= 0.0


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--scenarios", "0"], "--scenarios must be >= 1, got 0"),
        (["--seeds", "0"], "--seeds must be >= 1, got 0"),
        (["--seed-start", "-1"], "--seed-start must be >= 0, got -1"),
        (["--workers", "0"], "--workers must be >= 1, got 0"),
        (["--loss", "1.5"], "--loss must be in (0, 1), got 1.5"),
        (["--loss", "nan"], "--loss must be in (0, 1), got nan"),
    ],
)
def test_stress_bad_options_are_one_line_and_exit_2(argv, message, capsys) -> None:
    assert main(["stress", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"lawn-swipt stress: error: {message}"]


def test_lossy_loop_loses_commands_from_the_receivers_stream_and_flies_the_last_decoded() -> None:
    """The in-process lossy link: command n of UAS k is lost exactly when the vehicle's own decode
    draw ``decode_uniform(seed, k, n, run)`` is below eps, and the vehicle then flies its last
    decoded input (the scenario's ``hold`` policy), as ``uas_sim`` does."""
    import numpy as np

    from gcs_bs.planner import plan_references
    from protocol.seeding import decode_uniform

    scenario = generate_scenario(RandomScenarioOptions(seed=13)).scenario
    assert scenario.link.decode_failure_policy == "hold"
    refs = plan_references(scenario)
    eps = 0.05  # ~5 % of ~600 slots: dozens of losses, a few of them in a row
    (track,) = fly(scenario, refs, ControllerSpec("mpc"), 1, link_eps=eps).tracks
    flown = len(track.u) - (1 if track.arrived else 0)  # the last row is the arrival (no command)
    lost = [n for n in range(flown) if decode_uniform(scenario.seed, track.uas_id, n, 1) < eps]
    assert track.lost_commands == len(lost) > 10
    for n in lost:
        before = track.u[n - 1] if n else np.zeros(2)
        np.testing.assert_array_equal(track.u[n], before)
