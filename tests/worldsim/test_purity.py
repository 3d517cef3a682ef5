"""The simulator core is pure: no network, event loop, wire codec or wall clock."""

from __future__ import annotations

import ast
from pathlib import Path

import worldsim

FORBIDDEN = {"zenoh", "asyncio", "msgpack", "time", "datetime", "random", "agents", "protocol"}
CORE = (
    "world", "generate", "formats", "files", "raycast", "geometry", "robots", "sim",
    "pacing", "conformance",
)  # fmt: skip
PACKAGE = Path(worldsim.__file__).parent


def test_core_imports_nothing_impure() -> None:
    for mod in CORE:
        path = PACKAGE / f"{mod}.py"
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            names: list[str] = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            for name in names:
                assert name.split(".")[0] not in FORBIDDEN, f"{path.name}: {name}"
