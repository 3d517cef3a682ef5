"""A team's state as Foxglove well-known messages (pure: values in, messages out).

Frames.  Everything is drawn in one fixed frame, ``map``, laid out as ROS lays out a
``map_server`` map: ``x`` east (worldsim's ``x``), ``y`` north, the origin at the lower-left
corner of the grid, ``z`` up.  worldsim measures ``y`` downward from the top-left corner
(:mod:`worldsim.world`), so a point ``(x, y)`` there is ``(x, H - y)`` here with ``H`` the
world's height in metres, and a heading ``θ`` (from ``+x`` toward worldsim's ``+y``) is a yaw
of ``-θ``.  Each robot also has a frame of its own, ``robot/<name>``, published as a
``FrameTransform`` from ``map``.

Grid.  The map is a ``foxglove.Grid`` of three one-byte fields per cell: ``occupancy``
(int8, ROS OccupancyGrid values: -1 unknown, 0 free, 100 occupied), ``bog`` (uint8, 1 where
the task's prior marks bog) and ``shade`` (uint8, for a white → black gradient from 0 to 100
in the 3D panel: free 0, bog 30, unknown 55, occupied 100).  Grid rows run along ``+y``
from the pose's origin, so the bottom row of the picture comes first: worldsim's row
``rows - 1`` is the grid's row 0.

Time.  Every message carries the sim time it describes, in nanoseconds, as its header
timestamp; the recorder and the live server also use it as the log time.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np
import numpy.typing as npt
from foxglove.messages import (
    Color,
    CubePrimitive,
    FrameTransform,
    Grid,
    LinePrimitive,
    LinePrimitiveLineType,
    Log,
    LogLevel,
    PackedElementField,
    PackedElementFieldNumericType,
    Point3,
    PointCloud,
    Pose,
    PoseInFrame,
    Quaternion,
    SceneEntity,
    SceneEntityDeletion,
    SceneUpdate,
    TextPrimitive,
    Timestamp,
    Vector2,
    Vector3,
)

from protocol.messages import WorldTile

FRAME = "map"
SHADE_BOG, SHADE_UNKNOWN, SHADE_OCCUPIED = 30, 55, 100  # the ``shade`` field (free: 0)

# tab10, as matplotlib draws trails in RUN/map.png and in replays
PALETTE: tuple[tuple[float, float, float], ...] = (
    (0.122, 0.467, 0.706), (1.000, 0.498, 0.055), (0.173, 0.627, 0.173),
    (0.839, 0.153, 0.157), (0.580, 0.404, 0.741), (0.549, 0.337, 0.294),
    (0.890, 0.467, 0.761), (0.498, 0.498, 0.498), (0.737, 0.741, 0.133),
    (0.090, 0.745, 0.812),
)  # fmt: skip


def nanos(sim_time: float) -> int:
    """Sim seconds → integer nanoseconds (the SDK's ``log_time``); negative times clamp to 0."""
    if not math.isfinite(sim_time):
        raise ValueError(f"sim_time must be finite seconds, got {sim_time}")
    return max(0, round(sim_time * 1e9))


def stamp(sim_time: float) -> Timestamp:
    ns = nanos(sim_time)
    return Timestamp(ns // 1_000_000_000, ns % 1_000_000_000)


def yaw_quaternion(yaw: float) -> Quaternion:
    """A rotation of ``yaw`` radians about ``+z`` (identity: ``w = 1``)."""
    return Quaternion(x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))


IDENTITY = Pose(position=Vector3(x=0.0, y=0.0, z=0.0), orientation=yaw_quaternion(0.0))


def to_map(x: float, y: float, height_m: float) -> tuple[float, float]:
    """worldsim ``(x, y)`` (y down from the top) → ``map`` ``(x, y)`` (y up from the bottom)."""
    return x, height_m - y


def robot_frame(name: str) -> str:
    return f"robot/{name}"


def colour(index: int, alpha: float = 1.0) -> Color:
    r, g, b = PALETTE[index % len(PALETTE)]
    return Color(r=r, g=g, b=b, a=alpha)


def grid_message(
    states: npt.NDArray[np.int8],
    resolution: float,
    sim_time: float,
    bog: npt.NDArray[np.bool_] | None = None,
) -> Grid:
    """The team's map as a ``foxglove.Grid`` (see the module docstring for the layout)."""
    if states.ndim != 2:
        raise ValueError(f"states must be a 2-D grid, got shape {states.shape}")
    rows, cols = states.shape
    cells = np.zeros((rows, cols, 3), dtype=np.uint8)
    cells[..., 0] = states.astype(np.int8).view(np.uint8)
    shade = cells[..., 2]
    shade[states == -1] = SHADE_UNKNOWN
    shade[states == 100] = SHADE_OCCUPIED
    if bog is not None:
        if bog.shape != states.shape:
            raise ValueError(f"bog has shape {bog.shape}, states {states.shape}")
        cells[..., 1] = bog
        shade[bog & (states == 0)] = SHADE_BOG
    return Grid(
        timestamp=stamp(sim_time),
        frame_id=FRAME,
        pose=IDENTITY,
        column_count=cols,
        cell_size=Vector2(x=resolution, y=resolution),
        row_stride=3 * cols,
        cell_stride=3,
        fields=[
            PackedElementField(name="occupancy", offset=0, type=PackedElementFieldNumericType.Int8),
            PackedElementField(name="bog", offset=1, type=PackedElementFieldNumericType.Uint8),
            PackedElementField(name="shade", offset=2, type=PackedElementFieldNumericType.Uint8),
        ],
        data=cells[::-1].tobytes(),
    )


def grid_values(
    data: bytes, column_count: int, row_stride: int, cell_stride: int, offset: int = 0
) -> npt.NDArray[np.int8]:
    """One int8 field of a Grid back as worldsim's ``[row, col]`` (the inverse of
    :func:`grid_message`, for readers of a recording)."""
    if column_count <= 0 or row_stride <= 0 or len(data) % row_stride:
        raise ValueError(
            f"grid of {len(data)} bytes does not hold rows of {row_stride} bytes "
            f"({column_count} columns)"
        )
    raw = np.frombuffer(data, dtype=np.uint8).reshape(-1, row_stride)
    field = raw[:, offset : offset + cell_stride * column_count : cell_stride]
    return np.ascontiguousarray(field.view(np.int8)[::-1])


def pose_in_frame(x: float, y: float, heading: float, height_m: float, sim_time: float
                  ) -> PoseInFrame:  # fmt: skip
    mx, my = to_map(x, y, height_m)
    return PoseInFrame(
        timestamp=stamp(sim_time),
        frame_id=FRAME,
        pose=Pose(position=Vector3(x=mx, y=my, z=0.0), orientation=yaw_quaternion(-heading)),
    )


def transform(name: str, x: float, y: float, heading: float, height_m: float, sim_time: float
              ) -> FrameTransform:  # fmt: skip
    mx, my = to_map(x, y, height_m)
    return FrameTransform(
        timestamp=stamp(sim_time),
        parent_frame_id=FRAME,
        child_frame_id=robot_frame(name),
        translation=Vector3(x=mx, y=my, z=0.0),
        rotation=yaw_quaternion(-heading),
    )


def cell_points(cells: bytes, cols: int, resolution: float, height_m: float
                ) -> npt.NDArray[np.float32]:  # fmt: skip
    """Cell centres in ``map`` (``n × 3`` float32) of little-endian int32 flat indices
    ``row * cols + col`` (the wire form of a scan's hit cells)."""
    if len(cells) % 4:
        raise ValueError(f"cell list of {len(cells)} bytes is not a whole number of int32")
    flat = np.frombuffer(cells, dtype="<i4")
    out = np.zeros((len(flat), 3), dtype=np.float32)
    out[:, 0] = (flat % cols + 0.5) * resolution
    out[:, 1] = height_m - (flat // cols + 0.5) * resolution
    return out


def point_cloud(points: npt.NDArray[np.float32], sim_time: float) -> PointCloud:
    """``n × 3`` points in ``map`` as a ``foxglove.PointCloud`` of float32 x, y, z."""
    f32 = PackedElementFieldNumericType.Float32
    return PointCloud(
        timestamp=stamp(sim_time),
        frame_id=FRAME,
        pose=IDENTITY,
        point_stride=12,
        fields=[PackedElementField(name=n, offset=4 * i, type=f32) for i, n in enumerate("xyz")],
        data=np.ascontiguousarray(points, dtype="<f4").tobytes(),
    )


def trail_entity(
    name: str, index: int, trail: Sequence[tuple[float, float]], height_m: float, sim_time: float
) -> SceneEntity:
    """A robot's trail (worldsim ``(x, y)`` points) as a line strip, entity ``trail/<name>``."""
    pts = [Point3(x=x, y=height_m - y, z=0.02) for x, y in trail]
    line = LinePrimitive(type=LinePrimitiveLineType.LineStrip, pose=IDENTITY, thickness=2.0,
                         scale_invariant=True, points=pts, color=colour(index, 0.9))  # fmt: skip
    return SceneEntity(timestamp=stamp(sim_time), frame_id=FRAME, id=f"trail/{name}",
                       lines=[line])  # fmt: skip


def marker_entity(
    name: str,
    index: int,
    pose: tuple[float, float, float],
    height_m: float,
    sim_time: float,
    label: str = "",
    failed: bool = False,
) -> SceneEntity:
    """A robot at ``pose`` (worldsim ``x, y, heading``): a box in its colour with its name and
    ``label`` (health, task) above, and a red cross over it once it failed; entity
    ``robot/<name>``."""
    x, y, heading = pose
    mx, my = to_map(x, y, height_m)
    at = Pose(position=Vector3(x=mx, y=my, z=0.1), orientation=yaw_quaternion(-heading))
    cubes = [CubePrimitive(pose=at, size=Vector3(x=0.4, y=0.25, z=0.2), color=colour(index))]
    if failed:
        red = Color(r=0.9, g=0.05, b=0.05, a=1.0)
        for yaw in (math.pi / 4, -math.pi / 4):
            bar = Pose(position=Vector3(x=mx, y=my, z=0.25), orientation=yaw_quaternion(yaw))
            cubes.append(CubePrimitive(pose=bar, size=Vector3(x=0.8, y=0.08, z=0.05), color=red))
    above = Pose(position=Vector3(x=mx, y=my, z=0.5), orientation=yaw_quaternion(0.0))
    text = TextPrimitive(pose=above, billboard=True, font_size=13.0, scale_invariant=True,
                         color=Color(r=1.0, g=1.0, b=1.0, a=1.0),
                         text=f"{name} {label}".strip())  # fmt: skip
    return SceneEntity(timestamp=stamp(sim_time), frame_id=FRAME, id=f"robot/{name}",
                       cubes=cubes, texts=[text])  # fmt: skip


def scene(entities: list[SceneEntity], deleted: Sequence[str] = (),
          sim_time: float = 0.0) -> SceneUpdate:
    """Entities to add or replace, and the ids in ``deleted`` to remove (those published
    before ``sim_time``)."""
    gone = [SceneEntityDeletion(timestamp=stamp(sim_time), id=i) for i in deleted]
    return SceneUpdate(entities=entities, deletions=gone)


TILE_INSET_M = 0.08  # a tile's outline is drawn this far inside it, so neighbours' stay apart
TILE_OPEN = Color(r=0.75, g=0.75, b=0.75, a=0.7)
TILE_BOG = Color(r=0.60, g=0.42, b=0.20, a=0.8)
TILE_DONE = Color(r=0.35, g=0.35, b=0.35, a=0.35)


def tiles_entity(
    planner: str,
    tiles: Sequence[WorldTile],
    colours: Mapping[str, int],
    resolution: float,
    height_m: float,
    sim_time: float,
) -> SceneEntity:
    """A planner's local worlds (entity ``worlds/<planner>``): each tile's outline — in its
    explorer's colour and thick while held, grey while open, brown while an open bog world,
    faint once done — and, at its centre, its number, its explorer and ``bog``."""
    lines, texts = [], []
    for t in tiles:
        x0, x1 = t.col0 * resolution + TILE_INSET_M, t.col1 * resolution - TILE_INSET_M
        y0 = height_m - t.row1 * resolution + TILE_INSET_M
        y1 = height_m - t.row0 * resolution - TILE_INSET_M
        if t.explorer is not None:
            color, thick = colour(colours.get(t.explorer, 0), 0.95), 3.0
        elif t.state == "done":
            color, thick = TILE_DONE, 1.0
        else:
            color, thick = (TILE_BOG if t.bog else TILE_OPEN), 1.5
        corners = [Point3(x=x, y=y, z=0.01) for x, y in ((x0, y0), (x1, y0), (x1, y1), (x0, y1))]
        lines.append(LinePrimitive(type=LinePrimitiveLineType.LineLoop, pose=IDENTITY,
                                   thickness=thick, scale_invariant=True, points=corners,
                                   color=color))  # fmt: skip
        label = " ".join(x for x in (str(t.world), t.explorer or "", "bog" if t.bog else "") if x)
        middle = Pose(position=Vector3(x=(x0 + x1) / 2, y=(y0 + y1) / 2, z=0.05),
                      orientation=yaw_quaternion(0.0))  # fmt: skip
        texts.append(TextPrimitive(pose=middle, billboard=True, font_size=11.0,
                                   scale_invariant=True, color=color, text=label))  # fmt: skip
    return SceneEntity(timestamp=stamp(sim_time), frame_id=FRAME, id=f"worlds/{planner}",
                       lines=lines, texts=texts)  # fmt: skip


LEVELS = {"debug": LogLevel.Debug, "info": LogLevel.Info, "warning": LogLevel.Warning,
          "error": LogLevel.Error}  # fmt: skip


def log(sim_time: float, level: str, name: str, text: str) -> Log:
    """A ``foxglove.Log`` line (``level``: debug, info, warning or error)."""
    if level not in LEVELS:
        raise ValueError(f"level must be one of {', '.join(LEVELS)}, got {level!r}")
    return Log(timestamp=stamp(sim_time), level=LEVELS[level], message=text, name=name)
