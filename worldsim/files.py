"""Loading and saving whole worlds.

* ``load_world(path)``: a MovingAI ``.map`` (cell size from ``cell_size``, default 0.1 m; start
  from :func:`worldsim.world.make_world`'s default) or a ROS map_server ``.yaml`` (cell size
  from ``resolution``; bog and start from fcoord's extra keys if present, see
  :mod:`worldsim.formats`).  The ROS ``origin`` is validated but not used: worldsim positions
  are always measured from the grid's top-left corner.
* ``save_world(world, dir_or_stem)``: writes ``<stem>.pgm``, ``<stem>.bog.pgm`` (bog layer,
  255 = bog), ``<stem>.yaml`` (map_server YAML plus ``fcoord_bog_image``, ``fcoord_start``,
  ``fcoord_start_radius``) and ``<stem>.png`` (picture: obstacles black, bog brown, free white,
  free but unreachable pockets grey, start area light blue).  A directory gets stem ``world``.
  Loading the YAML gives back the same grids, cell size and start.
* ``save_team_map(states, dir_or_stem, …)``: a team's OccupancyGrid (-1 unknown, 0 free,
  100 occupied; e.g. the manager's final ``global_map.npy``) as a map_server trinary pair
  ``<stem>.pgm`` + ``<stem>.yaml`` (semantics in :mod:`worldsim.formats`), with the run's
  bog layer and start so that ``load_world`` makes a world of it (unknown and occupied cells
  blocked: the explored part of the world becomes the world).  ``load_team_map`` reads the
  values back.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from worldsim.formats import (
    MapFormatError,
    RosMapMeta,
    read_movingai_map,
    read_occupancy_map,
    read_ros_map,
    write_occupancy_map,
    write_png,
    write_ros_map,
)
from worldsim.world import World, make_world, start_area_mask

COLOUR_FREE = (255, 255, 255)
COLOUR_OBSTACLE = (0, 0, 0)
COLOUR_BOG = (139, 90, 43)
COLOUR_POCKET = (190, 190, 190)
COLOUR_START = (170, 210, 255)


@dataclass(frozen=True, slots=True)
class SavedWorld:
    """Paths written by :func:`save_world`."""

    yaml: Path
    pgm: Path
    bog_pgm: Path
    png: Path | None  # None: written without the picture


def load_world(path: Path | str, *, cell_size: float = 0.1) -> World:
    """Load a ``.map`` (MovingAI) or ``.yaml`` (ROS map_server) world.

    ``cell_size`` (metres) applies to ``.map`` files only.  Raises :class:`MapFormatError`
    naming the file and line for malformed input, ``ValueError`` for an unknown suffix.
    """
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix == ".map":
        grid = read_movingai_map(p)
        return make_world(grid.blocked, grid.bog, cell_size)
    if suffix in (".yaml", ".yml"):
        ros = read_ros_map(p)
        start_v = ros.meta.get("fcoord_start")
        radius_v = ros.meta.get("fcoord_start_radius")
        start: tuple[float, float] | None = None
        if start_v is not None:
            if not isinstance(start_v, list) or len(start_v) != 2:
                raise MapFormatError(p, _line_of(p, "fcoord_start"), "fcoord_start must be [x, y]")
            start = (start_v[0], start_v[1])
        radius = 1.0
        if radius_v is not None:
            if not isinstance(radius_v, int | float) or radius_v < 0:
                line = _line_of(p, "fcoord_start_radius")
                raise MapFormatError(p, line, "fcoord_start_radius must be metres >= 0")
            radius = float(radius_v)
        if not (~ros.grid.blocked).any():
            raise MapFormatError(p, 0, "map has no free cell")
        return make_world(
            ros.grid.blocked, ros.grid.bog, ros.meta.resolution, start=start, start_radius_m=radius
        )
    raise ValueError(f"unknown world file type {p.suffix!r} for {p} (expected .map or .yaml)")


def _line_of(path: Path, key: str) -> int:
    for n, text in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
        if text.split(":", 1)[0].strip() == key:
            return n
    return 0


def world_rgb(world: World, scale: int = 1) -> npt.NDArray[np.uint8]:
    """An RGB picture of ``world``, ``scale`` pixels per cell (see module docstring)."""
    if scale < 1:
        raise ValueError(f"scale must be >= 1 pixel per cell, got {scale}")
    rgb = np.empty((world.rows, world.cols, 3), dtype=np.uint8)
    rgb[:] = COLOUR_FREE
    free = ~world.occupied
    rgb[free & ~world.explorable] = COLOUR_POCKET
    shape = world.occupied.shape
    start = start_area_mask(shape, world.cell_size, world.start, world.start_radius_m)
    rgb[start & free] = COLOUR_START
    rgb[world.bog] = COLOUR_BOG
    rgb[world.occupied] = COLOUR_OBSTACLE
    if scale > 1:
        rgb = np.repeat(np.repeat(rgb, scale, axis=0), scale, axis=1)
    return rgb


def save_world(
    world: World, dir_or_stem: Path | str, *, png_scale: int = 2, png: bool = True
) -> SavedWorld:
    """Write ``world`` as PGM + bog PGM + YAML + PNG (see module docstring); ``png=False``
    leaves out the picture (``SavedWorld.png`` is then ``None``)."""
    p = Path(dir_or_stem)
    if p.is_dir():
        stem = p / "world"
    elif p.suffix.lower() in (".yaml", ".yml", ".pgm", ".png"):
        stem = p.with_suffix("")
    else:
        stem = p
    stem.parent.mkdir(parents=True, exist_ok=True)
    yaml_path = stem.with_name(stem.name + ".yaml")
    written = write_ros_map(
        yaml_path,
        world.occupied,
        world.bog,
        world.cell_size,
        extra={
            "fcoord_start": [world.start[0], world.start[1]],
            "fcoord_start_radius": world.start_radius_m,
        },
    )
    picture = stem.with_name(stem.name + ".png") if png else None
    if picture is not None:
        write_png(picture, world_rgb(world, png_scale))
    return SavedWorld(yaml=yaml_path, pgm=written[0], bog_pgm=written[1], png=picture)


@dataclass(frozen=True, slots=True)
class SavedMap:
    """Paths written by :func:`save_team_map` (``bog_pgm`` is ``None`` without a bog layer)."""

    yaml: Path
    pgm: Path
    bog_pgm: Path | None


def save_team_map(
    states: npt.NDArray[np.int8],
    dir_or_stem: Path | str,
    resolution: float,
    *,
    bog: npt.NDArray[np.bool_] | None = None,
    start: tuple[float, float] | None = None,
    start_radius_m: float = 1.0,
) -> SavedMap:
    """Write a team's map ``states`` (-1/0/100) as ``<stem>.pgm`` + ``<stem>.yaml`` (a directory
    gets stem ``global_map``); ``bog`` is kept only on known free cells, ``start`` (metres,
    worldsim's frame) goes to ``fcoord_start`` so that the loaded world starts there."""
    p = Path(dir_or_stem)
    if p.is_dir():
        stem = p / "global_map"
    elif p.suffix.lower() in (".yaml", ".yml", ".pgm"):
        stem = p.with_suffix("")
    else:
        stem = p
    stem.parent.mkdir(parents=True, exist_ok=True)
    extra: dict[str, float | list[float]] = {}
    if start is not None:
        extra["fcoord_start"] = [start[0], start[1]]
        extra["fcoord_start_radius"] = start_radius_m
    known_bog = None if bog is None else (np.asarray(bog, dtype=np.bool_) & (states == 0))
    written = write_occupancy_map(
        stem.with_name(stem.name + ".yaml"), states, resolution, known_bog, dict(extra)
    )
    return SavedMap(
        yaml=written[-1], pgm=written[0], bog_pgm=written[1] if bog is not None else None
    )


def load_team_map(path: Path | str) -> tuple[npt.NDArray[np.int8], RosMapMeta]:
    """The OccupancyGrid values (-1/0/100) and the YAML fields of a map_server pair."""
    return read_occupancy_map(path)
