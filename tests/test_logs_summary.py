"""Which truth records are a UAS's flight (``logs.summary.flight_records``)."""

from __future__ import annotations

from dataclasses import dataclass

from logs.summary import flight_records


@dataclass(frozen=True)
class _Rec:
    """What flight_records reads of a truth or link record: its slot."""

    slot: int
    final: bool = False


def _truth(slots: range, final: int | None = None) -> list[_Rec]:
    rows = [_Rec(n) for n in slots]
    if final is not None:
        rows.append(_Rec(final, final=True))
    return rows


def test_hold_slots_after_the_last_command_are_not_part_of_the_flight() -> None:
    """Commanded slots 0..29; the vehicle then held on its own clock for slots 30..40 (wall-clock
    dependent, until the launcher stopped it) and logged its final state at slot 41."""
    draws = [_Rec(n) for n in range(30)]
    rows = flight_records(_truth(range(41), final=41), draws)
    assert [r.slot for r in rows] == list(range(31))  # the flight and the state it ended in
    stopped_at_once = flight_records(_truth(range(30), final=30), draws)
    assert [r.slot for r in stopped_at_once] == list(range(31))


def test_uncommanded_slots_before_the_last_command_count() -> None:
    """A hold while a restarted GCS came up (slots 20..34), then commanded again from slot 35."""
    draws = [_Rec(n) for n in [*range(20), *range(35, 50)]]
    truth = list(reversed(_truth(range(60), final=60)))  # any order in, slot order out
    assert [r.slot for r in flight_records(truth, draws)] == list(range(51))


def test_without_commands_every_record_counts() -> None:
    assert [r.slot for r in flight_records(_truth(range(3), final=3), [])] == [0, 1, 2, 3]
