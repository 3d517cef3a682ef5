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
    "deploy.cmd_runtime",  # agent, deploy, status, inject, demo, bench detection
    "deploy.cmd_allocate",  # allocate, bench allocation
    "deploy.cmd_world",  # world generate/info, bench world
    "deploy.cmd_path",  # path, bench astar
    "deploy.cmd_run",  # run, scenario show, inject degrade/sensor-fault/drive-fault, bench team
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




def build_parser() -> argparse.ArgumentParser:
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
    for name in COMMAND_MODULES:
        module = importlib.import_module(name)
        module.register(sub, bench_sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        code = args.func(args)
    except CliError as exc:
        print(f"fcoord: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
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
