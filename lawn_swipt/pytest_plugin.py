"""pytest plugin: a ``lawn_sitl`` fixture that runs a SITL for the test, plus free UDP ports.

Registered through the ``pytest11`` entry point, so installing lawn-swipt is enough::

    import pytest

    @pytest.mark.lawn_sitl(vehicles=2, seed=7, duration_s=10, mavlink_out=1)
    def test_my_gcs_sees_the_fleet(lawn_sitl):
        listener = lawn_sitl.mavlink_out[0]          # "udpout:127.0.0.1:<port>" the vehicles stream to
        lawn_sitl.wait_for_slot(20)
        ...

Options come from the ``lawn_sitl`` marker, or from ``request.param`` when the fixture is
parametrised indirectly (``@pytest.mark.parametrize("lawn_sitl", [{"seed": 1}], indirect=True)``);
both are the keyword arguments of :func:`lawn_swipt.kit.launch_sitl`, with ``mavlink_out``
also accepting a count N (N free ports reserved for this test, released at teardown) and
``scenario`` a path or a Scenario. The run lives in the test's ``tmp_path``; every process is
stopped and every log finished at teardown, also when the test failed.

``lawn_udp_port`` returns a reserver of free UDP ports (:func:`lawn_swipt.ports.reserve_udp_port`):
below the kernel's ephemeral range and locked per machine, so parallel pytest-xdist workers
never get the same port and no process's ``bind(0)`` takes it meanwhile.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pytest

if TYPE_CHECKING:
    from lawn_swipt.kit import SitlHandle

__all__ = ["lawn_sitl", "lawn_sitl_spawns", "lawn_udp_port", "pytest_configure", "sitl_options"]

_MARKER = "lawn_sitl"


def pytest_configure(config: pytest.Config) -> None:
    """Declare the ``lawn_sitl`` marker (so ``--strict-markers`` accepts it)."""
    config.addinivalue_line(
        "markers",
        f"{_MARKER}(**options): options of the lawn_sitl fixture: scenario, seed, vehicles, lockstep, "
        "duration_s, mavlink_out (endpoints or a count of free ports), signing, ... (see lawn_swipt.kit.launch_sitl)",
    )


def sitl_options(request: pytest.FixtureRequest) -> dict[str, Any]:
    """The fixture's options for this test: the closest ``lawn_sitl`` markers, then ``request.param``."""
    options: dict[str, Any] = {}
    for marker in reversed(list(request.node.iter_markers(_MARKER))):  # module, class, then function wins
        if marker.args:
            raise pytest.UsageError(f"@pytest.mark.{_MARKER} takes keyword arguments only, got {marker.args!r}")
        options.update(marker.kwargs)
    param = getattr(request, "param", None)
    if param is not None:
        if not isinstance(param, dict):
            raise pytest.UsageError(f"indirect parameters of {_MARKER} must be dicts of options, got {param!r}")
        options.update(param)
    return options


@pytest.fixture
def lawn_udp_port() -> Iterator[Callable[..., int]]:
    """``lawn_udp_port(host="127.0.0.1") -> port``: a free UDP port, held until the test ends."""
    from lawn_swipt.ports import reserve_udp_port

    held = []

    def reserve(host: str = "127.0.0.1") -> int:
        r = reserve_udp_port(host)
        held.append(r)
        return r.port

    try:
        yield reserve
    finally:
        for r in held:
            r.release()


@pytest.fixture(scope="session")
def lawn_sitl_spawns() -> dict[str, dict[int, tuple[float, ...]]]:
    """Entry states already planned in this session, by scenario text (planning is deterministic)."""
    return {}


@pytest.fixture
def lawn_sitl(
    request: pytest.FixtureRequest, tmp_path: Path, lawn_sitl_spawns: dict[str, dict[int, tuple[float, ...]]]
) -> Iterator[SitlHandle]:
    """A running SITL (:class:`lawn_swipt.kit.SitlHandle`), stopped at teardown."""
    from lawn_swipt.kit import launch_sitl, resolve_scenario
    from lawn_swipt.ports import reserve_udp_port
    from protocol.scenario_load import dump_scenario

    options = sitl_options(request)
    scenario = resolve_scenario(options.pop("scenario", None), options.pop("vehicles", None))
    key = dump_scenario(scenario)
    if "spawns" not in options and key in lawn_sitl_spawns:
        options["spawns"] = lawn_sitl_spawns[key]
    held = []
    outs = options.get("mavlink_out", ())
    if isinstance(outs, int):
        held = [reserve_udp_port() for _ in range(outs)]
        options["mavlink_out"] = tuple(r.endpoint("udpout") for r in held)
    options.setdefault("run_dir", tmp_path / "sitl")
    try:
        with launch_sitl(scenario, **options) as handle:
            lawn_sitl_spawns.setdefault(key, handle.spawns)
            yield handle
    finally:
        for r in held:
            r.release()
