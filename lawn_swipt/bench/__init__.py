"""Speed benchmarks behind ``lawn-swipt bench``: each compares against a baseline measured in the same run."""

from __future__ import annotations

__all__: list[str] = []
