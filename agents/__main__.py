"""``python -m agents --robot NAME --team FILE …`` — the same as ``fcoord agent``."""

import sys

from deploy.cli import main

sys.exit(main(["agent", *sys.argv[1:]]))
