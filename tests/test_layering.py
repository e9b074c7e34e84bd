"""The layering rules of DEVELOPERS.md, checked on the source (imports at any depth, no exemption).

Besides ``import`` statements, a package can reach another by naming it to a subprocess
(``python -m uas_sim``) or to ``importlib``; every string constant that names one of our
packages as a module (``uas_sim``, ``gcs_bs.control.bank``) counts as an import here.
"""

from __future__ import annotations

import ast
import itertools
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
OURS = {"protocol", "logs", "gcs_bs", "uas_sim", "lawn_swipt"}
ALLOWED = {
    "protocol": set(),
    "logs": {"protocol"},
    "uas_sim": {"protocol", "logs"},
    "gcs_bs": {"protocol", "logs"},
    "lawn_swipt": {"protocol", "logs", "gcs_bs", "uas_sim"},
}


def _module_names() -> set[str]:
    return {_module_of(p) for pkg in OURS for p in (ROOT / pkg).rglob("*.py")}


def _imports(path: Path, modules: set[str] | None = None) -> set[str]:
    """Our top-level packages that ``path`` imports, or names as a module in a string constant.

    A string names a module when it is a dotted name of one of our modules
    (``"gcs_bs.control.bank"``, for ``importlib`` or ``-m``), or any of our module names right
    after ``"-m"`` in an argument list (``[sys.executable, "-m", "uas_sim"]``).
    """
    modules = _module_names() if modules is None else modules
    tree = ast.parse(path.read_text("utf-8"))
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found |= {alias.name.split(".")[0] for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module.split(".")[0])
        elif isinstance(node, ast.Constant) and isinstance(node.value, str):
            if "." in node.value and node.value in modules:
                found.add(node.value.split(".")[0])
        elif isinstance(node, (ast.List, ast.Tuple, ast.Call)):
            items = node.args if isinstance(node, ast.Call) else node.elts
            for before, item in itertools.pairwise(items):
                if (
                    isinstance(before, ast.Constant)
                    and before.value == "-m"
                    and isinstance(item, ast.Constant)
                    and isinstance(item.value, str)
                    and item.value in modules
                ):
                    found.add(item.value.split(".")[0])
    return found & OURS


def _module_of(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _import_graph() -> dict[str, set[str]]:
    """Module -> the modules of ours it imports at module level or inside functions."""
    modules = {_module_of(p): p for pkg in OURS for p in (ROOT / pkg).rglob("*.py")}
    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        deps: set[str] = set()
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        for node in ast.walk(ast.parse(path.read_text("utf-8"))):
            targets: list[str] = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                    base = ".".join(anchor + ([base] if base else []))
                targets = [base] + [f"{base}.{a.name}" for a in node.names]
            for target in targets:
                if target in modules and target != name:
                    deps.add(target)
        graph[name] = deps
    return graph


def test_the_folder_tree_has_every_layer():
    for package in OURS:
        assert (ROOT / package / "__init__.py").is_file(), package


@pytest.mark.parametrize("package", sorted(ALLOWED))
def test_package_imports_only_its_layers(package):
    offenders = []
    for path in sorted((ROOT / package).rglob("*.py")):
        bad = _imports(path) - ALLOWED[package] - {package}
        if bad:
            offenders.append(f"{path.relative_to(ROOT)}: {sorted(bad)}")
    assert not offenders, "layering broken:\n" + "\n".join(offenders)


def test_module_strings_are_seen(tmp_path):
    """The check itself: a subprocess module string or an importlib name is an import; a title is not."""
    probe = tmp_path / "probe.py"
    probe.write_text(
        'import subprocess\nsubprocess.run(["python", "-m", "uas_sim"])\n'
        'MODULES = ("gcs_bs.control.bank",)\nTITLE = "lawn_swipt.GcsDecision"\n',
        "utf-8",
    )
    assert _imports(probe) == {"uas_sim", "gcs_bs"}


def test_no_import_cycles():
    """No module imports itself back through others, at any depth (module level or not)."""
    graph = _import_graph()
    state: dict[str, int] = {}
    cycles: list[list[str]] = []

    def visit(node: str, stack: list[str]) -> None:
        state[node] = 1
        stack.append(node)
        for dep in sorted(graph[node]):
            # a package importing its own submodules (``__init__`` re-exports) is not a cycle
            if dep.startswith(node + "."):
                continue
            if state.get(dep) == 1:
                if not node.startswith(dep + "."):
                    cycles.append(stack[stack.index(dep) :] + [dep])
            elif dep not in state:
                visit(dep, stack)
        stack.pop()
        state[node] = 2

    for module in sorted(graph):
        if module not in state:
            visit(module, [])
    assert not cycles, "import cycles:\n" + "\n".join(" -> ".join(c) for c in cycles)


def test_only_the_adapter_imports_pymavlink():
    offenders = []
    for package in OURS:
        for path in (ROOT / package).rglob("*.py"):
            rel = path.relative_to(ROOT)
            if rel.parts[:2] == ("protocol", "mavlink"):
                continue
            tree = ast.parse(path.read_text("utf-8"))
            for node in ast.walk(tree):
                names = (
                    [a.name for a in node.names]
                    if isinstance(node, ast.Import)
                    else ([node.module or ""] if isinstance(node, ast.ImportFrom) else [])
                )
                if any(n.split(".")[0] == "pymavlink" for n in names):
                    offenders.append(str(rel))
    assert not offenders, f"pymavlink imported outside protocol.mavlink: {offenders}"
