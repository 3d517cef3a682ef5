"""Grids on the wire: the manager's map snapshot (:class:`protocol.messages.MapSnapshot`).

A grid travels as zlib-compressed int8 row-major bytes of ROS OccupancyGrid values
(−1 unknown, 0 free, 100 occupied); a boolean layer (the bog prior) as ``numpy.packbits``
of the row-major mask.  Decoding checks the sizes and raises :class:`ValueError` naming
what is wrong, so a bad snapshot is rejected like any other malformed message.
"""

from __future__ import annotations

import zlib

import numpy as np
import numpy.typing as npt

from protocol.messages import MapSnapshot

_LEVEL = 1  # fast: a 384² map of a few states compresses to a few kB even at level 1
_VALUES = np.array([-1, 0, 100], dtype=np.int8)


def encode_grid(grid: npt.ArrayLike) -> bytes:
    """The compressed bytes of an int8 grid of OccupancyGrid values."""
    a = np.ascontiguousarray(grid, dtype=np.int8)
    return zlib.compress(a.tobytes(), _LEVEL)


def decode_grid(snap: MapSnapshot) -> npt.NDArray[np.int8]:
    """The ``rows × cols`` int8 grid of a snapshot."""
    try:  # bounded: a snapshot cannot inflate past its own stated size (+1 to notice)
        raw = zlib.decompressobj().decompress(snap.cells, snap.rows * snap.cols + 1)
    except zlib.error as exc:
        raise ValueError(f"map snapshot from {snap.sender}: not zlib data: {exc}") from None
    if len(raw) != snap.rows * snap.cols:
        raise ValueError(
            f"map snapshot from {snap.sender}: {len(raw)} cells, expected "
            f"{snap.rows} × {snap.cols} = {snap.rows * snap.cols}"
        )
    grid = np.frombuffer(raw, dtype=np.int8).reshape(snap.rows, snap.cols)
    if not np.isin(grid, _VALUES).all():
        raise ValueError(f"map snapshot from {snap.sender}: values other than -1, 0, 100")
    return grid


def decode_bog(snap: MapSnapshot) -> npt.NDArray[np.bool_]:
    """The snapshot's bog layer as a ``rows × cols`` mask (all False when it has none)."""
    n = snap.rows * snap.cols
    if not snap.bog:
        return np.zeros((snap.rows, snap.cols), dtype=np.bool_)
    if len(snap.bog) != (n + 7) // 8:
        raise ValueError(
            f"map snapshot from {snap.sender}: bog layer of {len(snap.bog)} bytes, "
            f"expected {(n + 7) // 8}"
        )
    bits = np.unpackbits(np.frombuffer(snap.bog, dtype=np.uint8), count=n)
    return bits.astype(np.bool_).reshape(snap.rows, snap.cols)
