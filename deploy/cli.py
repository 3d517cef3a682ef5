"""The ``fcoord`` command line.

Argument parsing lives here and only here; every sub-command module exposes
``register(subparsers, bench_subparsers)`` and does its work in plain functions
that take validated values (``main(config)`` separate from parsing).
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import sys
from collections.abc import Sequence

import zenoh

from deploy.argtypes import CliError

__all__ = ["CliError", "build_parser", "main"]

# Each module owns a group of sub-commands.  Order is the order of ``--help``.
COMMAND_MODULES: tuple[str, ...] = (
    "deploy.cmd_runtime",  # agent, deploy, status, inject, bench detection
    "deploy.cmd_allocate",  # allocate, bench allocation
    "deploy.cmd_world",  # world generate/info, bench world, bench kernels
    "deploy.cmd_path",  # path, bench astar
    "deploy.cmd_run",  # run, demo, scenario show, bench team
    "deploy.cmd_experiment",  # experiment table1, experiment baselines
    "deploy.cmd_failover",  # bench failover
    "deploy.cmd_chaos",  # chaos
    "deploy.cmd_watch",  # watch
    "deploy.cmd_fuzz",  # bench fuzz
    "deploy.cmd_flood",  # bench flood
    "deploy.cmd_soak",  # bench soak, bench reliability
    "deploy.cmd_keys",  # keys
    "deploy.cmd_replay",  # replay (deploy.viz)
)

# Which module registers each command (and each bench), so that ``fcoord run …`` imports
# the one module it needs: importing all of them (matplotlib, the fuzzers, the viz
# stack…) took 2–3 s of every invocation, a quarter of each Table 1 run.  ``fcoord``,
# ``fcoord --help`` and anything not listed here build the whole parser; a test checks the
# tables against what the modules register.
COMMANDS: dict[str, str] = {
    "agent": "deploy.cmd_runtime", "deploy": "deploy.cmd_runtime",
    "status": "deploy.cmd_runtime", "inject": "deploy.cmd_runtime",
    "allocate": "deploy.cmd_allocate", "world": "deploy.cmd_world", "path": "deploy.cmd_path",
    "run": "deploy.cmd_run", "demo": "deploy.cmd_run", "scenario": "deploy.cmd_run",
    "experiment": "deploy.cmd_experiment", "chaos": "deploy.cmd_chaos",
    "watch": "deploy.cmd_watch", "keys": "deploy.cmd_keys", "replay": "deploy.cmd_replay",
}  # fmt: skip
BENCHES: dict[str, str] = {
    "detection": "deploy.cmd_runtime", "allocation": "deploy.cmd_allocate",
    "world": "deploy.cmd_world", "kernels": "deploy.cmd_world", "astar": "deploy.cmd_path",
    "team": "deploy.cmd_run", "failover": "deploy.cmd_failover", "fuzz": "deploy.cmd_fuzz",
    "flood": "deploy.cmd_flood", "soak": "deploy.cmd_soak", "reliability": "deploy.cmd_soak",
}  # fmt: skip


def _modules_for(argv: Sequence[str] | None) -> tuple[str, ...]:
    """The command modules a command line needs: the one owning its command (or bench), or
    all of them when it names none we know (help, a typo: argparse then says what exists)."""
    words = list(sys.argv[1:] if argv is None else argv)
    if not words or words[0].startswith("-"):
        return COMMAND_MODULES
    if words[0] == "bench":
        owner = BENCHES.get(words[1]) if len(words) > 1 else None
    else:
        owner = COMMANDS.get(words[0])
    return (owner,) if owner else COMMAND_MODULES


def build_parser(modules: Sequence[str] = COMMAND_MODULES) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="fcoord",
        description=(
            "Feedback coordination of limited-capability mobile robots: a team of robot "
            "agents over Zenoh, a world simulator, and the paper's experiments."
        ),
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    bench = sub.add_parser("bench", help="benchmarks; each prints one JSON object")
    bench_sub = bench.add_subparsers(dest="bench", metavar="BENCH", required=True)
    for name in modules:
        module = importlib.import_module(name)
        module.register(sub, bench_sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser(_modules_for(argv))
    args = parser.parse_args(argv)
    try:
        code = args.func(args)
    except CliError as exc:
        print(f"fcoord: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # the agents were stopped on the way out (launcher.stop)
        print("fcoord: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # e.g. `fcoord status | head`: the reader left; so do we
        with contextlib.suppress(OSError):
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
    except zenoh.ZError as exc:  # a dead router or run: one line, not a traceback
        why = str(exc).split(" at /", 1)[0].strip()  # (Zenoh appends its source path)
        print(f"fcoord: error: cannot reach the team's Zenoh router ({why}); is the run "
              "still up?", file=sys.stderr)  # fmt: skip
        return 2
    return int(code or 0)


if __name__ == "__main__":
    # Run through the imported module so that CliError is the class the commands raise.
    from deploy.cli import main as _main

    sys.exit(_main())
