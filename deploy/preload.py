"""What the fork server (:mod:`deploy.forking`) imports once before it forks runs and
robots: the command line, the driver, the world server, every brain and process shell,
and the compiled kernels loaded from their cache.

Nothing here opens a Zenoh session, starts an event loop or a thread of ours: a Zenoh
session does not survive ``fork``, so the server holds only imported modules.
"""

from __future__ import annotations

import concurrent.futures.thread  # (the event loop's default executor, on first use)
import gc

import nacl.signing  # (the signing keys; ~10 ms per run else)

import agents.brains.explorer
import agents.brains.manager
import agents.brains.planner
import agents.brains.worker
import agents.exploration.kernels
import deploy.agent
import deploy.cli
import deploy.cmd_run
import deploy.driver
import deploy.forking
import deploy.history
import deploy.launcher
import deploy.router
import deploy.viz.session
import worldsim.kernels

deploy.agent.load_shells()  # the tiers and the world server (only deploy.agent names them)
agents.exploration.kernels.warm()
worldsim.kernels.warm()
# What the server imported lives as long as its children: moved out of the collector's
# sight, a child's full collections no longer walk ~150 000 module objects (measured on a
# forked Table 1 run: 0.14–0.21 s of collection → 0.05 s), and its pages stay shared.
gc.freeze()

LOADED = (concurrent.futures.thread, nacl.signing,
          agents.brains.explorer, agents.brains.manager, agents.brains.planner,
          agents.brains.worker, deploy.agent, deploy.cli, deploy.cmd_run, deploy.driver,
          deploy.forking, deploy.history, deploy.launcher, deploy.router,
          deploy.viz.session)  # fmt: skip
"""The modules a forked child finds imported."""
