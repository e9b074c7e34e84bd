"""Load the lawn-swipt pytest plugin for this suite unless its entry point already did."""

from __future__ import annotations

import importlib.metadata
import os

_PLUGIN = "lawn_swipt.pytest_plugin"
_AUTOLOADED = not os.environ.get("PYTEST_DISABLE_PLUGIN_AUTOLOAD") and any(
    ep.value == _PLUGIN for ep in importlib.metadata.entry_points(group="pytest11")
)
pytest_plugins = [] if _AUTOLOADED else [_PLUGIN]
