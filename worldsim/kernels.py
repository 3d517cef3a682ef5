"""Compiled kernels of the world's sensing (numba); see :mod:`agents.exploration.kernels`
for the compile cache, which this module places the same way (``NUMBA_CACHE_DIR``,
default ``numba-cache/`` in ``sys.prefix``) before numba is imported.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np

if "NUMBA_CACHE_DIR" not in os.environ and os.access(sys.prefix, os.W_OK):
    os.environ["NUMBA_CACHE_DIR"] = str(Path(sys.prefix) / "numba-cache")

import numba  # noqa: E402  (after the cache directory is chosen)


def warm() -> None:
    """Compile (or load from the cache) every kernel for the world's argument types."""
