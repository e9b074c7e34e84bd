"""Campaigns: many jobs (scenarios x seeds x schemes x controllers x parameter grids) on Dask.

- :mod:`lawn_swipt.campaign.spec`: the spec YAML, checked before any job starts;
- :mod:`lawn_swipt.campaign.jobs`: one job's description, key and pure function -> result record;
- :mod:`lawn_swipt.campaign.engine`: running the jobs (serial, a LocalCluster, or a scheduler);
- :mod:`lawn_swipt.campaign.results`: the campaign folder, per-job result files and the table.
"""

from __future__ import annotations

__all__: list[str] = []
