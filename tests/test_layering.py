"""The stage graph, enforced: which package may import which, no import cycle between files, torch-free bottoms.

Data flows one way -- geometry -> mesh -> FEM -> report, and data -> encoder -> export -> firmware -> host -> Stage 2
-- so each package lists the packages it may import. An edge not listed here is a layering bug, whether the import
sits at the top of a file or inside a function.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

ALLOWED = {
    "tacbase": set(),
    "tacwire": {"tacbase"},
    "tactile_data": {"tacbase"},
    "fingertip_cad": {"tacbase"},
    "fem": {"fingertip_cad", "tacbase"},
    "tacmamba": {"tactile_data", "tacwire", "tacbase"},  # tacwire: the recorder reads the sensor's frames
    "integer_step": {"tacbase"},
    "encoder_export": {"integer_step", "tacmamba", "tactile_data", "tacbase"},
    "firmware_sim": {"encoder_export", "integer_step", "tacmamba", "tactile_data", "tacwire", "tacbase"},
    "sim_tasks": {"tactile_data", "tacbase"},
    "vla_adapter": {"sim_tasks", "firmware_sim", "encoder_export", "integer_step", "tacmamba", "tactile_data",
                    "tacwire", "tacbase"},
    "stage2": {"vla_adapter", "sim_tasks", "tacmamba", "tactile_data", "tacwire", "tacbase"},
}

TORCH_FREE = ["tacbase", "tacwire", "tactile_data", "fingertip_cad", "fem", "integer_step", "sim_tasks",
              "firmware_sim", "firmware_sim.integer_kernel"]


def _packages() -> list[str]:
    return [p for p in ALLOWED if (ROOT / p / "__init__.py").exists()]


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _imports(path: Path) -> set[str]:
    """Every module `path` imports (absolute names; relative imports resolved), at any depth in the file."""
    tree = ast.parse(path.read_text(), filename=str(path))
    package = _module_name(path).split(".")
    if path.name != "__init__.py":
        package = package[:-1]
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            out.add(mod)
            # `from pkg import submodule` imports the submodule too
            out.update(f"{mod}.{a.name}" for a in node.names)
    return out


def _graph() -> dict[str, set[str]]:
    files = {}
    for pkg in _packages():
        for path in (ROOT / pkg).rglob("*.py"):
            files[_module_name(path)] = path
    graph = {}
    for mod, path in files.items():
        graph[mod] = {m for m in _imports(path) if m in files and m != mod}
    return graph


def test_every_package_is_in_the_stage_graph():
    on_disk = {p.parent.name for p in ROOT.glob("*/__init__.py")} - {"tests", "benchmarks"}
    assert on_disk <= set(ALLOWED), f"packages missing from ALLOWED: {sorted(on_disk - set(ALLOWED))}"


def test_packages_import_only_lower_stages():
    bad = []
    for mod, targets in _graph().items():
        src = mod.split(".")[0]
        for t in targets:
            dst = t.split(".")[0]
            if dst != src and dst not in ALLOWED[src]:
                bad.append(f"{mod} -> {t}")
    assert not bad, "imports against the stage graph:\n" + "\n".join(sorted(bad))


def test_no_import_cycle_between_files():
    graph = _graph()
    # a package's __init__ re-exporting its own modules is not a cycle a reader trips over
    for mod in graph:
        graph[mod] = {t for t in graph[mod] if not (t == mod.rsplit(".", 1)[0] and t in graph)}
    color: dict[str, int] = defaultdict(int)
    cycles = []

    def visit(node, stack):
        color[node] = 1
        stack.append(node)
        for nxt in sorted(graph.get(node, ())):
            if color[nxt] == 1:
                cycles.append(stack[stack.index(nxt):] + [nxt])
            elif color[nxt] == 0:
                visit(nxt, stack)
        stack.pop()
        color[node] = 2

    for node in sorted(graph):
        if color[node] == 0:
            visit(node, [])
    assert not cycles, "import cycles:\n" + "\n".join(" -> ".join(c) for c in cycles)


def test_bottom_packages_import_without_torch():
    mods = [m for m in TORCH_FREE if (ROOT / m.split(".")[0] / "__init__.py").exists()]
    code = ("import importlib, sys\n"
            f"for m in {mods!r}:\n"
            "    importlib.import_module(m)\n"
            "    assert 'torch' not in sys.modules, m + ' loaded torch'\n")
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr


def test_tacmamba_never_reaches_the_host_or_stage2():
    """Not by import (the graph test) and not by running it either (a `python -m` child process)."""
    for path in (ROOT / "tacmamba").rglob("*.py"):
        text = path.read_text()
        for higher in ("vla_adapter", "sim_tasks"):
            assert higher not in text, f"{path.relative_to(ROOT)} mentions {higher}"
        for spawn in ('"-m", "stage2"', "'-m', 'stage2'", "import stage2", "from stage2"):
            assert spawn not in text, f"{path.relative_to(ROOT)} runs or imports the Stage-2 package"
