"""A collected campaign table as columns of numpy arrays, read for ``campaign plot``.

The table is the Parquet or CSV file ``campaign collect`` writes (Parquet only where pyarrow is
installed). Columns keep their names; numbers become float arrays, everything else str arrays.
A figure asks for the columns it needs with :meth:`CampaignTable.require`, which refuses a
table that lacks them with one line naming the file, the figure and the missing columns.
"""

from __future__ import annotations

import csv
import importlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from lawn_swipt.errors import UsageError

__all__ = ["CampaignTable", "read_table", "split_floats"]


@dataclass(frozen=True, eq=False)
class CampaignTable:
    """Columns of equal length; ``source`` names the file in error messages; ``manifest`` is the
    campaign's ``campaign.json`` when the table sits in its campaign folder (else empty)."""

    columns: dict[str, np.ndarray]
    source: str
    manifest: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return next(iter(self.columns.values())).shape[0] if self.columns else 0

    def has(self, *names: str) -> bool:
        """Whether every named column is present."""
        return all(n in self.columns for n in names)

    def require(self, names: tuple[str, ...], what: str) -> None:
        """Refuse (one line) a table without the columns ``what`` (a figure) needs."""
        missing = [n for n in names if n not in self.columns]
        if missing:
            raise UsageError(f"{self.source}: {what} needs column(s) {', '.join(missing)}, which the table lacks")

    def col(self, name: str) -> np.ndarray:
        """One column (KeyError if absent: call :meth:`require` first)."""
        return self.columns[name]

    def where(self, mask: np.ndarray) -> CampaignTable:
        """The rows where ``mask`` is true."""
        return CampaignTable({k: v[mask] for k, v in self.columns.items()}, self.source, self.manifest)

    def option(self, name: str, default: Any = None) -> Any:
        """A spec option (``options.NAME`` of the manifest's spec), ``default`` when unknown."""
        spec = self.manifest.get("spec") or {}
        options = spec.get("options") or {}
        return options.get(name, default) if isinstance(options, dict) else default

    def distinct(self, name: str) -> list:
        """A column's distinct values in order of first appearance (numbers sorted)."""
        values = list(dict.fromkeys(self.columns[name].tolist()))
        if self.columns[name].dtype.kind == "f":
            values = sorted(v for v in values if v == v)
        return values


def _column(values: list[str]) -> np.ndarray:
    """Floats when every non-empty cell parses as one (and one is not empty), else strings."""
    if all(v == "" for v in values):
        return np.array(values, dtype=str)
    try:
        return np.array([float(v) if v != "" else np.nan for v in values], dtype=float)
    except ValueError:
        return np.array(values, dtype=str)


def _read_csv(path: Path) -> dict[str, np.ndarray]:
    with path.open(newline="") as fh:
        reader = csv.reader(fh)
        header = next(reader, None)
        if not header:
            raise UsageError(f"{path}: empty table (no header line)")
        rows = list(reader)
    bad = [i + 2 for i, r in enumerate(rows) if len(r) != len(header)]
    if bad:
        raise UsageError(f"{path}: line {bad[0]} has a different number of cells than the header")
    return {name: _column([r[i] for r in rows]) for i, name in enumerate(header)}


def _read_parquet(path: Path) -> dict[str, np.ndarray]:
    try:
        pq = importlib.import_module("pyarrow.parquet")
    except ImportError as exc:
        raise UsageError(f"{path}: reading Parquet needs pyarrow, which is not installed") from exc
    table = pq.read_table(path)
    out: dict[str, np.ndarray] = {}
    for name in table.column_names:
        values = table.column(name).to_pylist()
        if values and isinstance(values[0], list):
            out[name] = np.array([";".join(repr(float(x)) for x in v) for v in values], dtype=str)
        else:
            out[name] = _column(["" if v is None else str(v) for v in values])
    return out


def read_table(path: str | Path) -> CampaignTable:
    """The collected table at ``path`` (a file, or a campaign folder holding one)."""
    p = Path(path)
    if p.is_dir():
        found = [p / n for n in ("table.parquet", "table.csv") if (p / n).is_file()]
        if not found:
            raise UsageError(f"{p}: no collected table (table.parquet or table.csv); run `lawn-swipt campaign collect`")
        p = found[0]
    if not p.is_file():
        raise UsageError(f"{p}: no such table")
    cols = _read_parquet(p) if p.suffix == ".parquet" else _read_csv(p)
    manifest: dict[str, Any] = {}
    if (p.parent / "campaign.json").is_file():
        try:
            manifest = json.loads((p.parent / "campaign.json").read_text("utf-8"))
        except (OSError, ValueError) as exc:
            raise UsageError(f"{p.parent / 'campaign.json'}: cannot read: {exc}") from None
    return CampaignTable(cols, str(p), manifest if isinstance(manifest, dict) else {})


def split_floats(cell: str) -> tuple[float, ...]:
    """A list cell (``;``-separated floats, as the CSV stores a per-iteration history)."""
    text = str(cell).strip().strip("[]")
    if not text:
        return ()
    return tuple(float(x) for x in text.replace(",", ";").split(";") if x.strip())
