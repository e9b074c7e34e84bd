"""lawn-swipt: the composition root that puts the base station and the vehicles together.

The layers below it never import each other: ``protocol`` (the shared contract), ``logs``
(MCAP record/read/replay), ``gcs_bs`` (the base station) and ``uas_sim`` (the vehicle).
This package is the only one that imports both ends:

- ``lawn_swipt.cli``: the ``lawn-swipt`` command, one module per subcommand;
- ``lawn_swipt.launch``: starts a SITL run (one GCS process, one process per vehicle);
- ``lawn_swipt.kit`` and ``lawn_swipt.pytest_plugin``: the public testing kit;
- ``lawn_swipt.loop``: the in-process closed loop (planner, controllers and truth models, no sockets);
- ``lawn_swipt.bench``: the speed benchmarks behind ``lawn-swipt bench``.
"""

from __future__ import annotations

__all__ = ["__version__"]

__version__ = "0.4.0"
