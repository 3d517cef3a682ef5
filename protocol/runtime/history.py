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
    """Flat cells as ``<i4`` bytes, for a history line (field ``cells_dz``): their first
    differences (the first cell as it is), deflated and base64'd.  A patch's cells are
    sorted, so the differences are small and repeat: deflating them took a quarter of the
    time deflating the cells did, and the line is a sixth of the size (a Table 1 run's 682
    acks: 184 → 45 ms, 4.6 → 0.8 MB; as JSON ints the cells made each worker's history
    ~6 MB per run).  Any ``int32`` sequence packs: differences wrap, the sums unwrap."""
    cells = np.frombuffer(raw, dtype="<i4")
    diff = cells.copy()
    diff[1:] -= cells[:-1]
    return base64.b64encode(zlib.compress(diff.tobytes(), 1)).decode("ascii")


def unpack_cells(text: str, *, differences: bool = True) -> bytes:
    """The ``<i4`` bytes :func:`pack_cells` packed; ``differences=False`` reads the older
    ``cells_z`` field (the cells themselves deflated)."""
    raw = zlib.decompress(base64.b64decode(text))
    if not differences:
        return raw
    return np.cumsum(np.frombuffer(raw, dtype="<i4"), dtype="<i4").tobytes()


def distinct_cells(cells: npt.NDArray[np.integer[Any]], size: int) -> npt.NDArray[np.int64]:
    """The distinct values of ``cells``, sorted, as ``np.unique`` gives them, for flat cells
    of a grid of ``size`` cells: one boolean mask instead of a hash or a sort (a run's
    acknowledged cells are millions of entries with repeats; ``np.unique`` on them was
    0.6 s of each Table 1 run's 8).  Values outside ``[0, size)`` (none, unless a message
    lied) are kept too."""
    flat = np.asarray(cells).reshape(-1).astype(np.int64, copy=False)
    mask = np.zeros(max(size, 0), dtype=np.bool_)
    # Every value is on the grid (always, unless a message lied) when two reductions say
    # so; only otherwise are the values inside picked out by comparisons and a copy.
    on_grid = flat.size == 0 or (flat.min() >= 0 and flat.max() < size)
    inside = None if on_grid else (flat >= 0) & (flat < size)
    mask[flat if inside is None else flat[inside]] = True
    out = np.flatnonzero(mask).astype(np.int64)
    if inside is not None:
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
