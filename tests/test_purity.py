"""The pure cores import no network, event loop, wire codec or clock (STYLE.md habit 1);
the robots' algorithms also never import the simulator's ground truth."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
IMPURE = {"zenoh", "asyncio", "msgpack", "time", "datetime", "random"}
WORLDSIM_CORE = (
    "world", "generate", "formats", "files", "raycast", "geometry", "robots", "sim",
    "pacing", "conformance", "placement", "schedule", "scantable", "scanning", "motion",
    "kernels",
)  # fmt: skip

PROTOCOL_CORE = ("keys", "messages", "bodies", "errors", "brain", "health", "superstep")

CORES = {
    # package: (files, extra forbidden top-level modules, allowed worldsim modules)
    "agents/coordination": (None, {"networkx"}, frozenset()),
    "agents/exploration": (None, {"networkx"}, frozenset()),
    "agents/brains": (None, {"networkx"}, frozenset()),
    "worldsim": (WORLDSIM_CORE, {"agents", "protocol"}, None),
    # the protocol's pure half: the wire models, the brain interface, the superstep and
    # health machines (codec: msgpack; runtime/: the Zenoh session)
    "protocol": (PROTOCOL_CORE, {"agents", "worldsim", "deploy"}, None),
}


def imports(path: Path) -> list[str]:
    out: list[str] = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module:
            out.append(node.module)
    return out


@pytest.mark.parametrize("package", sorted(CORES))
def test_pure_core_imports_nothing_impure(package: str) -> None:
    names, extra, allowed_worldsim = CORES[package]
    folder = ROOT / package
    files = (
        sorted(folder.glob("*.py")) if names is None else [folder / f"{n}.py" for n in names]
    )
    assert files and all(f.is_file() for f in files)
    for path in files:
        for name in imports(path):
            top = name.split(".")[0]
            assert top not in IMPURE | extra, f"{path.relative_to(ROOT)} imports {name}"
            if allowed_worldsim is not None and top == "worldsim":
                assert name in allowed_worldsim, f"{path.relative_to(ROOT)} imports {name}"
