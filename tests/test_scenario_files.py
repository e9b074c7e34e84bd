"""Hostile scenario files: each is refused with one line and exit 2, without blocking or filling memory.

The cases are those of a mutation run over scenario files (issue 16): deep nesting
(RecursionError before), bad encodings (UnicodeDecodeError), ``/dev/zero`` (MemoryError), a
FIFO (hung forever), a 50 MB list (minutes, gigabytes), duplicate keys (last one won), an
alias bomb, a directory.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from lawn_swipt.cli import main
from protocol.errors import ScenarioError
from protocol.scenario_load import MAX_SCENARIO_BYTES, default_scenario_text, load_scenario


def _bomb() -> str:
    lines = ["a0: &a0 [1, 1, 1, 1, 1, 1, 1, 1, 1, 1]"]
    lines += [f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 10) + "]" for i in range(1, 9)]  # 10^9 values expanded
    return "\n".join(lines) + "\n"


def _cases(tmp: Path) -> dict[str, tuple[Path, str]]:
    """name -> (path, a fragment the one line must contain)."""
    fifo = tmp / "fifo.yaml"
    os.mkfifo(fifo)
    files = {
        "deep_flow": ("a: " + "[" * 100_000 + "]" * 100_000, "nesting depth"),
        "deep_block": ("".join(" " * i + "k:\n" for i in range(40)), "nested deeper than 32 levels"),
        "latin1": ("name: caf\xe9\n", "not UTF-8 text (byte 9"),
        "utf16": (default_scenario_text(), "not UTF-8 text"),
        "huge_list": ("x: [" + ", ".join(["1"] * (MAX_SCENARIO_BYTES // 2)) + "]\n", "byte limit"),
        "bomb": (_bomb(), "alias bomb"),
        "duplicate": (
            default_scenario_text().replace("  dt_s: 0.1 ", "  dt_s: 0.1\n  dt_s: 0.2 "),
            "control.dt_s: duplicate key at line",
        ),
    }
    out: dict[str, tuple[Path, str]] = {}
    for name, (text, fragment) in files.items():
        path = tmp / f"{name}.yaml"
        if name == "latin1":
            path.write_bytes(text.encode("latin-1"))
        elif name == "utf16":
            path.write_bytes(text.encode("utf-16"))
        else:
            path.write_text(text, "utf-8")
        out[name] = (path, fragment)
    out["fifo"] = (fifo, "not a regular file")
    out["dev_zero"] = (Path("/dev/zero"), "not a regular file")
    out["directory"] = (tmp, "a directory")
    out["missing"] = (tmp / "missing.yaml", "No such file")
    return out


def test_hostile_files_are_refused_with_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    for name, (path, fragment) in _cases(tmp_path).items():
        with pytest.raises(ScenarioError) as err:
            load_scenario(path)
        assert fragment in str(err.value) and "\n" not in str(err.value), (name, str(err.value))
        assert main(["scenario", "show", str(path)]) == 2, name
        lines = capsys.readouterr().err.strip().splitlines()
        assert len(lines) == 1 and fragment in lines[0] and "Traceback" not in lines[0], (name, lines)


def test_a_file_at_the_size_limit_is_parsed_and_one_byte_more_refused(tmp_path: Path) -> None:
    text = default_scenario_text()
    pad = MAX_SCENARIO_BYTES - len(text.encode("utf-8")) - 1
    at = tmp_path / "at.yaml"
    at.write_text(text + "#" + "x" * pad, "utf-8")
    assert at.stat().st_size == MAX_SCENARIO_BYTES
    assert load_scenario(at) == load_scenario()
    over = tmp_path / "over.yaml"
    over.write_text(text + "#" + "x" * (pad + 1), "utf-8")
    with pytest.raises(ScenarioError, match="byte limit"):
        load_scenario(over)


def test_anchors_and_merge_keys_of_the_default_still_load() -> None:
    # the default shares one battery through an anchor: aliases as such are fine, only their expansion is bounded
    assert "&battery" in default_scenario_text()
    assert len({u.battery for u in load_scenario().uas}) == 1
