"""Load the lawn-swipt pytest plugin for this suite unless its entry point already did."""

from __future__ import annotations

import importlib.metadata
import os

_PLUGIN = "lawn_swipt.pytest_plugin"
_AUTOLOADED = not os.environ.get("PYTEST_DISABLE_PLUGIN_AUTOLOAD") and any(
    ep.value == _PLUGIN for ep in importlib.metadata.entry_points(group="pytest11")
)
pytest_plugins = [] if _AUTOLOADED else [_PLUGIN]

# The suite's property tests draw the same examples every run (a CI failure reproduces as is;
# no example database carried between runs): deterministic by construction, like the runs.
from hypothesis import settings  # noqa: E402

settings.register_profile("lawn-swipt", derandomize=True, database=None)
settings.load_profile("lawn-swipt")


def pytest_configure(config: object) -> None:
    """Compile the dual solver's numba kernels once, in the controlling process, before any
    test (or xdist worker) starts: on a fresh clone that is ~15 s of CPU, which every GCS the
    tests launch would otherwise pay in parallel until one of them had written numba's cache."""
    if hasattr(config, "workerinput"):  # an xdist worker: the controller has compiled them
        return
    from gcs_bs.beamforming.dual import warm_up

    warm_up()
