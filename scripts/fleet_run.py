"""Fleet run: a generated K-UAS scenario (default 50) flown in lockstep with the ``exact`` scheme,
every slot counted by its beamforming certificate (issue 17, 6), and where the CPU went.

Not part of the test run (it takes minutes). It generates the scenario of
``lawn-swipt scenario random --seed S --uas K --static 2 --moving 0`` (the launcher writes it
as ``scenario.yaml`` in the run directory), flies it with ``lawn-swipt run``'s launcher in
lockstep (a start timeout of 60 s + 3 s per UAS: K vehicle processes import at once on a
shared machine), prints the summary and writes ``fleet.json``: slots, the beamforming slots by
outcome, slot-time percentiles, wall time, load average at start and end, and the CPU seconds
of the GCS and of the vehicles (start-up, flight, total; from ``/proc/PID/stat``, Linux), the
GCS's CPU per slot (sampled at its progress lines, every 10 slots), the vehicles' failsafe
events and hold slots and the GCS's lockstep resynchronisations. Exit 0 when the run finished
and every slot was certified (no Clarabel fallback, no solver failure).

    /work/venv/bin/python scripts/fleet_run.py --out runs/fleet50 [--uas 50] [--seed 1] [--duration S] [--scheme exact]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

__all__ = ["main"]

_TICKS_S = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100


def _cpu_s(pid: int) -> float | None:
    """User + system CPU seconds of process ``pid`` so far (None: gone, or not Linux)."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = text[text.rindex(")") + 2 :].split()  # after "pid (comm) "
    return (int(fields[11]) + int(fields[12])) / _TICKS_S  # utime, stime


@dataclass
class _CpuSampler:
    """The newest CPU reading of each watched process, refreshed every ``period_s`` (a process's
    last reading stays once it has ended)."""

    pids: dict[str, int] = field(default_factory=dict)
    last: dict[str, float] = field(default_factory=dict)
    period_s: float = 0.5
    _stop: threading.Event = field(default_factory=threading.Event)
    _thread: threading.Thread | None = None

    def sample(self) -> dict[str, float]:
        for name, pid in list(self.pids.items()):
            cpu = _cpu_s(pid)
            if cpu is not None:
                self.last[name] = cpu
        return dict(self.last)

    def start(self) -> None:
        def loop() -> None:
            while not self._stop.wait(self.period_s):
                self.sample()

        self._thread = threading.Thread(target=loop, daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join()


def _children(pid: int) -> list[int]:
    """The child processes of ``pid`` (Linux; empty elsewhere)."""
    try:
        return [int(c) for c in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    except OSError:
        return []


def _vehicle_totals(cpu: dict[str, float]) -> float:
    return sum(v for k, v in cpu.items() if k.startswith("uas"))


def _worker_totals(cpu: dict[str, float]) -> float:
    return sum(v for k, v in cpu.items() if k.startswith("gcs_worker"))


def _vehicle_counts(run_dir: Path) -> dict[str, int]:
    """The vehicles' failsafe events, hold slots, stale commands and the GCS's resynchronisations."""
    from logs.reader import open_run
    from logs.records import CountersRecord, ResumeRecord

    run = open_run(run_dir)
    out = {"failsafe_events": 0, "hold_slots": 0, "stale_commands": 0, "skipped_slots": 0}
    for name in sorted({f.process for f in run.files}):
        if not name.startswith("uas"):
            continue
        for c in run.records(CountersRecord, name):
            out["failsafe_events"] += c.failsafe_events
            out["hold_slots"] += c.hold_slots
            out["stale_commands"] += c.stale_commands
            out["skipped_slots"] += c.skipped_slots
    out["gcs_resyncs"] = len(run.records(ResumeRecord, "gcs"))
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, required=True, help="run directory (also gets fleet.json)")
    p.add_argument("--uas", type=int, default=50)
    p.add_argument("--seed", type=int, default=1, help="the scenario generator's seed")
    p.add_argument("--duration", type=float, default=None, help="simulated seconds at most (default: to the end)")
    p.add_argument("--scheme", default="exact")
    args = p.parse_args(argv)

    from lawn_swipt.launch import RunOptions, SitlRun
    from logs.summary import format_summary, summarise_run
    from protocol.scenario_random import RandomScenarioOptions, generate_scenario

    generated = generate_scenario(RandomScenarioOptions(seed=args.seed, n_uas=args.uas, n_static=2, n_moving=0))
    options = RunOptions(
        lockstep=True, duration_s=args.duration, scheme=args.scheme, start_timeout_s=60.0 + 3.0 * args.uas
    )
    load_start = os.getloadavg()
    sampler = _CpuSampler()
    per_10_slots: list[dict[str, float]] = []
    t0 = time.monotonic()
    run = SitlRun(generated.scenario, args.out, options)
    try:
        run.start()
        t_started = time.monotonic()
        assert run.gcs is not None
        sampler.pids = {"gcs": run.gcs.pid, **{f"uas{k}": proc.pid for k, proc in run.vehicles.items()}}
        for i, pid in enumerate(_children(run.gcs.pid)):  # the controller worker (gcs_bs.control.bank)
            sampler.pids[f"gcs_worker{i}"] = pid
        at_start = sampler.sample()
        sampler.start()
        last = {"wall": t_started, "gcs": at_start.get("gcs", 0.0), "slot": 0}

        def progress(n: int, total: int) -> None:
            now, gcs = time.monotonic(), _cpu_s(run.gcs.pid) if run.gcs is not None else None
            if gcs is None:
                return
            slots = n - int(last["slot"])
            per_10_slots.append(
                {
                    "slots_to": n,
                    "wall_s_per_slot": (now - last["wall"]) / max(1, slots),
                    "gcs_cpu_s_per_slot": (gcs - last["gcs"]) / max(1, slots),
                }
            )
            last.update(wall=now, gcs=gcs, slot=n)
            print(f"slot {n}/{total}: {per_10_slots[-1]}", flush=True)

        status = run.wait(progress, timeout_s=None)
        t_flown = time.monotonic()
        at_end = sampler.sample()
    finally:
        run.stop()
        sampler.close()
    wall_s = time.monotonic() - t0
    summary = summarise_run(args.out)
    print(format_summary(summary))
    b = summary.beamforming_slots
    cpu = {
        "gcs_start_s": at_start.get("gcs", 0.0),
        "gcs_flight_s": at_end.get("gcs", 0.0) - at_start.get("gcs", 0.0),
        "gcs_worker_flight_s": _worker_totals(at_end) - _worker_totals(at_start),
        "vehicles_start_s": _vehicle_totals(at_start),
        "vehicles_flight_s": _vehicle_totals(at_end) - _vehicle_totals(at_start),
        "vehicle_flight_s_max": max(
            (at_end.get(k, 0.0) - at_start.get(k, 0.0) for k in at_end if k.startswith("uas")), default=0.0
        ),
    }
    result = {
        "uas": args.uas,
        "seed": args.seed,
        "scheme": args.scheme,
        "duration_s": args.duration,
        "gcs_status": status,
        "end_reason": summary.end_reason,
        "slots": summary.slots,
        "beamforming_slots": b,
        "solver_failures": summary.solver_failures,
        "slot_time_s": summary.slot_time_s,
        "arrived": sum(u.arrived for u in summary.uas),
        "wall_s": wall_s,
        "start_wall_s": t_started - t0,
        "flight_wall_s": t_flown - t_started,
        "cpu_s": cpu,
        "per_10_slots": per_10_slots,
        "vehicles": _vehicle_counts(args.out),
        "load_average_start": load_start,
        "load_average_end": os.getloadavg(),
    }
    (args.out / "fleet.json").write_text(json.dumps(result, indent=2))
    print(json.dumps({k: v for k, v in result.items() if k != "per_10_slots"}, indent=2))
    certified = b.get("certified", 0) == summary.slots and not summary.solver_failures
    return 0 if status == 0 and certified else 1


if __name__ == "__main__":
    raise SystemExit(main())
