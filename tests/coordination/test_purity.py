"""The coordination core is pure: no network, no event loop, no wire codec, no clock."""

from __future__ import annotations

import ast
from pathlib import Path

import agents.coordination

FORBIDDEN_MODULES = {"zenoh", "asyncio", "msgpack", "time", "datetime", "random"}
PACKAGE = Path(agents.coordination.__file__).parent


def test_no_forbidden_imports() -> None:
    files = sorted(PACKAGE.glob("*.py"))
    assert files
    for path in files:
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            names: list[str] = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            for name in names:
                assert name.split(".")[0] not in FORBIDDEN_MODULES, f"{path.name}: {name}"
