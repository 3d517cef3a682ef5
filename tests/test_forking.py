"""A child forked from the server (deploy.forking) finds the agents imported and the
server's objects frozen out of the garbage collector's sight (deploy.preload)."""

from __future__ import annotations

import gc
import sys
import threading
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


def exit_with(argv: list[str]) -> int:
    """The forked child: exits with the code it is given."""
    return int(argv[0])


def test_threads_waiting_for_one_child_all_get_its_exit_code(tmp_path: Path) -> None:
    """The fork server writes a child's exit code into a pipe once; two threads polling as
    the child ended used to both find it readable, and the one that read the pipe's end
    recorded 255 over the code (a Table 1 run that had written its results was reported
    failed so).  Unguarded, every round here gave 255; each thread must see 3."""
    for round_ in range(5):
        child = Forked("tests.test_forking:exit_with", ["3"], tmp_path / f"c{round_}.log")
        got: list[int | None] = []

        def wait(c: Forked = child, out: list[int | None] = got) -> None:
            out.append(c.wait(60))

        waiters = [threading.Thread(target=wait) for _ in range(3)]
        for w in waiters:
            w.start()
        for w in waiters:
            w.join()
        assert got == [3, 3, 3] and child.poll() == 3, (round_, got)
