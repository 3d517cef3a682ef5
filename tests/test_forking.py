"""A child forked from the server (deploy.forking) finds the agents imported and the
server's objects frozen out of the garbage collector's sight (deploy.preload)."""

from __future__ import annotations

import gc
import sys
from pathlib import Path

from deploy.forking import Forked


def report(argv: list[str]) -> int:
    """The forked child: what it found, one line."""
    loaded = all(m in sys.modules for m in ("deploy.cli", "agents.brains.explorer",
                                             "worldsim.server", "numba"))  # fmt: skip
    print(f"frozen={gc.get_freeze_count()} loaded={loaded}")
    return 0


def test_a_forked_child_finds_the_agents_imported_and_frozen(tmp_path: Path) -> None:
    log = tmp_path / "child.log"
    child = Forked("tests.test_forking:report", [], log)
    assert child.wait(60) == 0, log.read_text()
    fields = dict(f.split("=") for f in log.read_text().split())
    assert fields["loaded"] == "True"
    # every module object the server imported: far more than a bare interpreter's
    assert int(fields["frozen"]) > 50_000, fields
