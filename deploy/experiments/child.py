"""What :class:`~deploy.experiments.execute.ForkRunner`'s fork server imports once, and the
function each forked run executes.

Importing this module imports what ``fcoord run`` needs (the command line, the driver, the
world server, every brain and process shell) and loads the compiled kernels from their
cache, so a forked run starts with all of it done.  Nothing here opens a Zenoh session,
starts an event loop or a thread: the fork server forks this state for every run.
"""

from __future__ import annotations

import importlib
import os
import sys

import agents.brains.explorer
import agents.brains.manager
import agents.brains.planner
import agents.brains.worker
import agents.exploration.kernels
import agents.tiers.base_station
import agents.tiers.grandmother
import agents.tiers.worker
import deploy.agent
import deploy.cli
import deploy.cmd_run
import deploy.driver
import deploy.history
import deploy.launcher
import deploy.viz.session
import worldsim.kernels
import worldsim.server

agents.exploration.kernels.warm()
worldsim.kernels.warm()

__all__ = ["run_child"]

_LOADED = (agents.brains.explorer, agents.brains.manager, agents.brains.planner,
           agents.brains.worker, agents.tiers.base_station, agents.tiers.grandmother,
           agents.tiers.worker, deploy.agent, deploy.cli, deploy.cmd_run, deploy.driver,
           deploy.history, deploy.launcher, deploy.viz.session, worldsim.server)  # fmt: skip


def run_child(entry: str, argv: list[str], log_path: str) -> None:
    """A forked run: its own session and process group (so the runner can kill it and every
    robot it started together), stdin from /dev/null, stdout and stderr into ``log_path``,
    then ``entry`` (``module:function``) called with ``argv``; its return is the exit code."""
    os.setsid()
    fd = os.open(log_path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    os.dup2(fd, 1)
    os.dup2(fd, 2)
    os.close(fd)
    null = os.open(os.devnull, os.O_RDONLY)
    os.dup2(null, 0)
    os.close(null)
    module, _, name = entry.partition(":")
    func = getattr(importlib.import_module(module), name)
    try:
        code = func(argv)
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
    sys.exit(int(code or 0))
