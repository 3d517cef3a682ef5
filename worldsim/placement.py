"""Where robots start: a grid of parking spots around the world's start area.

The line scanner sees only the static grid, not other bodies, so robots parked close
together form a maze their team-mates can only learn by bumping into it.  Parking them
on a grid with a pitch well above two body diameters (default 1.2 m) leaves lanes open.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence

from worldsim.robots import Pose, RobotSpec
from worldsim.sim import Sim


def parking_spots(start: tuple[float, float], pitch: float, rings: int = 64) -> Iterator[Pose]:
    """Grid points around ``start`` (metres), ring by ring, ties in row-major order."""
    if not pitch > 0:
        raise ValueError(f"pitch must be > 0 metres, got {pitch}")
    sx, sy = start
    for ring in range(rings):
        for i in range(-ring, ring + 1):
            for j in range(-ring, ring + 1):
                if max(abs(i), abs(j)) == ring:
                    yield Pose(sx + j * pitch, sy + i * pitch, 0.0)


def park(sim: Sim, specs: Sequence[RobotSpec], pitch: float = 1.2) -> None:
    """Add ``specs`` to ``sim`` in name order on the first clear parking spots."""
    spots = parking_spots(sim.world.start, pitch)
    for spec in sorted(specs, key=lambda s: s.name):
        for pose in spots:
            try:
                sim.add_robot(spec, pose)
                break
            except ValueError:
                continue
        else:
            raise ValueError(f"no clear parking spot left for {spec.name!r}")
