"""The exploration core is pure: no network, event loop, wire codec, clock, or ground truth."""

from __future__ import annotations

import ast
from pathlib import Path

import agents.exploration

FORBIDDEN = {"zenoh", "asyncio", "msgpack", "time", "datetime", "random", "networkx"}
ALLOWED_WORLDSIM = {"worldsim.formats"}  # the file readers; never the simulator's truth
PACKAGE = Path(agents.exploration.__file__).parent


def test_no_forbidden_imports() -> None:
    files = sorted(PACKAGE.glob("*.py"))
    assert len(files) >= 7
    for path in files:
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            names: list[str] = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            for name in names:
                assert name.split(".")[0] not in FORBIDDEN, f"{path.name}: {name}"
                if name.split(".")[0] == "worldsim":
                    assert name in ALLOWED_WORLDSIM, f"{path.name}: {name}"
