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

import math
import struct
import zlib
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


# ---------------------------------------------------------------------------------------------
# ROS map_server maps: a PGM image plus a small YAML file.
#
#     image: world.pgm            # relative to the YAML file
#     resolution: 0.1             # metres per pixel
#     origin: [0.0, 0.0, 0.0]     # pose (x, y, yaw) of the lower-left pixel, ROS frame (y up)
#     negate: 0                   # 0: white is free; 1: black is free
#     occupied_thresh: 0.65       # p > occupied_thresh is occupied
#     free_thresh: 0.196          # p < free_thresh is free; in between is unknown
#
# with p = (maxval - v) / maxval (negate 0) or v / maxval (negate 1).  Image row 0 is the top of
# the map.  Unknown pixels are read as blocked (nobody may drive into unknown ground truth).
# fcoord adds keys that map_server ignores: ``fcoord_bog_image`` (a PGM of the same size where a
# pixel >= maxval/2 is bog), ``fcoord_start`` ([x, y] metres, worldsim's y-down frame) and
# ``fcoord_start_radius`` (metres).
# ---------------------------------------------------------------------------------------------

YamlValue = str | float | int | list[float]


@dataclass(frozen=True, slots=True)
class RosMapMeta:
    """The fields of a map_server YAML file (``extra`` holds keys it does not define)."""

    image: str
    resolution: float
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0)
    negate: int = 0
    occupied_thresh: float = 0.65
    free_thresh: float = 0.196
    mode: str = "trinary"
    extra: tuple[tuple[str, YamlValue], ...] = ()

    def get(self, key: str) -> YamlValue | None:
        """An extra key's value, or ``None`` if absent."""
        for k, v in self.extra:
            if k == key:
                return v
        return None


def _yaml_scalar(text: str) -> str | float | int:
    t = text.strip()
    if len(t) >= 2 and t[0] == t[-1] and t[0] in "'\"":
        return t[1:-1]
    try:
        return int(t)
    except ValueError:
        pass
    try:
        return float(t)
    except ValueError:
        return t


def read_simple_yaml(path: Path | str) -> dict[str, tuple[int, YamlValue]]:
    """Parse flat ``key: value`` YAML (scalars and ``[a, b, c]`` number lists).

    Returns ``{key: (line, value)}``; raises :class:`MapFormatError` naming file and line.
    """
    p = Path(path)
    try:
        lines = p.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise MapFormatError(p, 0, f"cannot read YAML: {exc}") from exc
    out: dict[str, tuple[int, YamlValue]] = {}
    for n, raw in enumerate(lines, start=1):
        text = raw.split("#", 1)[0].rstrip()
        if not text.strip() or text.strip() == "---":
            continue
        if text[0].isspace():
            raise MapFormatError(p, n, f"nested YAML is not supported: {raw!r}")
        key, sep, value = text.partition(":")
        key = key.strip()
        if not sep or not key:
            raise MapFormatError(p, n, f"expected 'key: value', got {raw!r}")
        if key in out:
            raise MapFormatError(p, n, f"duplicate key {key!r}")
        v = value.strip()
        if v.startswith("["):
            if not v.endswith("]"):
                raise MapFormatError(p, n, f"unterminated list for {key!r}")
            items = [s.strip() for s in v[1:-1].split(",") if s.strip()]
            try:
                out[key] = (n, [float(s) for s in items])
            except ValueError as exc:
                raise MapFormatError(p, n, f"{key}: list items must be numbers: {exc}") from exc
        elif not v:
            raise MapFormatError(p, n, f"{key!r} has no value")
        else:
            out[key] = (n, _yaml_scalar(v))
    return out


def read_ros_yaml(path: Path | str) -> RosMapMeta:
    """Read and validate a map_server YAML file."""
    p = Path(path)
    fields = read_simple_yaml(p)
    nlines = len(p.read_text(encoding="utf-8").splitlines())

    def number(key: str, default: float | None) -> float:
        if key not in fields:
            if default is None:
                raise MapFormatError(p, nlines, f"missing required key {key!r}")
            return default
        line, v = fields[key]
        if isinstance(v, str | list):
            raise MapFormatError(p, line, f"{key} must be a number, got {v!r}")
        return float(v)

    if "image" not in fields:
        raise MapFormatError(p, nlines, "missing required key 'image'")
    line, image = fields["image"]
    if not isinstance(image, str):
        raise MapFormatError(p, line, f"image must be a file name, got {image!r}")
    resolution = number("resolution", None)
    if not (resolution > 0 and math.isfinite(resolution)):
        line = fields["resolution"][0]
        raise MapFormatError(p, line, f"resolution must be > 0, got {resolution}")
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0)
    if "origin" in fields:
        line, o = fields["origin"]
        if not isinstance(o, list) or len(o) != 3:
            raise MapFormatError(p, line, f"origin must be [x, y, yaw], got {o!r}")
        origin = (o[0], o[1], o[2])
    negate = number("negate", 0)
    if negate not in (0, 1):
        raise MapFormatError(p, fields["negate"][0], f"negate must be 0 or 1, got {negate}")
    occ = number("occupied_thresh", 0.65)
    free = number("free_thresh", 0.196)
    if not 0.0 <= free <= occ <= 1.0:
        line = fields.get("free_thresh", fields.get("occupied_thresh", (nlines, 0)))[0]
        what = f"need 0 <= free_thresh ({free}) <= occupied_thresh ({occ}) <= 1"
        raise MapFormatError(p, line, what)
    mode = "trinary"
    if "mode" in fields:
        line, m = fields["mode"]
        if m not in ("trinary", "scale", "raw"):
            raise MapFormatError(p, line, f"mode must be trinary, scale or raw, got {m!r}")
        mode = str(m)
    known = {"image", "resolution", "origin", "negate", "occupied_thresh", "free_thresh", "mode"}
    extra = tuple((k, v) for k, (_, v) in fields.items() if k not in known)
    return RosMapMeta(
        image=image,
        resolution=resolution,
        origin=origin,
        negate=int(negate),
        occupied_thresh=occ,
        free_thresh=free,
        mode=mode,
        extra=extra,
    )


_PGM_STOP = frozenset([b" ", b"\t", b"\n", b"\r", b"\v", b"\f", b"#"])


def read_pgm(path: Path | str) -> tuple[npt.NDArray[np.uint16], int]:
    """Read a binary (P5) or ASCII (P2) PGM; return ``(image[row, col], maxval)``."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise MapFormatError(p, 0, f"cannot read PGM: {exc}") from exc
    tokens: list[tuple[int, bytes]] = []  # (line, token) of the header
    pos, line = 0, 1
    while len(tokens) < 4 and pos < len(data):
        ch = data[pos : pos + 1]
        if ch == b"#":
            while pos < len(data) and data[pos : pos + 1] != b"\n":
                pos += 1
        elif ch.isspace():
            line += ch == b"\n"
            pos += 1
        else:
            start = pos
            while pos < len(data) and data[pos : pos + 1] not in _PGM_STOP:
                pos += 1
            tokens.append((line, data[start:pos]))
    if len(tokens) < 4:
        raise MapFormatError(p, line, "truncated PGM header")
    magic = tokens[0][1]
    if magic not in (b"P5", b"P2"):
        raise MapFormatError(p, tokens[0][0], f"not a PGM (magic {magic!r}, expected P5 or P2)")
    try:
        width, height, maxval = (int(t) for _, t in tokens[1:4])
    except ValueError as exc:
        raise MapFormatError(p, tokens[1][0], f"bad PGM header number: {exc}") from exc
    if width <= 0 or height <= 0 or not 0 < maxval < 65536:
        raise MapFormatError(p, tokens[3][0], f"bad PGM size {width}x{height} / maxval {maxval}")
    if magic == b"P5":
        pos += 1  # exactly one whitespace byte after maxval
        dtype = np.dtype(">u2") if maxval > 255 else np.dtype(np.uint8)
        need = width * height * dtype.itemsize
        if len(data) - pos < need:
            raise MapFormatError(
                p, line, f"PGM pixel data has {len(data) - pos} bytes, expected {need}"
            )
        img = np.frombuffer(data, dtype=dtype, count=width * height, offset=pos)
    else:
        try:
            values = [int(t) for t in data[pos:].split()]
        except ValueError as exc:
            raise MapFormatError(p, line, f"bad ASCII PGM pixel: {exc}") from exc
        if len(values) < width * height:
            what = f"PGM has {len(values)} pixels, expected {width * height}"
            raise MapFormatError(p, line, what)
        img = np.asarray(values[: width * height], dtype=np.int64)
    img2 = img.reshape(height, width).astype(np.uint16)
    if int(img2.max(initial=0)) > maxval:
        raise MapFormatError(p, line, f"pixel value above maxval {maxval}")
    return img2, maxval


def write_pgm(path: Path | str, image: npt.NDArray[np.uint8]) -> None:
    """Write an 8-bit image ``image[row, col]`` as a binary P5 PGM (maxval 255)."""
    img = np.ascontiguousarray(image, dtype=np.uint8)
    if img.ndim != 2:
        raise ValueError(f"image must be 2-D, got shape {img.shape}")
    header = f"P5\n# written by fcoord\n{img.shape[1]} {img.shape[0]}\n255\n".encode("ascii")
    Path(path).write_bytes(header + img.tobytes())


@dataclass(frozen=True, slots=True)
class RosMap:
    """A loaded map_server map: the grid (bog from ``fcoord_bog_image`` if any) and its meta."""

    grid: GridMap
    meta: RosMapMeta


def read_ros_map(path: Path | str) -> RosMap:
    """Read a map_server YAML file and the PGM it names (plus fcoord's bog layer, if named)."""
    p = Path(path)
    meta = read_ros_yaml(p)
    fields = read_simple_yaml(p)
    img_path = p.parent / meta.image
    img, maxval = read_pgm(img_path)
    if meta.mode == "raw":
        # raw: values are occupancy percentages 0..100; -1 (255) unknown.
        prob = img.astype(np.float64) / 100.0
        prob[img > 100] = 0.5
    else:
        v = img.astype(np.float64) / maxval
        prob = v if meta.negate else 1.0 - v
    blocked = ~(prob < meta.free_thresh)  # occupied and unknown are both blocked
    bog = np.zeros_like(blocked)
    bog_name = meta.get("fcoord_bog_image")
    if bog_name is not None:
        if not isinstance(bog_name, str):
            line = fields["fcoord_bog_image"][0]
            raise MapFormatError(p, line, "fcoord_bog_image must be a file name")
        bimg, bmax = read_pgm(p.parent / bog_name)
        if bimg.shape != img.shape:
            raise MapFormatError(
                p,
                fields["fcoord_bog_image"][0],
                f"bog layer is {bimg.shape[::-1]} (w, h), map is {img.shape[::-1]}",
            )
        bog = (bimg.astype(np.int64) * 2 >= bmax) & ~blocked
    return RosMap(grid=GridMap(blocked=blocked, bog=bog), meta=meta)


def write_ros_map(
    yaml_path: Path | str,
    blocked: npt.NDArray[np.bool_],
    bog: npt.NDArray[np.bool_] | None,
    resolution: float,
    extra: dict[str, YamlValue] | None = None,
) -> list[Path]:
    """Write ``<stem>.pgm`` (+ ``<stem>.bog.pgm``) and the YAML; return the paths written.

    Occupied pixels are 0 (black), free 254 (white), negate 0, thresholds 0.65 / 0.196,
    origin ``[0, 0, 0]``.
    """
    yp = Path(yaml_path)
    stem = yp.with_suffix("")
    pgm = stem.with_name(stem.name + ".pgm")
    write_pgm(pgm, np.where(blocked, 0, 254).astype(np.uint8))
    return _write_yaml(yp, pgm, resolution, bog, extra)


def _write_yaml(
    yp: Path, pgm: Path, resolution: float, bog: npt.NDArray[np.bool_] | None,
    extra: dict[str, YamlValue] | None,
) -> list[Path]:  # fmt: skip
    """The map_server YAML beside ``pgm`` (trinary, origin 0, thresholds 0.65 / 0.196), and
    ``<stem>.bog.pgm`` named by ``fcoord_bog_image`` when there is a bog layer; the paths
    written, the YAML last."""
    stem = yp.with_suffix("")
    written = [pgm]
    lines = [
        f"image: {pgm.name}",
        f"resolution: {float(resolution)!r}",
        "origin: [0.0, 0.0, 0.0]",
        "negate: 0",
        "occupied_thresh: 0.65",
        "free_thresh: 0.196",
        "mode: trinary",
    ]
    if bog is not None:
        bog_pgm = stem.with_name(stem.name + ".bog.pgm")
        write_pgm(bog_pgm, np.where(bog, 255, 0).astype(np.uint8))
        written.append(bog_pgm)
        lines.append(f"fcoord_bog_image: {bog_pgm.name}")
    for k, v in (extra or {}).items():
        if isinstance(v, list):
            lines.append(f"{k}: [{', '.join(repr(float(x)) for x in v)}]")
        else:
            lines.append(f"{k}: {v!r}" if not isinstance(v, str) else f"{k}: {v}")
    yp.write_text("\n".join(lines) + "\n", encoding="utf-8")
    written.append(yp)
    return written


# ---------------------------------------------------------------------------------------------
# Occupancy maps (a team's map, not ground truth) as map_server PGM + YAML.
#
# The values are those of a ROS ``nav_msgs/OccupancyGrid``: -1 unknown, 0 free, 100 occupied.
# ``write_occupancy_map`` writes them the way ROS ``map_saver`` does in trinary mode:
#
#     value   pixel   p = (255 - pixel) / 255   read back (free_thresh 0.196, occupied 0.65)
#     -1      205     0.196 (just above 0.196)  unknown (neither p < 0.196 nor p > 0.65)
#      0      254     0.004                     free
#     100       0     1.0                       occupied
#
# with ``negate: 0``, ``occupied_thresh: 0.65``, ``free_thresh: 0.196``, ``mode: trinary``,
# ``origin: [0.0, 0.0, 0.0]`` (the lower-left pixel at the map frame's origin, y up: image
# row 0 is the top of the map, as in worldsim's y-down frame) and ``resolution`` in metres
# per pixel.  ``read_occupancy_map`` inverts it for any mode: trinary (p > occupied_thresh:
# 100, p < free_thresh: 0, else -1), scale (in between: rint(100 (p - free_thresh) /
# (occupied_thresh - free_thresh)), nav2's rule) and raw (the pixel is the value, > 100
# unknown).  Loaded as a *world* (:func:`read_ros_map`), unknown
# cells are blocked like occupied ones: nobody may drive into ground nobody has seen.
# ---------------------------------------------------------------------------------------------

OCCUPANCY_PIXELS = {-1: 205, 0: 254, 100: 0}
"""map_server trinary pixels of the OccupancyGrid values (``map_saver``'s choice)."""


def write_occupancy_map(
    yaml_path: Path | str,
    states: npt.NDArray[np.int8],
    resolution: float,
    bog: npt.NDArray[np.bool_] | None = None,
    extra: dict[str, YamlValue] | None = None,
) -> list[Path]:
    """Write an OccupancyGrid ``states[row, col]`` (-1/0/100) as ``<stem>.pgm`` + YAML.

    ``bog`` (optional, same shape) goes to ``<stem>.bog.pgm`` named by ``fcoord_bog_image``;
    ``extra`` keys are appended to the YAML.  Returns the paths written, the YAML last.
    Raises ``ValueError`` naming the parameter for a bad grid or resolution.
    """
    grid = np.asarray(states)
    if grid.ndim != 2 or grid.size == 0:
        raise ValueError(f"states must be a non-empty 2-D grid, got shape {grid.shape}")
    if not np.isin(grid, tuple(OCCUPANCY_PIXELS)).all():
        raise ValueError("states must hold only -1 (unknown), 0 (free) and 100 (occupied)")
    if not (resolution > 0 and math.isfinite(resolution)):
        raise ValueError(f"resolution must be > 0 metres per cell, got {resolution}")
    if bog is not None and bog.shape != grid.shape:
        raise ValueError(f"bog has shape {bog.shape}, states {grid.shape}")
    yp = Path(yaml_path)
    stem = yp.with_suffix("")
    pgm = stem.with_name(stem.name + ".pgm")
    image = np.full(grid.shape, OCCUPANCY_PIXELS[-1], dtype=np.uint8)
    image[grid == 0] = OCCUPANCY_PIXELS[0]
    image[grid == 100] = OCCUPANCY_PIXELS[100]
    write_pgm(pgm, image)
    return _write_yaml(yp, pgm, resolution, bog, extra)


def read_occupancy_map(path: Path | str) -> tuple[npt.NDArray[np.int8], RosMapMeta]:
    """Read a map_server YAML + PGM as OccupancyGrid values (-1/0/100; scale mode: 0..100
    in between); see the section's comment for the rules.  Errors name file and line."""
    p = Path(path)
    meta = read_ros_yaml(p)
    img, maxval = read_pgm(p.parent / meta.image)
    states = np.full(img.shape, -1, dtype=np.int8)
    if meta.mode == "raw":
        known = img <= 100
        states[known] = img[known].astype(np.int8)
        return states, meta
    v = img.astype(np.float64) / maxval
    prob = v if meta.negate else 1.0 - v
    occupied = prob > meta.occupied_thresh
    free = prob < meta.free_thresh
    states[occupied] = 100
    states[free] = 0
    if meta.mode == "scale":
        between = ~occupied & ~free
        span = max(meta.occupied_thresh - meta.free_thresh, 1e-12)
        scaled = np.rint(100.0 * (prob - meta.free_thresh) / span)
        states[between] = np.clip(scaled, 0, 100)[between].astype(np.int8)
    return states, meta


# ---------------------------------------------------------------------------------------------
# PNG: a minimal encoder (8-bit RGB, filter 0), enough for pictures of worlds.
# ---------------------------------------------------------------------------------------------


def write_png(path: Path | str, rgb: npt.NDArray[np.uint8]) -> None:
    """Write ``rgb[row, col, 3]`` (uint8) as a PNG file."""
    img = np.ascontiguousarray(rgb, dtype=np.uint8)
    if img.ndim != 3 or img.shape[2] != 3:
        raise ValueError(f"rgb must have shape (H, W, 3), got {img.shape}")
    h, w, _ = img.shape
    raw = np.zeros((h, w * 3 + 1), dtype=np.uint8)  # column 0: filter type 0 (None)
    raw[:, 1:] = img.reshape(h, w * 3)

    def chunk(kind: bytes, payload: bytes) -> bytes:
        crc = zlib.crc32(kind + payload) & 0xFFFFFFFF
        return struct.pack(">I", len(payload)) + kind + payload + struct.pack(">I", crc)

    ihdr = struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)
    data = (
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", ihdr)
        + chunk(b"IDAT", zlib.compress(raw.tobytes(), 6))
        + chunk(b"IEND", b"")
    )
    Path(path).write_bytes(data)


def read_png_size(path: Path | str) -> tuple[int, int]:
    """``(width, height)`` from a PNG's IHDR chunk (for checks and tests)."""
    p = Path(path)
    head = p.read_bytes()[:24]
    if head[:8] != b"\x89PNG\r\n\x1a\n" or head[12:16] != b"IHDR":
        raise MapFormatError(p, 0, "not a PNG file")
    w, h = struct.unpack(">II", head[16:24])
    return int(w), int(h)
