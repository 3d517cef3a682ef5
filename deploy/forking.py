"""Processes forked from one server that has imported what they run (:mod:`deploy.preload`),
instead of each starting Python afresh.

Starting a robot or an experiment's run as ``python -m …`` spent 1–1.5 s of CPU importing
numpy, scipy, numba's kernels, zenoh, pydantic's models and the agents — a dozen robots
starting at once took 8–11 s of set-up on two cores, and a Table 1 run a quarter of its
time.  ``multiprocessing``'s forkserver imports :mod:`deploy.preload` once, in a process of
its own started before any Zenoh session or thread of ours exists, and forks it for every
child.  A child is still an ordinary process: its own pid (signals, ``fcoord inject``,
``agents.json``), its log, its exit code; with ``new_session`` its own process group.

Its parent is the fork server, not the caller: a child told to stop when its parent goes
(``--exit-with-parent``) watches the server, which exits as soon as the process that
started it is gone.
"""

from __future__ import annotations

import contextlib
import importlib
import multiprocessing
import multiprocessing.connection
import multiprocessing.context
import multiprocessing.forkserver
import multiprocessing.process
import os
import sys
import threading
from pathlib import Path

PRELOAD = "deploy.preload"

_lock = threading.Lock()
_context: multiprocessing.context.ForkServerContext | None = None


def context() -> multiprocessing.context.ForkServerContext:
    """The fork server's context (the server itself starts with the first child)."""
    global _context
    with _lock:
        if _context is None:
            ctx = multiprocessing.get_context("forkserver")
            ctx.set_forkserver_preload([PRELOAD])
            _context = ctx
        return _context


def start_server() -> None:
    """Start the fork server now (it imports :mod:`deploy.preload` in the background)
    rather than with the first child."""
    context()
    multiprocessing.forkserver.ensure_running()


def run_forked(entry: str, argv: list[str], log_path: str, cwd: str, new_session: bool) -> None:
    """A forked child: in ``cwd``, stdin from /dev/null, stdout and stderr into
    ``log_path`` (written through, as ``PYTHONUNBUFFERED`` would), optionally its own
    session and process group, then ``entry`` (``module:function``) called with ``argv``;
    its return is the exit code.  ``--exit-with-parent`` in ``argv`` is pointed at the
    fork server, the parent it actually has."""
    _drop_server_alive_fd()
    if new_session:
        os.setsid()
    os.chdir(cwd)
    fd = os.open(log_path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
    os.dup2(fd, 1)
    os.dup2(fd, 2)
    os.close(fd)
    null = os.open(os.devnull, os.O_RDONLY)
    os.dup2(null, 0)
    os.close(null)
    for stream in (sys.stdout, sys.stderr):
        stream.reconfigure(write_through=True)  # type: ignore[union-attr]
    if "--exit-with-parent" in argv:
        i = argv.index("--exit-with-parent") + 1
        argv = [*argv[:i], str(os.getppid()), *argv[i + 1 :]]
    module, _, name = entry.partition(":")
    func = getattr(importlib.import_module(module), name)
    try:
        code = func(argv)
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
    sys.exit(int(code or 0))


def _drop_server_alive_fd() -> None:
    """Close this child's copy of the write end of the fork server's "alive" pipe.

    multiprocessing hands every forked child that fd (so that the child could start
    processes of its own from the same server), and the server only exits at EOF on the
    pipe — so while any child lived, a server whose caller had died lived on, and a child
    waiting for its parent (the server) to go waited for ever: measured, a SIGKILLed
    launcher left its robots running.  Nothing here forks from a forked child."""
    server = getattr(multiprocessing.forkserver, "_forkserver", None)
    fd = getattr(server, "_forkserver_alive_fd", None)
    if isinstance(fd, int):
        with contextlib.suppress(OSError):
            os.close(fd)
        server._forkserver_alive_fd = None  # type: ignore[union-attr]


class Forked:
    """A forked child with the face of :class:`subprocess.Popen` that callers use: ``pid``,
    ``poll()``, ``wait(timeout)``, ``kill()``; any of them from any thread.

    The fork server tells the caller a child's exit code by writing it once into a pipe,
    and ``multiprocessing`` reads it whenever anyone polls the child.  Two threads polling
    at the moment the child ends both find the pipe readable; one reads the code, the other
    reads the end of the pipe and records 255 over it.  That happens without our asking:
    every ``Process.start()`` polls each child in ``multiprocessing``'s own list, from the
    thread that starts it, so a Table 1 run that ended while the other job started its next
    run was reported failed with code 255 (1 run in 240, c14-d05-s3, having written its
    results).  So a child here leaves that list once started, its polls take a lock, and a
    wait blocks on the child's sentinel outside the lock, then polls."""

    def __init__(self, entry: str, argv: list[str], log_path: Path, *,
                 new_session: bool = False) -> None:  # fmt: skip
        self.args = (entry, list(argv))
        log_path.open("wb").close()  # a fresh log, as Popen's callers open theirs
        self._proc = context().Process(
            target=run_forked, args=(entry, list(argv), str(log_path), os.getcwd(), new_session),
            daemon=False)  # fmt: skip
        self._lock = threading.Lock()
        self._proc.start()
        multiprocessing.process._children.discard(self._proc)  # type: ignore[attr-defined]
        assert self._proc.pid is not None
        self.pid: int = self._proc.pid

    def poll(self) -> int | None:
        with self._lock:
            return self._proc.exitcode  # (a poll that does not block)

    def wait(self, timeout: float | None = None) -> int | None:
        if self.poll() is None:
            multiprocessing.connection.wait([self._proc.sentinel], timeout)
        return self.poll()

    def kill(self) -> None:
        self._proc.kill()
