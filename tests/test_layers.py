"""The import rules of docs/design.md, checked on the source: layers import only downward, no circles.

Every ``import`` and ``from ... import`` statement counts, including those inside functions (a
lazy import is still a dependency, and a circle hidden in a function is still a circle).

    cli -> studies -> execute -> results -> sim -> config -> controllers, models

``runner/envs`` (the Gymnasium environment and the controller-as-policy adapter) uses results, sim and
config; nothing below it (results, sim, config, controllers, models) imports it.
``runner/testing.py`` and ``runner/scaffold.py`` (plug-in authoring) may use config, controllers and
models only.  ``controllers`` never imports the runner, mujoco or rerun; ``models`` holds data only.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: Source folder of each top-level package of the distribution.
FOLDERS = {"tt3000": ROOT / "tt3000", "tt3000.models": ROOT / "models",
           "tt3000.controllers": ROOT / "controllers", "tt3000.runner": ROOT / "runner"}
#: Runner layers, top first.
LAYERS = ("cli", "studies", "execute", "results", "sim", "config")
#: Rank of every unit: a unit may import units of lower rank, and its own.
RANK = {"tt3000.__main__": 100, "tt3000": 90, **{f"runner.{name}": 80 - 10 * i for i, name in enumerate(LAYERS)},
        "runner.envs": 55, "runner.authoring": 35, "runner": 5, "controllers": 2, "models": 1}


def modules() -> dict[str, Path]:
    out = {}
    for pkg, folder in FOLDERS.items():
        for path in sorted(folder.rglob("*.py")):
            rel = path.relative_to(folder).with_suffix("")
            parts = [p for p in rel.parts if p != "__init__"]
            if pkg == "tt3000" and parts and parts[0] in ("models", "controllers", "runner"):
                continue
            out[".".join([pkg, *parts])] = path
    return out


def imports(name: str, path: Path, known: set[str]) -> set[str]:
    """Modules of the package that the module ``name`` imports (absolute names).

    ``from pkg import mod`` depends on pkg.mod (pkg itself is then only its parent package, which
    Python imports first in any case); ``from pkg.mod import function`` depends on pkg.mod.
    """
    tree = ast.parse(path.read_text(encoding="utf-8"))
    is_pkg = path.name == "__init__.py"
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split(".") if is_pkg else name.split(".")[:-1]
                base = base[: len(base) - node.level + 1]
                mod = ".".join([*base, node.module] if node.module else base)
            else:
                mod = node.module or ""
            subs = {f"{mod}.{a.name}" for a in node.names} & known
            found |= subs if subs else {mod}
    return {m for m in found if m == "tt3000" or m.startswith("tt3000.")}


def unit(mod: str) -> str:
    """The layer a module belongs to."""
    if mod in ("tt3000", "tt3000.__main__"):
        return mod
    parts = mod.split(".")[1:]
    if parts[0] in ("controllers", "models"):
        return parts[0]
    if len(parts) > 1 and parts[1] in (*LAYERS, "envs"):
        return f"runner.{parts[1]}"
    if len(parts) > 1 and parts[1] in ("testing", "scaffold"):
        return "runner.authoring"
    return "runner"  # runner/__init__.py


@pytest.fixture(scope="module")
def graph() -> dict[str, set[str]]:
    mods = modules()
    g = {}
    for name, path in mods.items():
        deps = set()
        for m in imports(name, path, set(mods)):
            while m not in mods and "." in m:  # `from pkg.mod import function` -> pkg.mod
                m = m.rpartition(".")[0]
            if m in mods and m != name:
                deps.add(m)
        g[name] = deps
    return g


def test_the_checker_sees_every_layer(graph):
    """A checker that found no modules, or no imports, would pass anything."""
    units = {unit(m) for m in graph}
    assert {f"runner.{name}" for name in (*LAYERS, "envs")} <= units
    assert sum(len(d) for d in graph.values()) > 50


def test_layers_import_only_downward(graph):
    upward = sorted(f"{a} ({unit(a)}) imports {b} ({unit(b)})" for a, deps in graph.items() for b in deps
                    if RANK[unit(b)] > RANK[unit(a)])
    assert not upward, "imports against the layering:\n" + "\n".join(upward)


def test_authoring_and_controllers_stay_off_the_simulator(graph):
    bad = []
    for a, deps in graph.items():
        u = unit(a)
        if u in ("runner.authoring", "controllers", "models"):
            allowed = {"runner.authoring": {"runner.authoring", "runner.config", "controllers", "models", "runner"},
                       "controllers": {"controllers"}, "models": {"models"}}[u]
            bad += [f"{a} imports {b}" for b in deps if unit(b) not in allowed]
    assert not bad, "\n".join(bad)


def test_no_import_circles(graph):
    """No cycle among modules (Tarjan's strongly connected components)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    cycles = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                cycles.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    assert not cycles, "import circles:\n" + "\n".join(" <-> ".join(c) for c in cycles)


def test_no_third_party_simulator_in_controllers():
    bad = []
    for path in sorted((ROOT / "controllers").rglob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else (
                [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            bad += [f"{path.name} imports {n}" for n in names if n.split(".")[0] in ("mujoco", "rerun")]
    assert not bad, "\n".join(bad)
