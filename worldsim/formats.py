"""Grid-map file formats: MovingAI ``.map`` / ``.scen`` (more formats live beside these).

MovingAI maps (https://movingai.com/benchmarks/formats.html)::

    type octile
    height H
    width W
    map
    <H lines of W characters>

Terrain characters: ``.`` and ``G`` are passable, ``S`` is swamp (passable, here: bog),
``@``, ``O``, ``T`` and ``W`` are blocked.  Scenario files start with ``version 1`` and
then hold one query per line: bucket, map name, width, height, start x, start y, goal x,
goal y, optimal length (octile costs, diagonal = sqrt 2).  ``x`` is the column and ``y``
the row, both from the top-left corner.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

FREE_CHARS = frozenset(".G")
BOG_CHARS = frozenset("S")
BLOCKED_CHARS = frozenset("@OTW")


class MapFormatError(ValueError):
    """A map or scenario file is malformed; the message names the file and line."""

    def __init__(self, path: Path | str, line: int, what: str) -> None:
        super().__init__(f"{path}:{line}: {what}")
        self.path = str(path)
        self.line = line


@dataclass(frozen=True, slots=True)
class GridMap:
    """A loaded grid: ``blocked[row, col]`` and ``bog[row, col]`` boolean arrays."""

    blocked: npt.NDArray[np.bool_]
    bog: npt.NDArray[np.bool_]

    @property
    def height(self) -> int:
        return int(self.blocked.shape[0])

    @property
    def width(self) -> int:
        return int(self.blocked.shape[1])


@dataclass(frozen=True, slots=True)
class Scenario:
    """One MovingAI scenario query (``line`` is its 1-based line number in the file)."""

    line: int
    bucket: int
    start: tuple[int, int]  # (row, col)
    goal: tuple[int, int]  # (row, col)
    optimal: float


def read_movingai_map(path: Path | str) -> GridMap:
    """Read a MovingAI ``.map`` file; raise :class:`MapFormatError` naming file and line."""
    p = Path(path)
    try:
        lines = p.read_text(encoding="ascii").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise MapFormatError(p, 0, f"cannot read map: {exc}") from exc
    header: dict[str, str] = {}
    i = 0
    while i < len(lines):
        text = lines[i].strip()
        i += 1
        if text == "map":
            break
        parts = text.split()
        if len(parts) != 2 or parts[0] not in ("type", "height", "width"):
            raise MapFormatError(p, i, f"expected 'type', 'height', 'width' or 'map', got {text!r}")
        header[parts[0]] = parts[1]
    else:
        raise MapFormatError(p, i, "no 'map' line")
    for key in ("height", "width"):
        if key not in header:
            raise MapFormatError(p, i, f"header has no '{key}'")
    try:
        height, width = int(header["height"]), int(header["width"])
    except ValueError as exc:
        raise MapFormatError(p, i, f"height/width not integers: {exc}") from exc
    if height <= 0 or width <= 0:
        raise MapFormatError(p, i, f"height and width must be positive, got {height}x{width}")
    rows = lines[i : i + height]
    if len(rows) < height:
        raise MapFormatError(p, i + len(rows), f"expected {height} map rows, found {len(rows)}")
    blocked = np.zeros((height, width), dtype=np.bool_)
    bog = np.zeros((height, width), dtype=np.bool_)
    for r, row in enumerate(rows):
        lineno = i + r + 1
        row = row.rstrip("\r\n")
        if len(row) != width:
            raise MapFormatError(p, lineno, f"row has {len(row)} characters, expected {width}")
        for c, ch in enumerate(row):
            if ch in BLOCKED_CHARS:
                blocked[r, c] = True
            elif ch in BOG_CHARS:
                bog[r, c] = True
            elif ch not in FREE_CHARS:
                raise MapFormatError(p, lineno, f"unknown terrain character {ch!r} at column {c}")
    return GridMap(blocked=blocked, bog=bog)


def read_movingai_scen(path: Path | str) -> list[Scenario]:
    """Read a MovingAI ``.scen`` file (version 1) into scenarios with (row, col) cells."""
    p = Path(path)
    try:
        lines = p.read_text(encoding="ascii").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise MapFormatError(p, 0, f"cannot read scenario file: {exc}") from exc
    out: list[Scenario] = []
    for n, text in enumerate(lines, start=1):
        if not text.strip():
            continue
        if n == 1 and text.strip().startswith("version"):
            continue
        parts = text.split("\t") if "\t" in text else text.split()
        if len(parts) != 9:
            raise MapFormatError(p, n, f"expected 9 fields, got {len(parts)}")
        try:
            bucket = int(parts[0])
            sx, sy, gx, gy = (int(v) for v in parts[4:8])
            optimal = float(parts[8])
        except ValueError as exc:
            raise MapFormatError(p, n, f"bad number: {exc}") from exc
        out.append(Scenario(line=n, bucket=bucket, start=(sy, sx), goal=(gy, gx), optimal=optimal))
    return out
