"""The grid scanner model: line scans answered from per-world first-hit tables.

Why a second scan model
    The exact caster (:mod:`worldsim.raycast`) walks every ray from the robot's true position;
    at ~1 M rays/s it caps a 4-robot, 10 Hz, 91-ray simulation at ~130 sim s per wall s.  The
    grid model makes two quantisations a 2° lidar on a 0.1 m grid hardly notices and turns a
    scan into table look-ups:

    * a ray starts at the centre of the cell the robot's centre is in (≤ 0.71 cell off);
    * its heading is rounded to one of ``n_bins`` fixed directions ``b · 2π / n_bins`` (the
      scanner's angular step, so the error is at most half a step).

    From a cell centre, the cells a ray of direction ``b`` enters are the same offsets
    ``(dr_k, dc_k)`` from every cell (the *template* of ``b``, with the parameter ``t_k`` at
    which cell ``k`` is entered), so a table holds, for every cell, the index of the first
    template cell that is occupied or off the grid: ``first[row, col, b]``.  A scan is then
    one look-up per ray, and the cells a ray saw are
    a prefix of its template.  The templates are built with the exact caster's own stepping
    rule (Amanatides–Woo, ``x`` first only when its crossing is strictly nearer), so the
    result equals :class:`~worldsim.raycast.RayCaster` cast from the cell centre at the
    quantised heading (``tests/worldsim/test_scantable.py`` checks this).  The one exception
    is a direction through cell corners (from a centre: odd multiples of 45°, a bin only when
    ``n_bins`` is a multiple of 8), where the caster's tie goes the way float rounding of its
    start point does; the default 180 bins have no such direction.

Cost
    An entry is the walk of one template from one cell to its first stop (compiled:
    :mod:`worldsim.kernels`), done on the entry's first look-up, so a run computes only the
    cells and directions its robots scan from and set-up builds nothing; the table takes
    ``n_bins`` bytes per cell (26 MB for 180 bins on 384 × 384).  A look-up of a known
    entry is a gather.  :meth:`ScanTable.save` and :meth:`ScanTable.load` keep a
    built table in a cache directory under a digest of everything it depends on, so an
    experiment that runs many configurations on one world builds it once.
"""

from __future__ import annotations

import hashlib
import math
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from worldsim.kernels import build_first, first_stops, mark_rays, ray_cells, ray_ends

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]
BoolArray = npt.NDArray[np.bool_]

_HUGE = 1e30
#: Refuse tables above this size (bytes): use the exact model on very large maps.
MAX_TABLE_BYTES = 1 << 30


def n_bins_for(step_rad: float) -> int:
    """Heading bins for a scanner with angular step ``step_rad`` (bin width ≈ the step)."""
    if not (step_rad > 0 and math.isfinite(step_rad)):
        raise ValueError(f"angular step must be positive radians, got {step_rad}")
    return max(1, round(2 * math.pi / step_rad))


@dataclass(frozen=True, slots=True)
class Template:
    """The cells a ray of one direction enters from a cell centre, in order.

    ``dr``/``dc``: offsets of entered cell ``k`` (``k = 0`` is the start cell); ``t``: the
    ray parameter (cells) at which it is entered (``t[0] = 0``).
    """

    dr: IntArray
    dc: IntArray
    t: FloatArray


def build_template(theta: float, range_cells: float) -> Template:
    """Template of direction ``theta`` up to ``range_cells`` (the exact caster's stepping)."""
    dx, dy = math.cos(theta), math.sin(theta)
    tdx = min(1.0 / abs(dx), _HUGE) if dx != 0 else _HUGE
    tdy = min(1.0 / abs(dy), _HUGE) if dy != 0 else _HUGE
    sx = 1 if dx >= 0 else -1
    sy = 1 if dy >= 0 else -1
    tmx, tmy = 0.5 * tdx, 0.5 * tdy
    r = c = 0
    dr, dc, ts = [0], [0], [0.0]
    while True:
        if tmx < tmy:
            t = tmx
            if t > range_cells:
                break
            c += sx
            tmx += tdx
        else:
            t = tmy
            if t > range_cells:
                break
            r += sy
            tmy += tdy
        dr.append(r)
        dc.append(c)
        ts.append(t)
    return Template(
        np.array(dr, dtype=np.intp), np.array(dc, dtype=np.intp), np.array(ts, dtype=np.float64)
    )


class ScanTable:
    """First-hit tables of one occupancy grid for ``n_bins`` directions up to ``range_m``.

    Entries are computed on first use (see the module docstring).
    """

    def __init__(
        self, occupied: npt.NDArray[np.bool_], cell_size: float, n_bins: int, range_m: float
    ) -> None:
        occ = np.asarray(occupied, dtype=np.bool_)
        if occ.ndim != 2:
            raise ValueError(f"occupied must be 2-D, got shape {occ.shape}")
        if n_bins < 1:
            raise ValueError(f"n_bins must be >= 1, got {n_bins}")
        if not (range_m >= 0 and math.isfinite(range_m)):
            raise ValueError(f"range_m must be finite metres >= 0, got {range_m}")
        self.rows, self.cols = (int(v) for v in occ.shape)
        self.cell_size = float(cell_size)
        self.n_bins = n_bins
        self.range_m = float(range_m)
        self.range_cells = self.range_m / self.cell_size
        self.templates = tuple(
            build_template(b * 2 * math.pi / n_bins, self.range_cells) for b in range(n_bins)
        )
        self.length = np.array([tp.t.size for tp in self.templates], dtype=np.intp)
        k_max = int(self.length.max())
        # Entries are ``k | EDGE``: the index of the first stop, with a flag bit when that
        # stop is the grid edge rather than an obstacle (so a look-up needs no second grid).
        dtype = np.uint8 if k_max < 127 else np.uint16
        self._edge = 128 if dtype == np.uint8 else 1 << 15
        size = n_bins * self.rows * self.cols * np.dtype(dtype).itemsize
        if size > MAX_TABLE_BYTES:
            raise ValueError(
                f"a grid scan table for {self.rows}x{self.cols} cells, {n_bins} bins and "
                f"{range_m} m would take {size / 2**20:.0f} MiB; use scan_model='exact'"
            )
        # Template arrays padded to k_max (padding repeats the last entry; never read past
        # a ray's own length).
        self.k_max = k_max
        # One spare column so a first-stop index equal to a template's length ("no stop")
        # is a valid index: no clamping on the look-up path.
        self.dr = np.zeros((n_bins, k_max + 1), dtype=np.intp)
        self.dc = np.zeros((n_bins, k_max + 1), dtype=np.intp)
        self.t = np.zeros((n_bins, k_max + 1), dtype=np.float64)
        for b, tp in enumerate(self.templates):
            n = tp.t.size
            self.dr[b, :n], self.dc[b, :n], self.t[b, :n] = tp.dr, tp.dc, tp.t
            self.dr[b, n:], self.dc[b, n:], self.t[b, n:] = tp.dr[-1], tp.dc[-1], tp.t[-1]
        #: ``dr * cols + dc``: a template cell as a flat offset (for cells on the grid).
        self.dflat = self.dr * self.cols + self.dc
        #: ``shared[b]``: how many leading cells bin ``b``'s template has in common with bin
        #: ``b - 1``'s (within both templates' lengths): a ray one bin on from another from
        #: the same cell sees those cells too.
        same = self.dflat == np.roll(self.dflat, 1, axis=0)
        both = np.minimum(self.length, np.roll(self.length, 1))
        same &= np.arange(k_max + 1)[None, :] < both[:, None]
        self.shared = np.argmin(same, axis=1).astype(np.intp)  # column k_max is never same
        pad = int(max(np.abs(self.dr).max(initial=0), np.abs(self.dc).max(initial=0))) + 1
        self._pad = pad
        wp = self.cols + 2 * pad
        self._wp = wp
        blocked = np.ones((self.rows + 2 * pad, wp), dtype=np.bool_)
        blocked[pad:-pad, pad:-pad] = occ
        self._blocked = blocked
        occ_p = np.zeros_like(blocked)
        occ_p[pad:-pad, pad:-pad] = occ
        self._occ_flat = occ_p.ravel()  # occupied on the grid; off-grid cells are not
        self._doff_flat = (self.dr * wp + self.dc).ravel()  # offsets as padded flat indices
        cell = np.arange(self.rows * self.cols)
        self._pflat_of_cell = (cell // self.cols + pad) * wp + cell % self.cols + pad
        self._t_flat = self.t.ravel()
        # Stored cell-major, first[cell, bin]: the rays of one scan share a cell, so their
        # look-ups fall in a few adjacent cache lines instead of one line per ray.
        # An entry is computed on its first look-up (``_UNSET`` until then, a value no entry
        # takes: k <= k_max < 127, or < 2**15), so a run pays only for the cells and
        # directions its robots scan from; :meth:`build_all` fills the rest.
        self._unset = int(np.iinfo(dtype).max)
        self._first_shape = (self.rows * self.cols, n_bins)
        self._first_dtype = np.dtype(dtype)
        self._first_arr: npt.NDArray[Any] | None = None  # (see _first)
        self._doff = self._doff_flat.reshape(n_bins, k_max + 1)
        self._blocked_flat = blocked.ravel()
        self._all_built = False
        self._digest = ""
        self._n_within: dict[float, IntArray] = {}
        self._lut: dict[float, tuple[FloatArray, BoolArray]] = {}
        #: ``wrap[b + n_bins]`` is ``b mod n_bins`` for ``-n_bins <= b < 2 n_bins`` (a gather
        #: is cheaper than a modulo); ``wrap256`` the same times 256 (a :meth:`lut` row).
        self.wrap = np.arange(3 * n_bins, dtype=np.intp) % n_bins
        self.wrap256 = self.wrap * 256
        wrapped = np.arange(n_bins) * (2 * math.pi / n_bins)
        #: Each bin's direction in radians, wrapped to (-π, π].
        self.angles = np.where(wrapped > math.pi, wrapped - 2 * math.pi, wrapped)

    @property
    def _first(self) -> npt.NDArray[Any]:
        """The table, ``first[cell, bin]``, allocated on first use: a table taken from the
        cache (:meth:`load`) never fills one of its own (writing 26.5 MB of "unset" only to
        replace it was ~30 ms of a run's set-up)."""
        if self._first_arr is None:
            self._first_arr = np.full(self._first_shape, self._unset, dtype=self._first_dtype)
        return self._first_arr

    @property
    def _first_flat(self) -> npt.NDArray[Any]:
        return self._first.reshape(-1)

    @property
    def edge(self) -> int:
        """The flag bit of a table entry whose stop is the grid edge (see :meth:`look`)."""
        return self._edge

    def build_all(self) -> None:
        """Compute every entry now (to store the table, or for a server that wants no lazy
        cost later)."""
        if self._all_built:
            return
        build_first(
            self._blocked_flat, self._occ_flat, self._pflat_of_cell, self._doff, self.length,
            np.arange(self.n_bins, dtype=np.intp), self._edge, self._first,
        )  # fmt: skip
        self._all_built = True

    def _codes(self, index: IntArray) -> npt.NDArray[Any]:
        """The entries at ``index`` (``cell * n_bins + bin``), computing any not yet known."""
        return first_stops(
            self._first_flat, index, self.n_bins, self._blocked_flat, self._occ_flat,
            self._pflat_of_cell, self._doff, self.length, self._edge, self._unset,
        )  # fmt: skip

    def digest(self) -> str:
        """A hex digest of everything the table depends on (grid, cell size, bins, range
        and this module's table format); computed once."""
        if self._digest:
            return self._digest
        h = hashlib.sha256()
        h.update(f"fcoord-scantable-1 {self.rows}x{self.cols} {self.cell_size!r} ".encode())
        h.update(f"{self.n_bins} {self.range_m!r} {self._first_dtype.str}".encode())
        h.update(np.packbits(self._occ_flat).tobytes())
        self._digest = h.hexdigest()
        return self._digest

    def _cache_file(self, cache: Path) -> Path:
        return cache / f"scantable-{self.digest()[:32]}.npy"

    def save(self, cache: Path) -> Path:
        """Build every bin and store the table in directory ``cache`` (created; written
        to a temporary file and renamed, so parallel runs never see half a table)."""
        self.build_all()
        cache.mkdir(parents=True, exist_ok=True)
        path = self._cache_file(cache)
        # A fresh, uniquely named file in the cache directory, so parallel writers never
        # share one and the rename stays on one file system (atomic).
        fd, name = tempfile.mkstemp(dir=cache, prefix=f"{path.stem}.", suffix=".tmp.npy")
        tmp = Path(name)
        try:
            os.fchmod(fd, 0o644)  # a cache others may read, as a plain file would be
            with os.fdopen(fd, "wb") as f:
                np.save(f, self._first, allow_pickle=False)
            os.replace(tmp, path)
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
        return path

    def load(self, cache: Path) -> bool:
        """Take the whole table from directory ``cache`` if it holds this one; ``False``
        (and nothing changed) if it does not or the file is unreadable or of another shape."""
        path = self._cache_file(cache)
        try:
            # Read whole, not mapped: mapped (copy-on-write) it loaded in 1 ms instead of
            # ~40, but the runs took 3 % longer (4 paired runs, one per core): the look-ups
            # land all over the 26.5 MB, and a file's 4 kB pages cost what the anonymous
            # memory of a read does not.
            first = np.load(path, allow_pickle=False)
        except (OSError, ValueError):
            return False
        if first.shape != self._first_shape or first.dtype != self._first_dtype:
            return False
        self._first_arr = first
        self._all_built = True
        return True

    def n_within(self, range_cells: float) -> IntArray:
        """Per bin, how many template cells a ray of ``range_cells`` can enter (``t <=``
        range, as the exact caster counts crossings), start cell included."""
        got = self._n_within.get(range_cells)
        if got is None:
            if range_cells > self.range_cells + 1e-9:
                raise ValueError(
                    f"range {range_cells} cells is beyond this table's {self.range_cells}"
                )
            got = np.array(
                [np.searchsorted(tp.t, range_cells, "right") for tp in self.templates],
                dtype=np.intp,
            )
            self._n_within[range_cells] = got
        return got

    def look(
        self, index: IntArray, bins: IntArray, n_in: IntArray, range_cells: FloatArray | float
    ) -> tuple[IntArray, FloatArray, BoolArray]:
        """Per ray: ``index = start cell * n_bins + bin`` (start cell ``row * cols + col``, on
        the grid), its bin, the template cells within its range (from :meth:`n_within`) and
        its range in cells.

        Returns ``(code, t_end, hit)``: the raw table entry (for :meth:`seen`), the ray
        parameter (cells) where it stopped and whether an obstacle stopped it.  Rays stop at
        the first occupied cell, at the grid edge (no hit; the edge cell is not seen) or at
        their range.
        """
        code = self._codes(index)
        if isinstance(range_cells, float | int):
            rc = np.full(code.size, float(range_cells))
        else:
            rc = np.ascontiguousarray(range_cells, dtype=np.float64)
            if rc.shape != code.shape:
                raise ValueError(f"{rc.size} ranges for {code.size} rays")
        t_end, hit = ray_ends(code, np.ascontiguousarray(bins, dtype=np.intp),
                              np.ascontiguousarray(n_in, dtype=np.intp), rc, self._edge,
                              self._t_flat, self.k_max)  # fmt: skip
        return code, t_end, hit

    def lut(self, range_cells: float) -> tuple[FloatArray, BoolArray] | None:
        """For rays of one range: ``(t_end, hit)`` per ``bin * 256 + code`` (cached), so a
        look-up is two gathers (:meth:`look_lut`); ``None`` for tables with 16-bit codes."""
        if self._edge != 128:
            return None
        got = self._lut.get(range_cells)
        if got is None:
            codes = np.arange(256)
            k = codes & 127
            n_in = self.n_within(range_cells)
            stopped = k[None, :] < n_in[:, None]
            hit = stopped & (codes < 128)[None, :]
            t = self.t[:, np.minimum(k, self.k_max)]
            t_end = np.where(stopped, t, range_cells)
            got = (t_end.ravel(), hit.ravel())
            self._lut[range_cells] = got
        return got

    def look_lut(
        self,
        index: IntArray,
        bins: IntArray,
        lut: tuple[FloatArray, BoolArray],
        row256: IntArray | None = None,
    ) -> tuple[IntArray, FloatArray, BoolArray]:
        """:meth:`look` for rays of one range, with that range's :meth:`lut` (``row256``:
        ``bins * 256`` if the caller has it)."""
        code = self._codes(index)
        tk = (bins * 256 if row256 is None else row256) + code
        return code, lut[0][tk], lut[1][tk]

    def seen(
        self, code: IntArray, n_in: IntArray, hit: BoolArray
    ) -> IntArray:
        """Per ray, the index of its last seen template cell (from :meth:`look`'s results)."""
        k = (code & (self._edge - 1)).astype(np.intp)
        return np.where(k < n_in, k - 1 + hit, n_in - 1)

    def stop_cells(
        self, flat: IntArray, bins: IntArray, code: IntArray
    ) -> tuple[IntArray, IntArray]:
        """``(rows, cols)`` of the cell each ray stopped in (meaningful where it hit)."""
        k = (code & (self._edge - 1)).astype(np.intp)
        tk = bins * (self.k_max + 1) + k
        return flat // self.cols + self.dr.ravel()[tk], flat % self.cols + self.dc.ravel()[tk]

    def cells(
        self, flat: IntArray, bins: IntArray, last: IntArray
    ) -> tuple[IntArray, IntArray, IntArray]:
        """Every cell rays saw: ``(ray, row, col)``, grouped by ray in ray order."""
        start, rows, cols = self.list_cells(flat, bins, last)
        return np.repeat(np.arange(flat.size), np.diff(start)), rows, cols

    def list_cells(
        self,
        flat: IntArray,
        bins: IntArray,
        last: IntArray,
        seen: BoolArray | None = None,
    ) -> tuple[IntArray, IntArray, IntArray]:
        """Every cell rays saw as ``(start, row, col)``: ray ``i``'s are ``start[i]:start[i +
        1]``; with ``seen`` (a ``rows x cols`` mask) they are also set there."""
        mark = seen is not None
        mask = seen if seen is not None else np.zeros((1, 1), dtype=np.bool_)
        return ray_cells(mask, mark, flat, bins, last, self.cols, self.dr, self.dc)

    def mark(self, seen: BoolArray, flat: IntArray, bins: IntArray, last: IntArray) -> None:
        """Set ``seen[row, col]`` for every cell :meth:`cells` would list."""
        mark_rays(seen, flat, bins, last, self.cols, self.dr, self.dc)
