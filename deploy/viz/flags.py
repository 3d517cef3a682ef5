"""The flags that ``run``, ``deploy`` and ``demo`` share for seeing a run (parsing only:
nothing here imports foxglove-sdk)."""

from __future__ import annotations

import argparse

FOXGLOVE_PORT = 8765  # Foxglove's usual WebSocket port


def port(text: str) -> int:
    """An argparse type: a TCP port, 0 (any free one) to 65535."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"not a port number: {text!r} (put --foxglove after the positional arguments, "
            "or give it a port)"
        ) from None
    if not 0 <= value <= 65535:
        raise argparse.ArgumentTypeError(f"a port is 0..65535, got {value}")
    return value


def add_viz_flags(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--foxglove",
        nargs="?",
        type=port,
        const=FOXGLOVE_PORT,
        default=None,
        metavar="PORT",
        help=f"serve the run live to Foxglove over WebSocket on 127.0.0.1:PORT (default "
        f"{FOXGLOVE_PORT}; 0: any free port, printed at the start); in Foxglove: Open "
        "connection → Foxglove WebSocket → ws://127.0.0.1:PORT",
    )
    p.add_argument(
        "--no-record",
        action="store_true",
        help="do not record the run to RUN/run.mcap (by default every run is recorded: the "
        "map, poses, trails, scans, health and events on Foxglove's schemas, sim time as log "
        "time; open it in Foxglove or render it with `fcoord replay`)",
    )
