"""The layering rules of DEVELOPERS.md, checked on the source (imports at any depth)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
OURS = {"protocol", "logs", "gcs_bs", "uas_sim"}
ALLOWED = {
    "protocol": set(),
    "logs": {"protocol"},
    "uas_sim": {"protocol", "logs"},
    "gcs_bs": {"protocol", "logs"},
}


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text("utf-8"))
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found |= {alias.name.split(".")[0] for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module.split(".")[0])
    return found & OURS


@pytest.mark.parametrize("package", sorted(ALLOWED))
def test_package_imports_only_its_layers(package):
    offenders = []
    for path in sorted((ROOT / package).rglob("*.py")):
        rel = path.relative_to(ROOT)
        if package == "gcs_bs" and rel.parts[:2] == ("gcs_bs", "cli"):
            continue  # the composition root may import everything
        bad = _imports(path) - ALLOWED[package] - {package}
        if bad:
            offenders.append(f"{rel}: {sorted(bad)}")
    assert not offenders, "layering broken:\n" + "\n".join(offenders)


def test_only_the_adapter_imports_pymavlink():
    offenders = []
    for package in OURS:
        for path in (ROOT / package).rglob("*.py"):
            rel = path.relative_to(ROOT)
            if rel.parts[:2] == ("protocol", "mavlink"):
                continue
            tree = ast.parse(path.read_text("utf-8"))
            for node in ast.walk(tree):
                names = [a.name for a in node.names] if isinstance(node, ast.Import) else (
                    [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
                if any(n.split(".")[0] == "pymavlink" for n in names):
                    offenders.append(str(rel))
    assert not offenders, f"pymavlink imported outside protocol.mavlink: {offenders}"
