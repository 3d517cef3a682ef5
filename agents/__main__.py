"""``python -m agents --robot NAME --team FILE …`` — the same as ``fcoord agent``.

It builds only the ``agent`` parser, so an agent process does not import the other
commands' modules (start-up time matters when a launcher starts a dozen agents at once).
"""

import argparse
import sys

from deploy.cli import CliError
from deploy.cmd_runtime import register_agent

parser = argparse.ArgumentParser(prog="python -m agents")
register_agent(parser)
args = parser.parse_args()
try:
    sys.exit(args.func(args))
except CliError as exc:
    print(f"fcoord agent: error: {exc}", file=sys.stderr)
    sys.exit(2)
