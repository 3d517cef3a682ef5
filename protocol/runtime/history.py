"""A run's recorded history (STYLE habit 13, Jepsen): every agent appends what it
acknowledged, accepted or fenced as JSON lines to ``RUN/history/<agent>.jsonl``, flushed
line by line so that a SIGKILL loses at most the line being written.  One checker
(:mod:`deploy.history`) reads them afterwards and decides "nothing acknowledged lost, no
two managers accepted in one epoch"; agents never judge themselves on the fly.
"""

from __future__ import annotations

import base64
import json
import time
import zlib
from pathlib import Path
from typing import IO, Any

import numpy as np
import numpy.typing as npt


def pack_cells(raw: bytes) -> str:
    """Flat cells as ``<i4`` bytes, deflated and base64'd for a history line: a patch's
    cells as JSON ints made each worker's history ~6 MB per run and its ``json.dumps`` and
    write a tenth of an explorer's release (zlib level 1: ~0.1 ms for 10 000 cells)."""
    return base64.b64encode(zlib.compress(raw, 1)).decode("ascii")


def unpack_cells(text: str) -> bytes:
    """The ``<i4`` bytes :func:`pack_cells` packed."""
    return zlib.decompress(base64.b64decode(text))


def distinct_cells(cells: npt.NDArray[np.integer[Any]], size: int) -> npt.NDArray[np.int64]:
    """The distinct values of ``cells``, sorted, as ``np.unique`` gives them, for flat cells
    of a grid of ``size`` cells: one boolean mask instead of a hash or a sort (a run's
    acknowledged cells are millions of entries with repeats; ``np.unique`` on them was
    0.6 s of each Table 1 run's 8).  Values outside ``[0, size)`` (none, unless a message
    lied) are kept too."""
    flat = np.asarray(cells).reshape(-1).astype(np.int64, copy=False)
    inside = (flat >= 0) & (flat < size)
    mask = np.zeros(max(size, 0), dtype=np.bool_)
    mask[flat[inside]] = True
    out = np.flatnonzero(mask).astype(np.int64)
    if not inside.all():
        outside = np.unique(flat[~inside])
        out = np.concatenate([outside[outside < 0], out, outside[outside >= size]])
    return out


class History:
    """Append-only JSON lines; a ``History(None)`` records nothing."""

    def __init__(self, path: Path | None) -> None:
        self.path = path
        self._file: IO[str] | None = None

    def record(self, kind: str, **fields: Any) -> None:
        if self.path is None:
            return
        if self._file is None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._file = self.path.open("a", encoding="utf-8")
        line = json.dumps({"kind": kind, "wall": round(time.time(), 6), **fields})
        self._file.write(line + "\n")
        self._file.flush()

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None
