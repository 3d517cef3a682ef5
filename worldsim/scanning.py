"""Line scans: the two scan models behind one interface, and the coverage they record.

:class:`Scanner` is what :class:`~worldsim.sim.Sim` calls: :meth:`Scanner.scan` takes a batch
of :class:`Shots` (which body scans, when, from which pose) and returns one
:class:`~worldsim.robots.ScanBatch`; :meth:`Scanner.seen` is the ground-truth mask of cells
any scan saw; :meth:`Scanner.prepare` does per-world set-up ahead of the first scans.  Both
take ``reach_m``, the longest sensor range of any body in the world, rather than a way back
to the sim's bodies: a scanner referring to its sim would make a cycle, and a dropped sim
(with its tens of MB of scan table) would then wait for the cycle collector.  One subclass
per ``SimConfig.scan_model`` (see :mod:`worldsim.sim` for the models themselves):

* :class:`GridScanner` (``"grid"``) answers from :class:`~worldsim.scantable.ScanTable`
  look-ups, building (or loading from a cache directory) the table to reach ``reach_m``,
  and marks the cells its rays saw only when coverage is read;
* :class:`ExactScanner` (``"exact"``) casts every ray with
  :class:`~worldsim.raycast.RayCaster` and marks what it saw at once.

Both lay rays out the same way and add the same Gaussian range noise, drawn from the
generator the caller passes in (the sim's seeded one); a scanner keeps no other randomness.

Pure: imports numpy and worldsim only (no clock, no randomness of its own; the only I/O is
the scan table cache in a directory the caller names).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import numpy as np

from worldsim.kernels import collect_listed, collect_rays, lay_out_rays, ray_bins
from worldsim.raycast import RayCaster
from worldsim.robots import (
    BoolArray,
    CellLists,
    Collected,
    Collector,
    FloatArray,
    IntArray,
    RobotSpec,
    ScanBatch,
    empty_batch,
)
from worldsim.scantable import ScanTable
from worldsim.world import World

_NO_RAYS = np.zeros(0, dtype=np.float64)

#: One piece of :meth:`Shots.join`: times, body indices, x, y and theta per scan.
ShotPart = tuple[FloatArray, IntArray, FloatArray, FloatArray, FloatArray]


def cell_index(v: FloatArray, n: int) -> IntArray:
    """``floor(v)`` clamped to ``0..n-1`` (``v`` in cells, as an index)."""
    i = v.astype(np.intp)  # truncation: floor for v >= 0; negatives clamp to 0 below
    np.minimum(i, n - 1, out=i)
    np.maximum(i, 0, out=i)
    return i


def _n_in_of(table: ScanTable, n_in: IntArray | float, bins: IntArray) -> IntArray:
    """Per-ray template cells within range: given, or from one range in cells."""
    if isinstance(n_in, float):
        return table.n_within(n_in)[bins]
    return n_in


class ScanBody(Protocol):
    """What a scan needs of a body: its spec and whether its sensor works."""

    @property
    def spec(self) -> RobotSpec: ...

    @property
    def sensor_ok(self) -> bool: ...


@dataclass(frozen=True, slots=True)
class Shots:
    """Scans to take: scan ``k`` by ``bodies[body[k]]`` at ``times[k]`` from ``(x, y, theta)``."""

    bodies: Sequence[ScanBody]
    times: FloatArray
    body: IntArray
    x: FloatArray
    y: FloatArray
    theta: FloatArray

    @staticmethod
    def one(t: float, b: ScanBody, x: float, y: float, theta: float) -> Shots:
        return Shots([b], np.array([t]), np.zeros(1, np.intp), np.array([x]), np.array([y]),
                     np.array([theta]))  # fmt: skip

    @staticmethod
    def join(bodies: Sequence[ScanBody], parts: list[ShotPart]) -> Shots:
        if not parts:
            z = np.zeros(0)
            return Shots(bodies, z, np.zeros(0, np.intp), z, z, z)
        if len(parts) == 1:
            return Shots(bodies, *parts[0])
        cat = [np.concatenate([p[k] for p in parts]) for k in range(5)]
        f = [np.asarray(c, np.float64) for c in cat]  # (no copy: they are float64)
        return Shots(bodies, f[0], cat[1].astype(np.intp), f[2], f[3], f[4])


@dataclass(frozen=True, slots=True, eq=False)
class _Layout:
    """A batch's bodies as its ray layout needs them (:meth:`Scanner._layout`), and what
    the grid model derives from them per scan table (``n_in``: per body and bin, the
    template cells in range)."""

    specs: tuple[RobotSpec, ...]  # held: their ids are the cache key
    first: FloatArray
    uniform: bool
    mr_body: FloatArray
    failed_body: BoolArray
    per_body: IntArray
    off_tab: FloatArray
    n_in: dict[ScanTable, IntArray] = field(default_factory=dict)


@dataclass(frozen=True, slots=True)
class _Rays:
    """The rays of a batch of shots: scan ``k``'s are ``ray_start[k]:ray_start[k+1]``.

    ``layout.uniform``: every scan has the same offsets ``layout.first`` and range (then
    ``body_of_ray`` and ``laid_out`` are ``None``: no per-ray bookkeeping); ``mr_ray`` is
    the range per ray, or the one range of a uniform batch.
    """

    shots: Shots
    layout: _Layout
    mr: FloatArray
    ray_start: IntArray
    per_scan: IntArray
    body_of_ray: IntArray | None
    mr_ray: FloatArray | float
    laid_out: FloatArray | None

    def raw_angles(self) -> FloatArray:
        """Each ray's heading plus offset (not wrapped)."""
        if self.laid_out is not None:
            return self.laid_out
        out: FloatArray = (self.shots.theta[:, None] + self.layout.first[None, :]).ravel()
        return out

    def ray_scans(self) -> IntArray:
        """Each ray's scan index."""
        return np.repeat(np.arange(self.shots.times.size), self.per_scan)


class Scanner(ABC):
    """One scan model over one world (see module docstring)."""

    def __init__(self, world: World, noise_std_m: float) -> None:
        self.world = world
        self._noise_std_m = noise_std_m
        self._offset_cache: dict[tuple[float, float], FloatArray] = {}
        self._layouts: dict[tuple[int | bool, ...], _Layout] = {}
        self.reset()

    def reset(self) -> None:
        """Nothing seen yet (tables and caches are kept)."""
        self._seen = np.zeros(self.world.occupied.shape, dtype=np.bool_)

    def seen(self) -> BoolArray:
        """Cells seen by any scan since :meth:`reset` (the live mask, not a copy)."""
        return self._seen

    def prepare(self, reach_m: float, cache: Path | None = None, *, whole: bool = False) -> float:
        """Per-world set-up now rather than during the first scans, for sensor ranges up to
        ``reach_m`` (``whole``: all of it now, none left for the first scans); returns the
        range in metres it prepared for (0: nothing to prepare)."""
        return 0.0

    def offsets(self, spec: RobotSpec) -> FloatArray:
        """``spec.ray_offsets()``, one shared array per scanner geometry (so a batch can
        tell by identity that every scan has the same rays)."""
        key = (spec.fov_rad, spec.angular_step_rad)
        got = self._offset_cache.get(key)
        if got is None:
            got = spec.ray_offsets()
            self._offset_cache[key] = got
        return got

    def scan(self, shots: Shots, rng: np.random.Generator, reach_m: float) -> ScanBatch:
        """Cast all scans of ``shots`` at once (time then robot order) and record coverage;
        range noise, if any, comes from ``rng``; ``reach_m``: the longest sensor range in the
        world (at least that of every body in ``shots``)."""
        n_shots = shots.times.size
        if n_shots == 0:
            return empty_batch()
        rays = self._lay_out(shots)
        angles, ranges, hit, cell_lists, collector = self._cast(rays, reach_m)
        if self._noise_std_m > 0 and ranges.size:
            noise = rng.normal(0.0, self._noise_std_m, size=ranges.size)
            ranges = np.clip(ranges + noise, 0.0, rays.mr_ray)
        names = [b.spec.name for b in shots.bodies]
        return ScanBatch(
            robots=tuple(map(names.__getitem__, shots.body.tolist())),
            times=shots.times,
            x=shots.x,
            y=shots.y,
            theta=shots.theta,
            max_range_m=rays.mr,
            failed=rays.layout.failed_body[shots.body],
            ray_start=rays.ray_start,
            angles=angles,
            ranges=ranges,
            hit=hit,
            cell_lists=cell_lists,
            collector=collector,
        )

    def _layout(self, bodies: Sequence[ScanBody]) -> _Layout:
        """What the ray layout of a batch takes from its bodies alone (offsets, ranges,
        failed sensors), kept per set of bodies: a world's chunks scan the same bodies
        over and over, and building it per chunk was half of the layout's cost."""
        key = (*(id(b.spec) for b in bodies), *(b.sensor_ok for b in bodies))
        got = self._layouts.get(key)
        if got is not None:
            return got
        offs = [self.offsets(b.spec) if b.sensor_ok else _NO_RAYS for b in bodies]
        mr_body = np.array([b.spec.sensor_range_m for b in bodies], dtype=np.float64)
        failed_body = np.array([not b.sensor_ok for b in bodies], dtype=np.bool_)
        # One ray layout for every scan (same scanner, all sensors working: the usual case)
        # needs no per-ray bookkeeping; otherwise rays are laid out scan by scan.
        first = offs[0]
        uniform = first.size > 0 and all(
            o is first and b.spec.sensor_range_m == bodies[0].spec.sensor_range_m
            for o, b in zip(offs, bodies, strict=True)
        )
        per_body = np.array([o.size for o in offs], dtype=np.intp)
        off_tab = np.zeros((len(bodies), max(int(per_body.max(initial=0)), 1)))
        for i, o in enumerate(offs):
            off_tab[i, : o.size] = o
        for a in (mr_body, failed_body, per_body, off_tab):
            a.flags.writeable = False  # shared by every batch of these bodies
        if len(self._layouts) >= 64:
            self._layouts.clear()
        # The specs are kept with it: while the entry lives, no other spec takes their ids.
        got = _Layout(tuple(b.spec for b in bodies), first, uniform, mr_body, failed_body,
                      per_body, off_tab)
        self._layouts[key] = got
        return got

    def _lay_out(self, shots: Shots) -> _Rays:
        n_shots = shots.times.size
        lay = self._layout(shots.bodies)
        bidx = shots.body
        mr = lay.mr_body[bidx]
        laid_out: FloatArray | None
        if lay.uniform:
            n = lay.first.size
            ray_start = np.arange(n_shots + 1, dtype=np.intp) * n
            per_scan = np.full(n_shots, n, dtype=np.intp)
            body_of_ray = None
            laid_out = None
            mr_ray: FloatArray | float = mr[0]
        else:
            ray_start, per_scan, body_of_ray, laid_out, mr_ray = lay_out_rays(
                np.ascontiguousarray(shots.theta, dtype=np.float64),
                np.ascontiguousarray(bidx, dtype=np.intp), lay.per_body, lay.off_tab,
                lay.mr_body)  # fmt: skip
        return _Rays(shots, lay, mr, ray_start, per_scan, body_of_ray, mr_ray,
                     laid_out)  # fmt: skip

    @abstractmethod
    def _cast(
        self, rays: _Rays, reach_m: float
    ) -> tuple[FloatArray, FloatArray, BoolArray, Callable[[], CellLists], Collector]:
        """``(angles, ranges, hit, cell_lists, collector)`` of ``rays`` (before noise),
        coverage recorded (see :class:`~worldsim.robots.ScanBatch`)."""


class ExactScanner(Scanner):
    """The ``"exact"`` model: rays from the true pose, cast one by one."""

    def __init__(self, world: World, noise_std_m: float) -> None:
        self._caster = RayCaster(world.occupied, world.cell_size)
        super().__init__(world, noise_std_m)

    def _cast(
        self, rays: _Rays, reach_m: float
    ) -> tuple[FloatArray, FloatArray, BoolArray, Callable[[], CellLists], Collector]:
        shots = rays.shots
        n_shots = shots.times.size
        angles = (rays.raw_angles() + math.pi) % (2 * math.pi) - math.pi
        scan_of_ray = rays.ray_scans()
        hits = self._caster.cast(
            shots.x[scan_of_ray], shots.y[scan_of_ray], angles, rays.mr_ray
        )
        ranges, hit = hits.ranges, hits.hit
        seen_scan = scan_of_ray[hits.seen_ray]
        seen_start = np.searchsorted(seen_scan, np.arange(n_shots + 1)).astype(np.intp)
        self._seen[hits.seen_rows, hits.seen_cols] = True
        lists: CellLists = (
            hits.hit_rows, hits.hit_cols, seen_start, hits.seen_rows, hits.seen_cols
        )

        def exact_cells() -> CellLists:
            return lists

        cols = self.world.cols

        def exact_collect(owner: IntArray, seen_m: BoolArray, hit_m: BoolArray) -> Collected:
            return collect_listed(seen_m, hit_m, owner, seen_start, *lists[3:],
                                  rays.ray_start, hit, *lists[:2], cols)  # fmt: skip

        return angles, ranges, hit, exact_cells, exact_collect


class GridScanner(Scanner):
    """The ``"grid"`` model: rays from the cell centre at headings rounded to one of
    ``n_bins`` directions, answered from a :class:`~worldsim.scantable.ScanTable`.

    The table is built to reach every body's sensor range (``reach_m``; bodies not scanning
    included), so a later scan by a longer-ranged body needs no rebuild.
    """

    def __init__(self, world: World, noise_std_m: float, n_bins: int) -> None:
        self._n_bins = n_bins
        self._table: ScanTable | None = None
        self._bin_cache: dict[tuple[float, float], IntArray | None] = {}
        super().__init__(world, noise_std_m)

    def reset(self) -> None:
        super().reset()
        # Rays not yet marked in ``_seen`` (per batch, by serial: start cell and rays per
        # scan, then per ray bin, table code, cells in range, hit), marked when coverage
        # is read — or at once, from the batch's own cell lists, when someone
        # lists them (then they are not listed twice).
        self._cov_pending: dict[
            int, tuple[IntArray, IntArray, IntArray, IntArray, IntArray | float, BoolArray]
        ] = {}
        self._batches = 0

    def prepare(self, reach_m: float, cache: Path | None = None, *, whole: bool = False) -> float:
        """Make the table for ranges up to ``reach_m`` (its entries are computed on their
        first look-up; ``whole``: all of them now); with ``cache`` (a directory), load a
        whole one built before for the same world and range from there, or build the whole
        table and store it there.  Returns the table's range in metres."""
        t = self.table(reach_m, reach_m)
        if cache is not None:
            if not t.load(cache):
                t.save(cache)
        elif whole:
            t.build_all()
        return t.range_m

    def table(self, need_m: float, reach_m: float) -> ScanTable:
        """The table, (re)built (to reach ``reach_m`` too) if it does not reach ``need_m``."""
        t = self._table
        if t is None or t.range_m < need_m:
            reach = max(need_m, reach_m)
            t = ScanTable(self.world.occupied, self.world.cell_size, self._n_bins, reach)
            self._table = t
        return t

    def whole_bins(self, spec: RobotSpec) -> IntArray | None:
        """:meth:`offsets` in whole bins, shifted by ``n_bins`` for ``ScanTable.wrap``
        (``None`` if they are not whole bins)."""
        key = (spec.fov_rad, spec.angular_step_rad)
        if key in self._bin_cache:
            return self._bin_cache[key]
        offsets = self.offsets(spec)
        nb = self._n_bins
        f = offsets * (nb / (2 * math.pi))
        r = np.rint(f)
        whole = bool(np.all(np.abs(f - r) < 1e-6)) and bool(np.all(np.abs(r) <= nb))
        got = r.astype(np.intp) + nb if whole else None
        self._bin_cache[key] = got
        return got

    def seen(self) -> BoolArray:
        self._mark_pending()
        return self._seen

    def _mark_pending(self) -> None:
        """Mark the rays taken since the last call in ``_seen`` (compiled: each ray's seen
        prefix of its template, straight into the mask)."""
        if not self._cov_pending:
            return
        table = self._table
        assert table is not None
        pend = list(self._cov_pending.values())
        self._cov_pending = {}
        for p in pend:
            flat = np.repeat(p[0], p[1])
            last = table.seen(p[3], _n_in_of(table, p[4], p[2]), p[5])
            table.mark(self._seen, flat, p[2], last)

    def _n_in_table(self, table: ScanTable, layout: _Layout) -> IntArray:
        """Per body of ``layout`` and bin, the template cells in range
        (:meth:`ScanTable.n_within`), kept with the layout per table: stacked per chunk it
        was a fifth of a mixed team's cast."""
        got = layout.n_in.get(table)
        if got is None:
            cs = self.world.cell_size
            got = np.stack([table.n_within(float(r) / cs) for r in layout.mr_body])
            got.flags.writeable = False
            layout.n_in[table] = got
        return got

    def _cast(
        self, rays: _Rays, reach_m: float
    ) -> tuple[FloatArray, FloatArray, BoolArray, Callable[[], CellLists], Collector]:
        shots = rays.shots
        mr, per_scan, body_of_ray = rays.mr, rays.per_scan, rays.body_of_ray
        cs = self.world.cell_size
        table = self.table(float(rays.layout.mr_body.max(initial=0.0)), reach_m)
        nb = table.n_bins
        rows = cell_index(shots.y / cs, self.world.rows)
        cols = cell_index(shots.x / cs, self.world.cols)
        flat_scan = rows * self.world.cols + cols
        ob = self.whole_bins(shots.bodies[0].spec) if rays.layout.uniform else None
        lut = table.lut(float(mr[0]) / cs) if body_of_ray is None else None
        n_in: IntArray | float
        if ob is not None and lut is not None:
            # The scanner's offsets are whole bins (the default 2° step): round the
            # heading once per scan and add the offsets, so no ray needs rounding.
            hb = (shots.theta * (nb / (2 * math.pi)) + (2 * nb + 0.5)).astype(np.intp) % nb
            shifted = hb[:, None] + ob[None, :]
            bins = table.wrap[shifted].ravel()
            index = ((flat_scan * nb)[:, None] + table.wrap[shifted]).ravel()
            code, t_end, hit = table.look_lut(
                index, bins, lut, table.wrap256[shifted].ravel()
            )
            n_in = float(mr[0]) / cs  # resolved per bin only when cells are listed
        else:
            # floor(a * nb / 2π + 0.5) mod nb; angles >= -2π, so the shift keeps it
            # positive and truncation is floor.
            bins, index = ray_bins(rays.raw_angles(), nb / (2 * math.pi), 2 * nb + 0.5, nb,
                                   flat_scan, per_scan)  # fmt: skip
            if body_of_ray is None:
                n_in = table.n_within(float(mr[0]) / cs)[bins]
            else:
                n_in = self._n_in_table(table, rays.layout)[body_of_ray, bins]
            if lut is not None:
                code, t_end, hit = table.look_lut(index, bins, lut)
            else:
                code, t_end, hit = table.look(index, bins, n_in, rays.mr_ray / cs)
        angles = table.angles[bins]
        ranges = t_end * cs
        serial = self._batches
        self._batches += 1
        self._cov_pending[serial] = (flat_scan, per_scan, bins, code, n_in, hit)

        def grid_cells() -> CellLists:
            flat = np.repeat(flat_scan, per_scan)
            n_cells = _n_in_of(table, n_in, bins)
            last = table.seen(code, n_cells, hit)
            # Mark coverage while listing, unless coverage was read (and marked) already.
            mark = self._cov_pending.pop(serial, None) is not None
            start, seen_rows, seen_cols = table.list_cells(
                flat, bins, last, self._seen if mark else None
            )
            hr, hc = table.stop_cells(flat, bins, code)
            return (
                np.where(hit, hr, -1),
                np.where(hit, hc, -1),
                start[rays.ray_start],
                seen_rows,
                seen_cols,
            )

        no_cover = np.zeros(1, dtype=np.bool_)

        def grid_collect(owner: IntArray, seen_m: BoolArray, hit_m: BoolArray) -> Collected:
            # Marks coverage on the way, as grid_cells does, unless it was marked already.
            mark = self._cov_pending.pop(serial, None) is not None
            return collect_rays(
                self._seen.reshape(-1) if mark else no_cover, mark, seen_m, hit_m, owner, code,
                rays.ray_start, flat_scan, bins, hit, _n_in_of(table, n_in, bins),
                table.edge, table.dflat, table.shared,
            )  # fmt: skip

        return angles, ranges, hit, grid_cells, grid_collect
