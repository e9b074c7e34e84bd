"""One campaign job: its description (plain data), its key, and the pure function that runs it.

A job description is a JSON-ready mapping: ``kind``, ``scenario`` (the label), ``scenario_source``
(``default`` | ``file`` | ``random``), ``scenario_text`` (a file's YAML, so a worker needs no
shared disk), ``scenario_seed`` (a random scenario's seed), ``seed``, ``scheme``, ``controller``,
``grid`` (scenario key path -> value) and ``options`` (the kind's settings). Its key is the hash
of its canonical JSON (:func:`job_key`): the same point of the same spec has the same key on
every host and run, so a re-run finds what is done.

:func:`run_job` turns a description into a result record (what ``DIR/jobs/<key>.json`` holds)::

    {"key", "job", "status": "done" | "failed", "summary": {scalars}, "rows": [{...}, ...],
     "detail": {...} (track: TrackResult.summary(), what ``track --json`` writes; not in the table),
     "error": one line, "traceback": text (failed only), "wall_s", "worker"}

Rows by kind (one row per UAS, per slot, ...; the table's row columns, :mod:`.results`):

- ``track``: ``uas_id, rmse_m, max_error_m, min_clearance_m, nearest_nfz, arrived,
  arrival_time_s, slots, failed_solves, lost_commands, median_solve_wall_s``; summary ``starts_m``
  (JSON text).
- ``slot-sweep``: ``slot, t_s, sum_harvest_w, objective_per_w, iterations, served, feasible,
  served_set`` (the served UAS ids, ``"1,3"``), ``harvest_uas_w`` and ``history_w`` (JSON lists:
  per UAS in scenario order; sum P^e after each AO iteration), ``solve_wall_s``, ``fallback`` (1: the
  solver failed and the slot took the station's safe decision); summary
  ``n_uas, uas_ids`` (``"1,2,3"``: the order of ``harvest_uas_w``), ``rate_req_bit_per_use, stride``.
- ``sitl``: ``uas_id, rmse_m, max_error_m, min_clearance_m, arrived, arrival_time_s, slots, lost,
  commands_sent, commands_decoded, decode_failures, mean_eps, mean_harvested_power_w,
  harvested_energy_j, battery_soc``; summary ``end_reason, finished, run_slots, missed_deadlines``.
- ``stress``: one row per link x UAS: ``link, uas_id, min_clearance_m, nearest_nfz, entered``
  (clearance < 0), ``arrived, lost_commands, ref_arrived, ref_min_clearance_m,
  ref_duration_ratio``; summary ``classes`` (random scenarios), ``refused`` ("" when it planned).
- ``noop``: no rows.

Infinite or NaN floats (no NFZ: no clearance) are written as null. Columns ending in
``wall_s`` are timings: they differ between runs, every other value is a function of the job.
"""

from __future__ import annotations

import json
import math
import os
import socket
import time
import traceback
from collections.abc import Callable, Iterator, Mapping
from itertools import product
from typing import Any

from lawn_swipt.campaign.spec import CampaignSpec, parse_controller, spec_digest

__all__ = ["expand_jobs", "job_key", "prepare", "run_job", "scenario_of", "shared_key"]


def expand_jobs(spec: CampaignSpec) -> Iterator[dict[str, Any]]:
    """Every job description of ``spec``: scenarios x seeds x schemes x controllers x grid, in that order."""
    keys = spec.grid_keys
    values = [v for _, v in spec.grid]
    options = dict(spec.options)
    for ref, seed, scheme, controller in product(spec.scenarios, spec.seeds, spec.schemes, spec.controllers):
        for point in product(*values):
            yield {
                "kind": spec.kind,
                "scenario": ref.label,
                "scenario_source": ref.source,
                "scenario_text": ref.text,
                "scenario_seed": ref.seed,
                "seed": seed,
                "scheme": scheme,
                "controller": controller,
                "grid": dict(zip(keys, point, strict=True)),
                "options": options,
            }


def job_key(job: Mapping[str, Any]) -> str:
    """The job's key: 16 hex digits of the sha256 of its canonical JSON description."""
    return spec_digest(dict(job))


def scenario_of(job: Mapping[str, Any]) -> Any:
    """The job's scenario, grid values applied (a ScenarioError if they do not fit together)."""
    from protocol.scenario_load import load_scenario, parse_scenario_text, with_overrides

    source = job["scenario_source"]
    if source == "default":
        scenario = load_scenario(None)
    elif source == "file":
        scenario = parse_scenario_text(job["scenario_text"], job["scenario"])
    else:
        from protocol.scenario_random import RandomScenarioOptions, generate_scenario

        scenario = generate_scenario(RandomScenarioOptions(seed=int(job["scenario_seed"]))).scenario
    return with_overrides(scenario, job["grid"]) if job["grid"] else scenario


def shared_key(job: Mapping[str, Any]) -> str | None:
    """The key of the work this job shares with others (None: none): a ``track`` job's plan (entry
    points and references), the same for every controller of one scenario, grid point and seed."""
    if job["kind"] != "track":
        return None
    what = {k: job[k] for k in ("scenario_source", "scenario_text", "scenario_seed", "grid", "seed")}
    return spec_digest({"plan": what, "scenario": job["scenario"]})


def prepare(job: Mapping[str, Any]) -> Any:
    """The shared work of :func:`shared_key` (a pure function of the job's scenario, grid and seed):
    what :func:`run_job` takes as ``shared`` instead of computing it again."""
    from lawn_swipt.loop import plan_for_seed

    return plan_for_seed(scenario_of(job), int(job["seed"]))


def run_job(job: Mapping[str, Any], shared: Any = None) -> dict[str, Any]:
    """Run one job: its result record (status ``failed`` with the error and traceback if it raised).

    ``shared``: :func:`prepare` of the job, if the caller has it (the same result either way)."""
    t0 = time.perf_counter()
    record: dict[str, Any] = {"key": job_key(job), "job": dict(job)}
    try:
        summary, rows, *detail = _RUNNERS[job["kind"]](job, shared)
        record.update(status="done", summary=_clean(summary), rows=_clean(rows))
        if detail:
            record["detail"] = _clean(detail[0])
    except Exception as exc:  # noqa: BLE001 - kept in the record: a failed job never loses the campaign
        record.update(
            status="failed",
            error=f"{type(exc).__name__}: {exc}".splitlines()[0] if str(exc) else type(exc).__name__,
            traceback=traceback.format_exc(),
        )
    record["wall_s"] = time.perf_counter() - t0
    record["worker"] = f"{socket.gethostname()}:{os.getpid()}"
    return record


def _clean(value: Any) -> Any:
    """JSON-ready: numpy scalars to Python, inf/NaN to None, tuples to lists."""
    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if hasattr(value, "item") and not isinstance(value, (str, bytes)):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _controller(label: str) -> Any:
    from lawn_swipt.loop import ControllerSpec

    kind, horizon, keep_out = parse_controller(label)
    return ControllerSpec(kind, horizon, keep_out)


def _nearest(clearance: Mapping[str, float]) -> tuple[float, str]:
    if not clearance:
        return math.inf, ""
    name = min(clearance, key=clearance.__getitem__)
    return float(clearance[name]), name


def _track(job: Mapping[str, Any], shared: Any) -> tuple[dict[str, Any], list[dict[str, Any]], dict[str, Any]]:
    import numpy as np

    from lawn_swipt.loop import fly

    scenario = scenario_of(job)
    seed = int(job["seed"])
    starts, refs = shared if shared is not None else prepare(job)
    result = fly(scenario, refs, _controller(job["controller"]), seed, starts_m=starts)
    rows = []
    for t in result.tracks:
        clear, zone = _nearest(t.clearance_m)
        rows.append(
            {
                "uas_id": t.uas_id,
                "rmse_m": t.rmse_m,
                "max_error_m": t.max_error_m,
                "min_clearance_m": clear,
                "nearest_nfz": zone,
                "arrived": bool(t.arrived),
                "arrival_time_s": t.arrival_time_s,
                "slots": int(t.t_s.shape[0]),
                "failed_solves": t.failed_solves,
                "lost_commands": t.lost_commands,
                "median_solve_wall_s": float(np.median(t.solve_time_s)) if t.solve_time_s.size else 0.0,
            }
        )
    starts_text = json.dumps({str(k): list(v) for k, v in sorted(starts.items())})
    return {"starts_m": starts_text}, rows, result.summary()


def _slot_sweep(job: Mapping[str, Any], shared: Any = None) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    import numpy as np

    from gcs_bs.beamforming.sweep import FlightSlots, flight_slots, run_flight
    from lawn_swipt.loop import plan_for_seed
    from protocol.mavlink import command_frame_bits

    scenario = scenario_of(job)
    options = job["options"]
    stride = int(options["stride_by_scheme"].get(job["scheme"], options["stride"]))
    seed = int(job["seed"])
    if seed == 0:
        slots = flight_slots(scenario, stride)  # the planner's references from the scenario's starts
    else:
        _, refs = plan_for_seed(scenario, seed)
        ids = [u.id for u in scenario.uas]
        index = np.arange(0, max(len(refs[i]) for i in ids), stride)
        slots = FlightSlots(
            index=index,
            t_s=index * scenario.control.dt_s,
            position_m=np.stack([[refs[i].state_at(int(n))[:2] for i in ids] for n in index]),
            altitude_m=np.array([u.altitude_m for u in scenario.uas]),
            eta=np.array([u.eh_efficiency for u in scenario.uas]),
        )
    if options["max_slots"] is not None:
        m = int(options["max_slots"])
        slots = FlightSlots(slots.index[:m], slots.t_s[:m], slots.position_m[:m], slots.altitude_m, slots.eta)
    out = run_flight(scenario, job["scheme"], slots, command_frame_bits(False), warm_start=bool(options["warm_start"]))
    ids = [u.id for u in scenario.uas]
    rows = []
    for n in range(out["index"].shape[0]):
        rows.append(
            {
                "slot": int(out["index"][n]),
                "t_s": float(out["t_s"][n]),
                "sum_harvest_w": float(out["harvest_w"][n]),
                "objective_per_w": float(out["objective"][n]),
                "iterations": int(out["iterations"][n]),
                "served": int(out["served"][n]),
                "feasible": int(out["feasible"][n]),
                "served_set": ",".join(str(k) for k, s in zip(ids, out["served_mask"][n], strict=True) if s),
                "harvest_uas_w": json.dumps([float(x) for x in out["harvest_uas_w"][n]]),
                "history_w": json.dumps([float(x) for x in out["histories"][n]]),
                "solve_wall_s": float(out["wall_s"][n]),
                "fallback": int(out["fallback"][n]),
            }
        )
    summary = {
        "n_uas": out["n_uas"],
        "uas_ids": ",".join(str(k) for k in ids),
        "rate_req_bit_per_use": float(out["rate_req"]),
        "stride": stride,
    }
    return summary, rows


def _sitl(job: Mapping[str, Any], shared: Any = None) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    import tempfile
    from pathlib import Path

    from lawn_swipt.launch import LaunchError, RunOptions, SitlRun
    from logs.summary import summarise_run

    scenario = scenario_of(job)
    options = RunOptions(
        seed=int(job["seed"]),
        lockstep=True,
        scheme=job["scheme"],
        controller=job["controller"],
        duration_s=job["options"]["duration_s"],
    )
    with tempfile.TemporaryDirectory(prefix="lawn-campaign-sitl-") as tmp:
        run_dir = Path(tmp) / "run"
        with SitlRun(scenario, run_dir, options) as run:
            status = run.wait()
        if status != 0:
            tail = (
                (run_dir / "gcs.stderr").read_text("utf-8", "replace")[-2000:]
                if (run_dir / "gcs.stderr").exists()
                else ""
            )
            raise LaunchError(f"the GCS exited with status {status}: {tail.strip().splitlines()[-1:] or ''}")
        summary = summarise_run(run_dir)
    rows = [
        {
            "uas_id": u.uas_id,
            "rmse_m": u.rmse_m,
            "max_error_m": u.max_error_m,
            "min_clearance_m": u.min_clearance_m,
            "arrived": bool(u.arrived),
            "arrival_time_s": u.arrival_time_s,
            "slots": u.slots,
            "lost": bool(u.lost),
            "commands_sent": u.commands_sent,
            "commands_decoded": u.commands_decoded,
            "decode_failures": u.decode_failures,
            "mean_eps": u.mean_eps,
            "mean_harvested_power_w": u.mean_harvested_power_w,
            "harvested_energy_j": u.harvested_energy_j,
            "battery_soc": u.battery_soc,
        }
        for u in summary.uas
    ]
    head = {
        "end_reason": summary.end_reason,
        "finished": bool(summary.finished),
        "run_slots": summary.slots,
        "missed_deadlines": summary.missed_deadlines,
    }
    return head, rows


def _stress(job: Mapping[str, Any], shared: Any = None) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    from gcs_bs.errors import GcsUserError
    from gcs_bs.planner import plan_references
    from lawn_swipt.cli.plan_cmd import reference_figures
    from lawn_swipt.loop import fly

    classes = ""
    if job["scenario_source"] == "random" and not job["grid"]:
        from protocol.scenario_random import RandomScenarioOptions, generate_scenario

        generated = generate_scenario(RandomScenarioOptions(seed=int(job["scenario_seed"])))
        scenario, classes = generated.scenario, ",".join(generated.classes)
    else:
        scenario = scenario_of(job)
    try:
        refs = plan_references(scenario)
    except GcsUserError as exc:
        return {"classes": classes, "refused": f"plan: {exc}"}, []
    figures = {k: reference_figures(scenario, refs[k]) for k in refs}
    loss = job["options"]["loss"]
    rows = []
    for link in job["options"]["links"]:
        eps = (scenario.link.target_eps if loss is None else float(loss)) if link == "lossy" else None
        result = fly(scenario, refs, _controller(job["controller"]), int(job["seed"]), link_eps=eps)
        for t in result.tracks:
            clear, zone = _nearest(t.clearance_m)
            fig = figures[t.uas_id]
            edge = fig["min_clearance_edge_m"]
            rows.append(
                {
                    "link": link,
                    "uas_id": t.uas_id,
                    "min_clearance_m": clear,
                    "nearest_nfz": zone,
                    "entered": bool(clear < 0.0),
                    "arrived": bool(t.arrived),
                    "lost_commands": t.lost_commands,
                    "ref_arrived": bool(refs[t.uas_id].arrived),
                    "ref_min_clearance_m": math.inf if edge is None else float(edge),
                    "ref_duration_ratio": float(fig["duration_ratio"]),
                }
            )
    return {"classes": classes, "refused": ""}, rows


def _noop(job: Mapping[str, Any], shared: Any = None) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    sleep_s = float(job["options"]["sleep_s"])
    if sleep_s > 0:
        time.sleep(sleep_s)
    return {}, []


_RUNNERS: dict[str, Callable[[Mapping[str, Any], Any], tuple[Any, ...]]] = {
    "track": _track,
    "slot-sweep": _slot_sweep,
    "sitl": _sitl,
    "stress": _stress,
    "noop": _noop,
}
