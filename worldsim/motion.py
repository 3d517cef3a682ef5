"""Motion: a body's timed waypoint plan and the pure helpers about paths and speed.

:class:`Plan` is a body's current motion (samples, exact sample times, headings, how it
ends: retimed when the body's speed factor changes, read at any times by interpolation);
:func:`densify` samples a polyline for it; :func:`check_waypoints`, :func:`check_speed` and
:func:`distance_to_edge` validate and bound motion commands.  None of it knows the
simulator's bodies: :class:`~worldsim.sim.Sim` builds plans and checks bodies against each
other (see its module docstring for the motion model).

Pure: imports numpy and worldsim only (no I/O, no clock, no randomness).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from worldsim.kernels import densify_path
from worldsim.robots import CommandError, EventKind, FloatArray, FollowPath


@dataclass(slots=True)
class Plan:
    """A body's current motion: samples ``xy`` (S, 2), exact sample times ``t`` (or ``None``
    while the drive is stalled), segment headings, and how it ends."""

    xy: FloatArray
    seg_len: FloatArray
    terrain: FloatArray
    theta: FloatArray
    speed: float
    end_kind: EventKind
    end_reason: str
    t: FloatArray | None = None

    def retime(self, t0: float, factor: float) -> None:
        """Sample times for starting at ``t0`` with speed × ``factor`` (0: stalled)."""
        if factor <= 0:
            self.t = None
            return
        v = self.speed * factor * self.terrain
        t = np.empty(self.xy.shape[0], dtype=np.float64)
        t[0] = t0
        np.cumsum(self.seg_len / v, out=t[1:])
        t[1:] += t0
        self.t = t

    @property
    def end_time(self) -> float:
        return math.inf if self.t is None else float(self.t[-1])

    def at(self, times: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Positions and headings at ``times`` (clamped to the plan's ends)."""
        if self.t is None or self.xy.shape[0] == 1:
            n = times.size
            th = self.theta[0] if self.theta.size else 0.0
            return (np.full(n, self.xy[0, 0]), np.full(n, self.xy[0, 1]), np.full(n, th))
        x = np.interp(times, self.t, self.xy[:, 0])
        y = np.interp(times, self.t, self.xy[:, 1])
        i = np.searchsorted(self.t, times, side="right") - 1
        np.minimum(i, self.theta.size - 1, out=i)  # ufuncs: cheaper than np.clip here
        np.maximum(i, 0, out=i)
        return x, y, self.theta[i]

    def remainder(self, now: float) -> Plan:
        """The part of the plan from the position at ``now`` on (untimed)."""
        if self.t is None:
            return Plan(self.xy, self.seg_len, self.terrain, self.theta, self.speed,
                        self.end_kind, self.end_reason)  # fmt: skip
        j = int(np.clip(np.searchsorted(self.t, now, side="right") - 1, 0, self.xy.shape[0] - 1))
        x, y, _ = self.at(np.array([now]))
        p = np.array([[x[0], y[0]]])
        xy = np.concatenate([p, self.xy[j + 1 :]], axis=0)
        d = xy[1:] - xy[:-1]
        seg_len = np.hypot(d[:, 0], d[:, 1])
        return Plan(xy, seg_len, self.terrain[j:], self.theta[j:], self.speed,
                    self.end_kind, self.end_reason)  # fmt: skip


def densify(corners: FloatArray, ds: float) -> FloatArray:
    """Points along the polyline through ``corners`` at most ``ds`` metres apart (corners
    kept; :func:`worldsim.kernels.densify_path`)."""
    return densify_path(np.ascontiguousarray(corners, dtype=np.float64), float(ds))


def check_waypoints(name: str, cmd: FollowPath, width_m: float, height_m: float) -> FloatArray:
    """``cmd``'s waypoints as an (n, 2) array; :class:`CommandError` for robot ``name`` unless
    they are a non-empty list of finite points inside a ``width_m`` × ``height_m`` world."""
    try:
        pts = np.asarray(cmd.waypoints, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise CommandError(name, f"waypoints must be (x, y) pairs: {exc}") from exc
    if pts.ndim != 2 or pts.shape[1] != 2 or pts.shape[0] == 0:
        raise CommandError(
            name, f"waypoints must be a non-empty list of (x, y), got {pts.shape}"
        )
    if not np.isfinite(pts).all():
        raise CommandError(name, "waypoints must be finite")
    w, h = width_m, height_m
    inside = (pts[:, 0] >= 0) & (pts[:, 0] <= w) & (pts[:, 1] >= 0) & (pts[:, 1] <= h)
    if not inside.all():
        bad = pts[int(np.argmin(inside))]
        raise CommandError(name, f"waypoint ({bad[0]}, {bad[1]}) is outside the world")
    return pts


def check_speed(name: str, top_speed: float, speed: float | None) -> float:
    """The speed to drive at: ``speed`` (``None``: ``top_speed``) capped at ``top_speed``;
    :class:`CommandError` for robot ``name`` if it is not positive and finite."""
    if speed is None:
        return top_speed
    if not (math.isfinite(speed) and speed > 0):
        raise CommandError(name, f"speed_mps must be positive, got {speed}")
    return min(speed, top_speed)


def distance_to_edge(
    x: float, y: float, ux: float, uy: float, width_m: float, height_m: float
) -> float:
    """How far from ``(x, y)`` along the unit direction ``(ux, uy)`` the world's edge is."""
    w, h = width_m, height_m
    ts = []
    if ux > 0:
        ts.append((w - x) / ux)
    elif ux < 0:
        ts.append(-x / ux)
    if uy > 0:
        ts.append((h - y) / uy)
    elif uy < 0:
        ts.append(-y / uy)
    return max(0.0, min(ts))
