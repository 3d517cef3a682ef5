"""The layering rule (README, "Layout"), read from every module's imports with ``ast``.

    protocol  <  pure cores  <  brains  <  process shells  <  deploy

* ``protocol`` — wire, keys, codec, the brain interface, health, and the Zenoh session
  runtime (``protocol.runtime``) — imports none of the other packages;
* pure cores — ``agents.coordination``, ``agents.exploration``, and ``worldsim``'s
  physics and formats — import only ``protocol`` and their own package;
* brains — ``agents.brains`` — import the cores below them, never a shell;
* process shells — ``agents.tiers``, ``worldsim.server`` — never import each other's
  package (``worldsim.bench`` times the physics with the wall clock, but stands at the
  physics' layer: it builds no process);
* ``deploy`` composes processes, and only ``deploy.agent`` builds a shell.

``agents`` and ``worldsim`` never import each other, neither imports ``deploy``, and no
import cycle exists between modules (imports inside functions count: they run too).
"""

from __future__ import annotations

import ast
import shutil
from collections.abc import Iterable
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("protocol", "agents", "worldsim", "deploy")

SHELLS = ("agents.tiers", "worldsim.server")


def layer(module: str) -> int:
    """0 protocol, 1 pure cores, 2 brains, 3 process shells, 4 deploy."""
    top = module.split(".")[0]
    if top == "protocol":
        return 0
    if top == "deploy":
        return 4
    if any(module == s or module.startswith(s + ".") for s in SHELLS):
        return 3
    if module.startswith("agents.brains"):
        return 2
    return 1


def _core(module: str) -> str:
    """``agents.coordination``, ``agents.exploration`` or ``worldsim``."""
    return ".".join(module.split(".")[:2]) if module.startswith("agents.") else "worldsim"


def modules(root: Path) -> dict[str, Path]:
    out: dict[str, Path] = {}
    for package in PACKAGES:
        for path in sorted((root / package).rglob("*.py")):
            parts = path.relative_to(root).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            out[name] = path
    return out


def imports_of(name: str, path: Path, known: Iterable[str]) -> set[str]:
    """The project modules ``name`` imports (``from a import b`` counts ``a.b`` when ``b``
    is a module), wherever in the file the import stands."""
    known = set(known)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        targets: list[str] = []
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, *([base] if base else [])])
            targets = [base, *(f"{base}.{a.name}" for a in node.names)]
        for t in targets:
            if t.split(".")[0] in PACKAGES:
                # the deepest known module the name points into
                while t and t not in known:
                    t = t.rpartition(".")[0]
                if t and t != name:
                    out.add(t)
    return out


def graph(root: Path) -> dict[str, set[str]]:
    mods = modules(root)
    return {name: imports_of(name, path, mods) for name, path in mods.items()}


def violations(root: Path) -> list[str]:
    """Every broken rule in the tree at ``root``, one line each (empty: all kept)."""
    g = graph(root)
    out: list[str] = []
    for mod, deps in sorted(g.items()):
        top = mod.split(".")[0]
        for dep in sorted(deps):
            dtop = dep.split(".")[0]
            if top == "protocol" and dtop != "protocol":
                out.append(f"{mod} imports {dep}: protocol imports no other package")
            elif {top, dtop} == {"agents", "worldsim"}:
                out.append(f"{mod} imports {dep}: agents and worldsim never import each other")
            elif top != "deploy" and dtop == "deploy":
                out.append(f"{mod} imports {dep}: only deploy imports deploy")
            elif layer(mod) == layer(dep) == 1 and _core(mod) != _core(dep):
                out.append(f"{mod} imports {dep}: a pure core imports no other core")
            elif layer(dep) > layer(mod):
                out.append(f"{mod} imports {dep}: upward (layer {layer(mod)} → {layer(dep)})")
            elif layer(dep) == 3 and top == "deploy" and mod != "deploy.agent":
                out.append(f"{mod} imports {dep}: only deploy.agent builds a process shell")
    out += [f"import cycle: {' → '.join(c)}" for c in cycles(g)]
    return out


def cycles(g: dict[str, set[str]]) -> list[list[str]]:
    """One cycle per strongly connected component with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(g.get(v, ())):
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
                found.append(sorted(comp))

    for v in sorted(g):
        if v not in index:
            visit(v)
    return found


def test_the_tree_keeps_the_layering_rule() -> None:
    assert violations(ROOT) == []


def test_every_package_module_is_seen() -> None:
    mods = modules(ROOT)
    assert {"protocol.runtime.session", "agents.tiers.grandmother", "agents.brains.explorer",
            "worldsim.server", "deploy.agent"} <= set(mods)  # fmt: skip


@pytest.fixture
def copy_of_tree(tmp_path: Path) -> Path:
    for package in PACKAGES:
        skip = shutil.ignore_patterns("__pycache__", "*.toml", "*.map")
        shutil.copytree(ROOT / package, tmp_path / package, ignore=skip)
    return tmp_path


@pytest.mark.parametrize(
    ("module", "planted", "expected"),
    [
        ("protocol/keys.py", "from agents.brains import common\n", "protocol imports no other"),
        ("worldsim/sim.py", "import agents.coordination.team\n", "never import each other"),
        ("agents/exploration/astar.py", "from agents.brains import explorer\n", "upward"),
        ("agents/coordination/team.py", "import agents.exploration.grid\n", "no other core"),
        ("agents/brains/planner.py", "from agents.tiers import worker\n", "upward"),
        ("agents/tiers/worker.py", "from deploy import agent\n", "only deploy imports deploy"),
        ("deploy/driver.py", "from agents.tiers import grandmother\n", "only deploy.agent"),
    ],
)
def test_a_planted_bad_import_is_caught(
    copy_of_tree: Path, module: str, planted: str, expected: str
) -> None:
    assert violations(copy_of_tree) == []
    path = copy_of_tree / module
    # inside a function, as a lazy import would be: it still counts
    path.write_text(path.read_text() + f"\n\ndef _planted() -> None:\n    {planted}")
    found = violations(copy_of_tree)
    assert any(expected in v for v in found), found


def test_a_planted_cycle_is_caught(copy_of_tree: Path) -> None:
    launcher = copy_of_tree / "deploy" / "agent.py"
    launcher.write_text(launcher.read_text() + "\nimport deploy.launcher\n")
    found = violations(copy_of_tree)
    assert any(v.startswith("import cycle:") and "deploy.launcher" in v for v in found), found
