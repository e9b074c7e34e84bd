"""Which seeded random stream serves what: the one table of the project's random streams.

Every random draw of a run comes from a ``numpy.random.Generator`` returned here, seeded by
``default_rng(entropy)`` with the entropy list of the table (a ``SeedSequence`` over those
words). ``seed`` is the run's seed (``Scenario.seed`` unless a command overrides it),
``run`` the index of a Monte Carlo run (0 for a single flight: ``lawn-swipt track --seeds``
numbers its runs 0, 1, ...), ``k`` a UAS's MAVLink system id (>= 1) and ``n`` a slot.

==========================  =======================  ==============================================
stream                      entropy                  used by
==========================  =======================  ==============================================
wind gusts of UAS k         ``[seed, run, k]``       the vehicle process and the in-process loops
entry points of run ``run`` ``[seed, run, 0]``       ``lawn_swipt.loop.plan_for_seed`` (run >= 1)
decode draw of UAS k, n     ``[seed, run, k, n, 1]`` the vehicle's receiver, one Generator a slot
random-ps scheme's splits   ``[seed, 0, 0, 2]``      the station's ``SlotDecider``
one-slot tools              ``seed``                 ``lawn-swipt slot``, ``bench slot``, sweeps
random scenario ``seed``    ``[seed, 0, 0, 3]``      ``protocol.scenario_random`` (its retries too)
UAS added by ``run -n K``   ``[seed, 0, 0, 4]``      ``protocol.scenario_fleet`` (their starts, goals)
figure bootstrap            ``[seed, 0, 0, 5]``      ``lawn-swipt campaign plot``'s bootstrap CIs
==========================  =======================  ==============================================

The words never collide: a wind stream has three words with ``k >= 1``, the entry points
three with 0 last, the decode draws five and the random-ps, random-scenario, added-fleet and
bootstrap streams four (last word 2, 3, 4 and 5). The in-process
``track`` loop and the networked vehicle use the same wind stream, so both fly the same
wind; each decode draw has its own stream so a lost or reordered datagram never shifts the
draws of later slots; every controller of one Monte Carlo run sees the same wind and entry
points (common random numbers).
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "bootstrap_rng",
    "decode_uniform",
    "entry_point_rng",
    "fleet_rng",
    "random_ps_rng",
    "scenario_rng",
    "tool_rng",
    "wind_rng",
]

_DECODE_STREAM = 1
_RANDOM_PS_STREAM = 2
_SCENARIO_STREAM = 3
_FLEET_STREAM = 4
_BOOTSTRAP_STREAM = 5


def wind_rng(seed: int, uas_id: int, seed_index: int = 0) -> np.random.Generator:
    """The Generator of UAS ``uas_id``'s wind gusts in run ``seed_index``."""
    return np.random.default_rng([seed, seed_index, uas_id])


def entry_point_rng(seed: int, seed_index: int) -> np.random.Generator:
    """The Generator of run ``seed_index``'s random boundary entry points."""
    return np.random.default_rng([seed, seed_index, 0])


def decode_uniform(seed: int, uas_id: int, slot: int, seed_index: int = 0) -> float:
    """The uniform U(0, 1) drawn for the decode of slot ``slot``: decoded when it is >= eps."""
    return float(np.random.default_rng([seed, seed_index, uas_id, slot, _DECODE_STREAM]).random())


def random_ps_rng(seed: int) -> np.random.Generator:
    """The Generator of the random-ps scheme's splits at the station (one per run)."""
    return np.random.default_rng([seed, 0, 0, _RANDOM_PS_STREAM])


def scenario_rng(seed: int) -> np.random.Generator:
    """The Generator of ``lawn-swipt scenario random --seed seed``: every draw of the generated
    scenario, its retries included (so one seed gives one file)."""
    return np.random.default_rng([seed, 0, 0, _SCENARIO_STREAM])


def fleet_rng(seed: int) -> np.random.Generator:
    """The Generator of the starts and destinations of the UAS ``run -n K`` adds beyond a scenario's fleet."""
    return np.random.default_rng([seed, 0, 0, _FLEET_STREAM])


def tool_rng(seed: int) -> np.random.Generator:
    """The Generator of a one-slot tool (``slot``, ``bench slot``, the sweeps): random-ps splits
    and a bench's synthetic positions."""
    return np.random.default_rng(seed)


def bootstrap_rng(seed: int) -> np.random.Generator:
    """The Generator of a figure's bootstrap resamples (``campaign plot --seed seed``)."""
    return np.random.default_rng([seed, 0, 0, _BOOTSTRAP_STREAM])
